// A test sketch for the bridge's PCA9685 model (not a firmware): it drives the board over
// Wire the way the NXP datasheet describes and prints what it reads back, one
// `name=value` line per check (hex), then DONE. tests/firmware/test_sim_pca9685_model.py
// runs it in simavr and compares the lines and the bridge's channel log with the datasheet.
#include <Arduino.h>
#include <Wire.h>

namespace {
const uint8_t kAddress = 0x40, kAllCall = 0x70, kGeneralCall = 0x00;
const uint8_t kMode1 = 0x00, kMode2 = 0x01, kSubadr1 = 0x02, kAllCallAdr = 0x05;
const uint8_t kLed0 = 0x06, kLed1 = 0x0A, kLed15OffH = 0x45, kAllLed = 0xFA, kPrescale = 0xFE;

uint8_t writeRegs(uint8_t address, uint8_t reg, const uint8_t *data, uint8_t n) {
  Wire.beginTransmission(address);
  Wire.write(reg);
  for (uint8_t i = 0; i < n; ++i) Wire.write(data[i]);
  return Wire.endTransmission();
}

uint8_t writeReg(uint8_t reg, uint8_t value) { return writeRegs(kAddress, reg, &value, 1); }

// Sets the pointer, then reads n bytes in one read transaction; prints them.
void readRegs(const char *name, uint8_t reg, uint8_t n) {
  Wire.beginTransmission(kAddress);
  Wire.write(reg);
  Wire.endTransmission();
  Wire.requestFrom(kAddress, n);
  Serial.print(name);
  Serial.print('=');
  while (Wire.available()) {
    uint8_t v = Wire.read();
    if (v < 0x10) Serial.print('0');
    Serial.print(v, HEX);
  }
  Serial.println();
}

void report(const char *name, uint8_t value) {
  Serial.print(name);
  Serial.print('=');
  Serial.println(value, HEX);
}

void mark(const char *step) {  // lets the test find each step in the channel log
  Serial.print("STEP ");
  Serial.println(step);
  delay(5);
}
}  // namespace

void setup() {
  Serial.begin(115200);
  Wire.begin();
  readRegs("power_on", kMode1, 1);                      // 11: sleep, all-call
  readRegs("no_ai_defaults", kMode2, 5);                // 0404040404: no auto-increment yet
  readRegs("prescale_default", kPrescale, 1);           // 1e
  writeReg(kPrescale, 121);
  readRegs("prescale_asleep", kPrescale, 1);            // 79: written while SLEEP = 1
  writeReg(kMode1, 0x01);                               // awake, no auto-increment
  writeReg(kPrescale, 50);
  readRegs("prescale_awake", kPrescale, 1);             // 79: blocked while awake
  const uint8_t noAi[4] = {0x00, 0x00, 0x33, 0x01};
  writeRegs(kAddress, kLed0, noAi, 4);                  // all four land in LED0_ON_L
  readRegs("no_ai_on_l", kLed0, 1);                     // 01
  readRegs("no_ai_same_reg", kLed0, 2);                 // 0101: the pointer stays
  writeReg(kMode1, 0x21);                               // auto-increment on
  readRegs("defaults", kMode2, 5);                      // 04e2e4e8e0
  mark("ch0");
  const uint8_t led0[4] = {0x00, 0x00, 0x66, 0x01};     // on 0, off 0x166: 358 counts
  writeRegs(kAddress, kLed0, led0, 4);
  readRegs("led0", kLed0, 4);                           // 00006601
  const uint8_t wrap[2] = {0x10, 0x21};                 // LED15_OFF_H, then MODE1
  writeRegs(kAddress, kLed15OffH, wrap, 2);
  readRegs("wrap_mode1", kMode1, 1);                    // 21
  readRegs("prescale_then_mode1", kPrescale, 2);        // 7921: 0xFE rolls over to 0x00
  readRegs("all_led_reads_0", kAllLed, 4);              // 00000000
  mark("all_off");
  const uint8_t allOff[4] = {0x00, 0x00, 0x00, 0x10};
  writeRegs(kAddress, kAllLed, allOff, 4);              // every channel full off
  readRegs("led0_after_all_led", kLed0, 4);             // 00000010
  mark("allcall");
  const uint8_t led1[4] = {0x00, 0x00, 0x34, 0x01};     // 308 counts, via the all-call address
  report("allcall_ack", writeRegs(kAllCall, kLed1, led1, 4));    // 0: acknowledged
  writeReg(kMode1, 0x20);                               // ALLCALL off
  const uint8_t other[4] = {0x00, 0x00, 0x00, 0x02};
  report("allcall_off_nack", writeRegs(kAllCall, kLed1, other, 4));  // not 0: no ACK
  mark("sleep");
  writeReg(kMode1, 0x30);                               // sleep with channel 1 running
  readRegs("asleep_restart", kMode1, 1);                // b0: RESTART set
  mark("wake");
  writeReg(kMode1, 0x20);                               // awake, channel 1 still held off
  readRegs("awake_restart", kMode1, 1);                 // a0
  mark("restart");
  writeReg(kMode1, 0xA0);                               // writing 1 to RESTART restarts
  readRegs("restarted", kMode1, 1);                     // 20
  mark("swrst");
  const uint8_t swrst = 0x06;
  report("swrst_ack", writeRegs(kGeneralCall, swrst, nullptr, 0));  // general call + 06h
  readRegs("after_swrst", kMode1, 1);                   // 11
  readRegs("prescale_after_swrst", kPrescale, 1);       // 1e
  Serial.println("DONE");
}

void loop() {}
