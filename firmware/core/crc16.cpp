#include "crc16.h"

#ifdef __AVR__
#include <util/crc16.h>
// avr-libc's hand-written XMODEM update is the same polynomial without reflection.
uint16_t crc16Update(uint16_t crc, uint8_t byte) { return _crc_xmodem_update(crc, byte); }
#else
uint16_t crc16Update(uint16_t crc, uint8_t byte) {
  crc ^= static_cast<uint16_t>(byte) << 8;
  for (uint8_t i = 0; i < 8; ++i) {
    crc = (crc & 0x8000) ? static_cast<uint16_t>((crc << 1) ^ 0x1021) : static_cast<uint16_t>(crc << 1);
  }
  return crc;
}
#endif

uint16_t crc16(const uint8_t* data, uint16_t len, uint16_t crc) {
  for (uint16_t i = 0; i < len; ++i) crc = crc16Update(crc, data[i]);
  return crc;
}
