// The Braccio shield's soft start: a software PWM on pin 12 that ramps the servo supply.
// Timer2 times the high and low phases in its compare interrupt, so the main loop stays
// free for the link; the controller chooses the phase (core/config.h).
#pragma once
#include "../core/controller.h"

namespace soft_start {
void begin(uint8_t pin);
void set(PowerMode mode);
}  // namespace soft_start
