#include "soft_start.h"

#include <Arduino.h>

namespace soft_start {
namespace {
volatile uint8_t* outReg;
uint8_t mask;
// Timer2 at clk/32: 2 us per tick; CTC period = OCR2A + 1 ticks.
volatile uint8_t highTicks, lowTicks;
volatile bool high;

void stopTimer() {
  TIMSK2 = 0;
  TCCR2B = 0;  // stopped: no wakeups from Arduino's PWM set-up of Timer2
  TCCR2A = 0;
}
}  // namespace

void begin(uint8_t pin) {
  pinMode(pin, OUTPUT);
  digitalWrite(pin, LOW);
  outReg = portOutputRegister(digitalPinToPort(pin));
  mask = digitalPinToBitMask(pin);
  stopTimer();
}

void set(PowerMode mode) {
  if (mode == POWER_OFF || mode == POWER_ON) {
    stopTimer();
    if (mode == POWER_ON) *outReg |= mask; else *outReg &= static_cast<uint8_t>(~mask);
    return;
  }
  // 80 us high / 450 us low, then 75 / 430 (FACTS.md; rounded to 2 us ticks).
  highTicks = mode == POWER_SOFT_1 ? 40 - 1 : 38 - 1;
  lowTicks = mode == POWER_SOFT_1 ? 225 - 1 : 215 - 1;
  if (TIMSK2 & _BV(OCIE2A)) return;  // already running: the new phase starts at the next edge
  high = true;
  *outReg |= mask;
  TCCR2A = _BV(WGM21);  // CTC, OC2A/OC2B disconnected (pins 11 and 3 are servo outputs)
  TCCR2B = _BV(CS21) | _BV(CS20);  // clk/32
  TCNT2 = 0;
  OCR2A = highTicks;
  TIFR2 = _BV(OCF2A);
  TIMSK2 = _BV(OCIE2A);
}
}  // namespace soft_start

using namespace soft_start;

ISR(TIMER2_COMPA_vect) {
  high = !high;
  if (high) {
    *outReg |= mask;
    OCR2A = highTicks;
  } else {
    *outReg &= static_cast<uint8_t>(~mask);
    OCR2A = lowTicks;
  }
}
