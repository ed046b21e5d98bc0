// CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection, no xorout).
#pragma once
#include <stdint.h>

const uint16_t kCrcInit = 0xFFFF;

uint16_t crc16Update(uint16_t crc, uint8_t byte);
uint16_t crc16(const uint8_t* data, uint16_t len, uint16_t crc = kCrcInit);
