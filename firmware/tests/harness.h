// A minimal unit-test harness (Debian has no gtest in the firmware toolchain) and a fake
// board that records what the controller sends and does.
#pragma once
#include <stdint.h>
#include <stdio.h>
#include <string.h>

#include <functional>
#include <string>
#include <vector>

#include "../core/controller.h"
#include "../core/crc16.h"
#include "../core/frame.h"

struct TestCase {
  const char* name;
  void (*fn)();
};
std::vector<TestCase>& registry();
extern int g_failures;

#define TEST(name)                                       \
  static void name();                                    \
  static const bool name##_registered = [] {             \
    registry().push_back(TestCase{#name, name});         \
    return true;                                         \
  }();                                                   \
  static void name()

#define CHECK(cond)                                                        \
  do {                                                                     \
    if (!(cond)) {                                                         \
      fprintf(stderr, "%s:%d: CHECK failed: %s\n", __FILE__, __LINE__, #cond); \
      ++g_failures;                                                        \
    }                                                                      \
  } while (0)

#define CHECK_EQ(a, b)                                                                       \
  do {                                                                                       \
    long long va_ = static_cast<long long>(a), vb_ = static_cast<long long>(b);             \
    if (va_ != vb_) {                                                                        \
      fprintf(stderr, "%s:%d: CHECK_EQ failed: %s == %s (%lld != %lld)\n", __FILE__, __LINE__, #a, #b, va_, vb_); \
      ++g_failures;                                                                          \
    }                                                                                        \
  } while (0)

struct Frame {
  uint8_t seq, type;
  std::vector<uint8_t> payload;
};

// Collects frames from a byte stream.
struct Collector : FrameSink {
  std::vector<Frame> frames;
  std::vector<std::pair<uint8_t, uint8_t>> errors;  // (error, seq)
  void onFrame(uint8_t seq, uint8_t type, const uint8_t* payload, uint8_t len) override {
    frames.push_back(Frame{seq, type, std::vector<uint8_t>(payload, payload + len)});
  }
  void onFrameError(uint8_t error, uint8_t seq) override { errors.push_back({error, seq}); }
};

std::vector<uint8_t> frameBytes(uint8_t seq, uint8_t type, const std::vector<uint8_t>& payload);

struct FakeHal : Hal {
  FrameParser parser;
  Collector out;
  std::vector<std::vector<uint8_t>> writes;  // every servo write, in order
  bool servosOn = false;
  PowerMode power = POWER_OFF;
  std::vector<PowerMode> powerLog;
  bool led = false;
  void send(const uint8_t* data, uint8_t len) override {
    for (uint8_t i = 0; i < len; ++i) parser.feed(data[i], 0, out);
  }
  void writeServos(const uint8_t deg[proto::kJoints]) override {
    writes.push_back(std::vector<uint8_t>(deg, deg + proto::kJoints));
  }
  void enableServos(bool on) override { servosOn = on; }
  void setPower(PowerMode mode) override {
    power = mode;
    powerLog.push_back(mode);
  }
  void setLed(bool on) override { led = on; }
};

// A controller on a fake board with a simulated millisecond clock.
struct Rig {
  FakeHal hal;
  Controller ctl;
  uint32_t now = 0;
  uint8_t seq = 0;
  explicit Rig(const ArmConfig& config = defaultArmConfig()) : ctl(hal, config) { ctl.begin(now); }
  std::vector<Frame>& frames() { return hal.out.frames; }
  void clear() { hal.out.frames.clear(); }
  void sendRaw(const std::vector<uint8_t>& bytes) {
    for (uint8_t b : bytes) ctl.onByte(b, now);
  }
  // Sends a command with the next sequence number; returns that number.
  uint8_t send(uint8_t type, const std::vector<uint8_t>& payload = {}) {
    seq = static_cast<uint8_t>(seq % 255 + 1);
    sendRaw(frameBytes(seq, type, payload));
    return seq;
  }
  void resend(uint8_t s, uint8_t type, const std::vector<uint8_t>& payload = {}) { sendRaw(frameBytes(s, type, payload)); }
  void advance(uint32_t ms, bool heartbeat = true) {
    for (uint32_t i = 0; i < ms; ++i) {
      ++now;
      if (heartbeat && now % 200 == 0) send(proto::T_HEARTBEAT);
      ctl.tick(now);
    }
  }
  // Runs until the state is reached (or maxMs passes).
  bool runUntil(proto::State s, uint32_t maxMs = 60000) {
    for (uint32_t i = 0; i < maxMs && ctl.state() != s; ++i) advance(1);
    return ctl.state() == s;
  }
  // The last reply (ACK/NAK/STATUS/BANNER) with this seq.
  const Frame* replyTo(uint8_t s) {
    for (auto it = frames().rbegin(); it != frames().rend(); ++it) {
      const uint8_t t = it->type;
      if (it->seq == s && (t == proto::T_ACK || t == proto::T_NAK || t == proto::T_STATUS_REPLY || t == proto::T_BANNER)) return &*it;
    }
    return nullptr;
  }
  int count(uint8_t type) {
    int n = 0;
    for (auto& f : frames()) n += f.type == type;
    return n;
  }
  void ready();  // NOP -> INITIALIZE -> READY
  // Loads and starts a trajectory; returns the TRAJ_EXEC seq.
  uint8_t load(uint8_t trajType, const std::vector<std::vector<uint8_t>>& pts, uint16_t delayMs, uint16_t id);
  uint8_t exec(const std::vector<std::vector<uint8_t>>& pts, uint16_t id);
};

bool isAck(const Frame* f, uint8_t state);
bool isNak(const Frame* f, uint8_t error);
