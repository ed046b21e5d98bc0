// Servos on a PCA9685 16-channel PWM board over I2C (the Visarm-type build): 50 Hz, counts
// 102..512 of 4096 for servo degrees 0..180 (Visarm's -90..+90), channels 0..5.
#pragma once
#include <stdint.h>

namespace pca9685 {
const uint8_t kServos = 6;
void begin();
void write(const uint8_t deg[kServos]);
void enable(bool on);
uint16_t counts(uint8_t deg);
}  // namespace pca9685
