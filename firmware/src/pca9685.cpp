#include "pca9685.h"

#include <Arduino.h>
#include <Wire.h>

namespace pca9685 {
namespace {
const uint8_t kAddress = 0x40;
const uint8_t kMode1 = 0x00, kLed0OnL = 0x06, kPrescale = 0xFE;
const uint8_t kSleep = 0x10, kAutoIncrement = 0x20, kRestart = 0x80;
const uint8_t kPrescale50Hz = 121;  // round(25 MHz / (4096 * 50)) - 1
uint8_t last[kServos];
bool on = false;

void writeReg(uint8_t reg, uint8_t value) {
  Wire.beginTransmission(kAddress);
  Wire.write(reg);
  Wire.write(value);
  Wire.endTransmission();
}

void writeChannel(uint8_t ch, uint16_t offCount, bool fullOff) {
  Wire.beginTransmission(kAddress);
  Wire.write(static_cast<uint8_t>(kLed0OnL + 4 * ch));
  Wire.write(0);
  Wire.write(0);
  Wire.write(static_cast<uint8_t>(offCount & 0xFF));
  Wire.write(static_cast<uint8_t>((offCount >> 8) | (fullOff ? 0x10 : 0)));
  Wire.endTransmission();
}
}  // namespace

uint16_t counts(uint8_t deg) {  // rounded: 2.28 counts per degree
  return static_cast<uint16_t>(102 + (static_cast<uint32_t>(deg) * (512 - 102) + 90) / 180);
}

void begin() {
  Wire.begin();
  Wire.setClock(400000);
  Wire.setWireTimeout(3000, true);  // a missing board must not hang the link
  writeReg(kMode1, kSleep);
  writeReg(kPrescale, kPrescale50Hz);
  writeReg(kMode1, kAutoIncrement);
  delayMicroseconds(500);
  writeReg(kMode1, kAutoIncrement | kRestart);
  for (uint8_t i = 0; i < kServos; ++i) writeChannel(i, 0, true);
}

void write(const uint8_t deg[kServos]) {
  for (uint8_t i = 0; i < kServos; ++i) {
    if (on && deg[i] != last[i]) writeChannel(i, counts(deg[i]), false);
    last[i] = deg[i];
  }
}

void enable(bool enabled) {
  on = enabled;
  for (uint8_t i = 0; i < kServos; ++i) writeChannel(i, counts(last[i]), !enabled);
}
}  // namespace pca9685
