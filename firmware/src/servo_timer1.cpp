#include "servo_timer1.h"

#include <Arduino.h>
#include <util/atomic.h>

namespace servo_timer1 {
namespace {
const uint16_t kFrameTicks = 40000;  // 20 ms at 0.5 us per tick (16 MHz / 8)
volatile uint8_t* outRegs[kServos];
uint8_t masks[kServos];
volatile uint16_t pendingTicks[kServos];  // written by write(), latched at frame start
uint16_t activeTicks[kServos];
volatile bool pendingOn = false;
bool activeOn = false;
// The edges of the next compare, prepared by the previous one so that the ISR toggles both
// pins first, at a fixed point after the compare: the widths stay exact to a few cycles.
volatile uint8_t* fallReg = &GPIOR0;
uint8_t fallMask = 0;
volatile uint8_t* riseReg = &GPIOR0;
uint8_t riseMask = 0;
uint8_t next = 0;  // the servo whose pulse the next compare starts; kServos: the gap
uint16_t frameUsed = 0;

void latchFrame() {
  for (uint8_t i = 0; i < kServos; ++i) activeTicks[i] = pendingTicks[i];
  activeOn = pendingOn;
  frameUsed = 0;
}
}  // namespace

uint16_t widthUs(uint8_t deg) { return static_cast<uint16_t>(544 + static_cast<uint32_t>(deg) * (2400 - 544) / 180); }

void begin(const uint8_t pins[kServos]) {
  for (uint8_t i = 0; i < kServos; ++i) {
    pinMode(pins[i], OUTPUT);
    digitalWrite(pins[i], LOW);
    outRegs[i] = portOutputRegister(digitalPinToPort(pins[i]));
    masks[i] = digitalPinToBitMask(pins[i]);
    pendingTicks[i] = activeTicks[i] = widthUs(90) * 2;
  }
  next = 0;
  riseReg = outRegs[0];
  riseMask = 0;  // servos start disabled
  TCCR1A = 0;  // normal mode, OC1A/OC1B disconnected (pins 9 and 10 are plain outputs)
  TCCR1B = _BV(CS11);  // clk/8
  TCNT1 = 0;
  OCR1A = 100;
  TIFR1 = _BV(OCF1A);
  TIMSK1 = _BV(OCIE1A);
}

void write(const uint8_t deg[kServos]) {
  uint16_t ticks[kServos];  // the divisions stay outside the atomic block: it delays the ISR
  for (uint8_t i = 0; i < kServos; ++i) ticks[i] = widthUs(deg[i]) * 2;
  ATOMIC_BLOCK(ATOMIC_RESTORESTATE) {
    for (uint8_t i = 0; i < kServos; ++i) pendingTicks[i] = ticks[i];
  }
}

void enable(bool on) { pendingOn = on; }

}  // namespace servo_timer1

using namespace servo_timer1;

// Each compare ends the current pulse and starts the next; OCR1A advances by exact tick
// counts from the previous compare, so interrupt latency does not change the widths.
ISR(TIMER1_COMPA_vect) {
  *fallReg &= static_cast<uint8_t>(~fallMask);
  *riseReg |= riseMask;
  if (next < kServos) {  // a pulse has just started
    OCR1A += activeTicks[next];
    frameUsed += activeTicks[next];
    fallReg = outRegs[next];
    fallMask = masks[next];
    ++next;
    if (next < kServos) {
      riseReg = outRegs[next];
      riseMask = activeOn ? masks[next] : 0;
    } else {
      riseMask = 0;  // the gap until the next frame
    }
  } else {  // the gap has just started
    OCR1A += kFrameTicks - frameUsed;
    latchFrame();
    fallMask = 0;
    next = 0;
    riseReg = outRegs[0];
    riseMask = activeOn ? masks[0] : 0;
  }
}
