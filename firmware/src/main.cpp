// The roboeye firmware sketch: the protocol core (core/) on an Arduino Uno, with Timer1
// servo pulses on the Braccio shield pins or a PCA9685 board (-DROBOEYE_PCA9685).
// The loop never blocks: bytes are parsed as they arrive, the motion advances one step per
// delta_t, and the CPU idles until the next interrupt.
#include <Arduino.h>
#include <avr/sleep.h>

#include "../core/controller.h"
#ifdef ROBOEYE_PCA9685
#include "pca9685.h"
#else
#include "servo_timer1.h"
#include "soft_start.h"
#endif

namespace {
const uint8_t kLedPin = 13;
#ifndef ROBOEYE_PCA9685
const uint8_t kServoPins[6] = {11, 10, 9, 6, 5, 3};  // base, shoulder, elbow, wrist pitch, wrist roll, gripper
const uint8_t kSoftStartPin = 12;
#endif

class BoardHal : public Hal {
 public:
  void send(const uint8_t* data, uint8_t len) override { Serial.write(data, len); }
#ifdef ROBOEYE_PCA9685
  void writeServos(const uint8_t deg[proto::kJoints]) override { pca9685::write(deg); }
  void enableServos(bool on) override { pca9685::enable(on); }
  void setPower(PowerMode) override {}
#else
  void writeServos(const uint8_t deg[proto::kJoints]) override { servo_timer1::write(deg); }
  void enableServos(bool on) override { servo_timer1::enable(on); }
  void setPower(PowerMode mode) override { soft_start::set(mode); }
#endif
  void setLed(bool on) override { digitalWrite(kLedPin, on ? HIGH : LOW); }
};

BoardHal hal;
Controller controller(hal, defaultArmConfig());

// Sleeps until the next interrupt (at the latest the 1 ms millis() tick). Checking and
// sleeping with interrupts off closes the race with a byte arriving in between.
void idle() {
  set_sleep_mode(SLEEP_MODE_IDLE);
  cli();
  if (!Serial.available()) {
    sleep_enable();
    sei();
    sleep_cpu();
    sleep_disable();
  }
  sei();
}
}  // namespace

void setup() {
  Serial.begin(115200);
  pinMode(kLedPin, OUTPUT);
#ifdef ROBOEYE_PCA9685
  pca9685::begin();
#else
  soft_start::begin(kSoftStartPin);
  servo_timer1::begin(kServoPins);
#endif
  controller.begin(millis());
}

void loop() {
  while (Serial.available()) controller.onByte(static_cast<uint8_t>(Serial.read()), millis());
  controller.tick(millis());
  idle();
}
