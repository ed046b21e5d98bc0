// Servo pulses from Timer1 (the project's own driver: Debian ships no Servo library).
// One pulse per servo per 20 ms frame, one servo after the other as in the Arduino Servo
// library; 544 us at 0 degrees to 2400 us at 180 degrees. New angles take effect at the
// start of the next frame, so a frame never mixes two steps.
#pragma once
#include <stdint.h>

namespace servo_timer1 {
const uint8_t kServos = 6;
void begin(const uint8_t pins[kServos]);
void write(const uint8_t deg[kServos]);
void enable(bool on);
uint16_t widthUs(uint8_t deg);
}  // namespace servo_timer1
