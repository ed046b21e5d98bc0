// libFuzzer target: the firmware's frame parser and FSM fed arbitrary bytes.
//
// Input byte 0 selects the mode: even = a raw byte stream (the parser's robustness), odd =
// records turned into CRC-valid commands (the FSM's depth: trajectories load and run).
// Oracles, each a crash when violated:
//  - every frame the parser accepts re-encodes, with an independent table-driven CRC, to
//    bytes that occur in the input as they are (no bad frame accepted, none invented);
//  - in record mode every frame sent is accepted, in order (nothing valid is lost);
//  - every command frame gets exactly one reply (ACK, NAK, STATUS, or BANNER for
//    BANNER_REQUEST), framing errors a NAK; the banner is the same every time;
//  - every frame the firmware sends is well formed; joints stay within the limits;
//    interpolated motion moves at most 1 degree per joint per step; nothing moves in
//    ERROR_STATE; a trajectory never runs twice in a row with the same traj_id.
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include <new>
#include <vector>

#include "../core/controller.h"
#include "../core/frame.h"

using namespace proto;

namespace {

uint16_t oracleCrc(const uint8_t* data, size_t len) {
  static uint16_t table[256];
  static bool ready = false;
  if (!ready) {
    for (int b = 0; b < 256; ++b) {
      uint16_t c = static_cast<uint16_t>(b << 8);
      for (int i = 0; i < 8; ++i) c = static_cast<uint16_t>((c & 0x8000) ? (c << 1) ^ 0x1021 : c << 1);
      table[b] = c;
    }
    ready = true;
  }
  uint16_t crc = 0xFFFF;
  for (size_t i = 0; i < len; ++i) crc = static_cast<uint16_t>((crc << 8) ^ table[((crc >> 8) ^ data[i]) & 0xFF]);
  return crc;
}

struct Bytes {  // one frame, without heap allocation
  uint8_t data[kMaxFrame];
  size_t n = 0;
  size_t size() const { return n; }
  bool operator==(const Bytes& o) const { return n == o.n && memcmp(data, o.data, n) == 0; }
};

Bytes oracleEncode(uint8_t seq, uint8_t type, const uint8_t* payload, uint8_t len) {
  Bytes f;
  f.data[0] = kSof;
  f.data[1] = len;
  f.data[2] = seq;
  f.data[3] = type;
  if (len) memcpy(f.data + 4, payload, len);
  const uint16_t crc = oracleCrc(f.data + 1, 3u + len);
  f.data[4 + len] = static_cast<uint8_t>(crc & 0xFF);
  f.data[5 + len] = static_cast<uint8_t>(crc >> 8);
  f.n = 6u + len;
  return f;
}

#define REQUIRE(cond) \
  do {                \
    if (!(cond)) abort(); \
  } while (0)

// Checks what the parser accepts against the bytes fed so far.
struct OracleSink : FrameSink {
  const std::vector<uint8_t>* stream = nullptr;
  size_t accepted = 0;
  Bytes last;
  int framesNow = 0, errorsNow = 0;
  void onFrame(uint8_t seq, uint8_t type, const uint8_t* payload, uint8_t len) override {
    REQUIRE(len <= kMaxPayload);
    const Bytes f = oracleEncode(seq, type, payload, len);
    REQUIRE(f.size() <= stream->size());
    // Usually the frame ends at the byte just fed; after a rescan it may end earlier.
    bool found = memcmp(stream->data() + stream->size() - f.size(), f.data, f.size()) == 0;
    for (size_t i = 0; !found && i + f.size() <= stream->size(); ++i) found = memcmp(stream->data() + i, f.data, f.size()) == 0;
    REQUIRE(found);
    ++accepted;
    last = f;
    ++framesNow;
  }
  void onFrameError(uint8_t error, uint8_t) override {
    REQUIRE(error == E_BAD_CRC || error == E_BAD_LENGTH);
    ++errorsNow;
  }
};

// Decodes what the firmware sends and checks it.
struct OutSink : FrameSink {
  int replies = 0;
  std::vector<uint16_t> executed;
  uint8_t banner[kBannerSize];
  bool bannerSeen = false;
  void onFrame(uint8_t, uint8_t type, const uint8_t* p, uint8_t len) override {
    switch (type) {
      case T_ACK:
      case T_NAK:
        REQUIRE(len == 2);
        ++replies;
        break;
      case T_STATUS_REPLY:
        REQUIRE(len == kStatusSize);
        ++replies;
        break;
      case T_STATE:
        REQUIRE(len == 3 && p[0] <= END && p[1] <= END && p[0] != p[1]);
        break;
      case T_TRAJ_DONE:
        REQUIRE(len == 9);
        break;
      case T_BANNER:  // at boot (before any input) and as the reply to BANNER_REQUEST
        REQUIRE(len == kBannerSize);
        if (bannerSeen) REQUIRE(memcmp(banner, p, kBannerSize) == 0);
        memcpy(banner, p, kBannerSize);
        bannerSeen = true;
        ++replies;
        break;
      default:
        REQUIRE(false);
    }
  }
  void onFrameError(uint8_t, uint8_t) override { REQUIRE(false); }
};

// The build's arm without the 6 s soft start (the unit tests cover it): within the tick
// budget INITIALIZE reaches READY (1.3 s home move), so trajectories load and run.
ArmConfig fuzzConfig() {
  ArmConfig c = defaultArmConfig();
  c.softStart = false;
  c.capabilities = static_cast<uint8_t>(c.capabilities & ~CAP_SOFT_START);
  return c;
}

struct CheckingHal : Hal {
  FrameParser parser;
  OutSink out;
  const Controller* ctl = nullptr;
  ArmConfig config = fuzzConfig();
  uint8_t last[kJoints];
  bool haveLast = false;
  uint16_t lastStarted = 0;
  void send(const uint8_t* data, uint8_t len) override {
    for (uint8_t i = 0; i < len; ++i) parser.feed(data[i], 0, out);
    REQUIRE(parser.pending() == 0);  // whole frames only
  }
  void writeServos(const uint8_t deg[kJoints]) override {
    REQUIRE(ctl->state() != ERROR_STATE && ctl->state() != END);
    for (uint8_t j = 0; j < kJoints; ++j) {
      REQUIRE(deg[j] >= config.limitMin[j] && deg[j] <= config.limitMax[j]);
      if (haveLast && ctl->state() != POINTWISE_TRAJECTORY && ctl->state() != INITIALIZE) {
        REQUIRE(deg[j] + 1 >= last[j] && deg[j] <= last[j] + 1);
      }
    }
    memcpy(last, deg, kJoints);
    haveLast = true;
  }
  void enableServos(bool) override {}
  void setPower(PowerMode) override {}
  void setLed(bool) override {}
};

struct Link {
  CheckingHal hal;
  Controller ctl;
  FrameParser shadow;  // a second parser on the same bytes, with the oracle
  OracleSink oracle;
  std::vector<uint8_t> stream;
  uint32_t now = 0;
  uint32_t tickBudget = 1000;  // ticks per input (5 s of firmware time): keeps it fast
  Link() : ctl(hal, hal.config) {
    hal.ctl = &ctl;
    oracle.stream = &stream;
    stream.reserve(1024);
    ctl.begin(now);
  }
  void byte(uint8_t b) {
    stream.push_back(b);
    oracle.framesNow = oracle.errorsNow = 0;
    const int before = hal.out.replies;
    shadow.feed(b, now, oracle);
    ctl.onByte(b, now);
    REQUIRE(hal.out.replies - before == oracle.framesNow + oracle.errorsNow);
    observe();
  }
  // Time passes in ticks of up to 5 ms (the shortest step delay is 10 ms).
  void advance(uint32_t ms) {
    while (ms && tickBudget) {
      const uint32_t dt = ms < 5 ? ms : 5;
      ms -= dt;
      --tickBudget;
      now += dt;
      oracle.framesNow = oracle.errorsNow = 0;
      const int before = hal.out.replies;
      shadow.poll(now, oracle);
      ctl.tick(now);
      REQUIRE(hal.out.replies - before == oracle.framesNow + oracle.errorsNow);
      observe();
    }
  }
  void observe() {
    REQUIRE(ctl.state() <= END);
    REQUIRE(ctl.freeCapacity() <= kMaxPoints);
    const uint16_t running = ctl.runningTrajId();
    if (running != 0 && running != hal.lastStarted) {
      REQUIRE(running != ctl.lastDoneTrajId());  // never the same trajectory twice in a row
      hal.lastStarted = running;
    }
  }
  void frame(uint8_t seq, uint8_t type, const std::vector<uint8_t>& payload) {
    const size_t acceptedBefore = oracle.accepted;
    const bool clean = shadow.pending() == 0;  // else earlier noise may hold a false SOF
    const Bytes f = oracleEncode(seq, type, payload.data(), static_cast<uint8_t>(payload.size()));
    for (size_t i = 0; i < f.size(); ++i) byte(f.data[i]);
    if (clean) REQUIRE(oracle.accepted == acceptedBefore + 1 && oracle.last == f);
  }
};

// Record mode: a small command language that reaches every state.
void runRecords(Link& link, const uint8_t* d, size_t n) {
  std::vector<uint8_t> loaded(kMaxPoints * kJoints, 0);
  uint16_t loadedN = 0;
  size_t i = 0;
  auto next = [&]() -> uint8_t { return i < n ? d[i++] : 0; };
  const ArmConfig& c = link.hal.config;
  while (i < n) {
    const uint8_t op = next(), seq = next(), arg = next(), wait = next();
    std::vector<uint8_t> p;
    uint8_t type;
    switch (op % 16) {
      case 0: type = T_INITIALIZE; break;
      case 1: type = T_HOME; break;
      case 2: {  // TRAJ_BEGIN with plausible fields
        type = T_TRAJ_BEGIN;
        loadedN = static_cast<uint16_t>(1 + arg % 24);
        const uint16_t delay = static_cast<uint16_t>(8 + next() % 25), id = static_cast<uint16_t>(next() % 4);
        p = {static_cast<uint8_t>(1 + (op >> 4) % 2), static_cast<uint8_t>(loadedN & 0xFF), static_cast<uint8_t>(loadedN >> 8),
             static_cast<uint8_t>(delay), 0, static_cast<uint8_t>(id), 0};
        break;
      }
      case 3: {  // TRAJ_DATA with points mostly within the limits
        type = T_TRAJ_DATA;
        const uint8_t start = static_cast<uint8_t>(arg % 24), k = static_cast<uint8_t>(1 + next() % kMaxPointsPerData);
        p = {start, 0};
        for (uint8_t q = 0; q < k; ++q) {
          for (uint8_t j = 0; j < kJoints; ++j) {
            const uint8_t r = next();
            const uint8_t v = (op & 0x80) ? r : static_cast<uint8_t>(c.limitMin[j] + r % (c.limitMax[j] - c.limitMin[j] + 1));
            p.push_back(v);
            if (start + q < kMaxPoints) loaded[(start + q) * kJoints + j] = v;
          }
        }
        break;
      }
      case 4: {  // TRAJ_EXEC with the CRC of what was sent (or not)
        type = T_TRAJ_EXEC;
        const uint16_t crc = static_cast<uint16_t>(oracleCrc(loaded.data(), loadedN * kJoints) ^ ((op & 0x80) ? arg : 0));
        p = {static_cast<uint8_t>(arg % 4), 0, static_cast<uint8_t>(crc & 0xFF), static_cast<uint8_t>(crc >> 8)};
        break;
      }
      case 5: type = T_RELEASE; break;
      case 6: type = T_END; break;
      case 7: type = T_CANCEL; break;
      case 8: type = T_ESTOP; break;
      case 9: type = T_STATUS; break;
      case 10: type = T_HEARTBEAT; break;
      case 12: type = T_BANNER_REQUEST; break;
      case 11: {  // raw bytes: noise on the line
        for (uint8_t q = 0; q < arg % 16; ++q) link.byte(next());
        link.advance(wait);
        continue;
      }
      default: {  // any type, any payload
        type = arg;
        const uint8_t len = static_cast<uint8_t>(next() % (kMaxPayload + 1));
        for (uint8_t q = 0; q < len; ++q) p.push_back(next());
        break;
      }
    }
    link.frame(seq, type, p);
    link.advance(wait == 255 ? 1500 : wait);
  }
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  if (size == 0) return 0;
  // On the heap, built afresh for each input (a large stack object is slow under ASan).
  static void* storage = operator new(sizeof(Link));
  Link& link = *new (storage) Link();
  struct Destroy {
    Link& l;
    ~Destroy() { l.~Link(); }
  } destroy{link};
  if (data[0] & 1) {
    runRecords(link, data + 1, size - 1);
  } else {
    for (size_t i = 1; i < size; ++i) {
      link.byte(data[i]);
      if (data[0] & 2) link.advance(data[i] & 0x3F);  // exercises the 50 ms frame timeout
    }
  }
  return 0;
}
