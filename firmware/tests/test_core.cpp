// Native unit tests of the firmware core: CRC, framing, FSM transitions, errors, motion.
#include <algorithm>
#include <cstdlib>

#include "harness.h"

using namespace proto;
using Points = std::vector<std::vector<uint8_t>>;

std::vector<TestCase>& registry() {
  static std::vector<TestCase> r;
  return r;
}
int g_failures = 0;

std::vector<uint8_t> frameBytes(uint8_t seq, uint8_t type, const std::vector<uint8_t>& payload) {
  uint8_t out[kMaxFrame];
  const uint8_t n = encodeFrame(seq, type, payload.data(), static_cast<uint8_t>(payload.size()), out);
  return std::vector<uint8_t>(out, out + n);
}

bool isAck(const Frame* f, uint8_t state) {
  return f && f->type == T_ACK && f->payload.size() == 2 && f->payload[0] == state;
}
bool isNak(const Frame* f, uint8_t error) {
  return f && f->type == T_NAK && f->payload.size() == 2 && f->payload[0] == error;
}

static std::vector<uint8_t> u16(uint16_t v) { return {static_cast<uint8_t>(v & 0xFF), static_cast<uint8_t>(v >> 8)}; }
static std::vector<uint8_t> cat(std::vector<uint8_t> a, const std::vector<uint8_t>& b) {
  a.insert(a.end(), b.begin(), b.end());
  return a;
}
static std::vector<uint8_t> beginPayload(uint8_t type, uint16_t n, uint16_t delay, uint16_t id) {
  return cat(cat(cat({type}, u16(n)), u16(delay)), u16(id));
}
static uint16_t pointsCrc(const Points& pts) {
  std::vector<uint8_t> all;
  for (auto& p : pts) all.insert(all.end(), p.begin(), p.end());
  return crc16(all.data(), static_cast<uint16_t>(all.size()));
}

void Rig::ready() {
  send(T_INITIALIZE);
  runUntil(READY);
  clear();
  hal.writes.clear();
}

uint8_t Rig::load(uint8_t trajType, const Points& pts, uint16_t delayMs, uint16_t id) {
  send(T_TRAJ_BEGIN, beginPayload(trajType, static_cast<uint16_t>(pts.size()), delayMs, id));
  for (size_t i = 0; i < pts.size(); i += kMaxPointsPerData) {
    std::vector<uint8_t> p = u16(static_cast<uint16_t>(i));
    for (size_t k = i; k < std::min(pts.size(), i + kMaxPointsPerData); ++k) p = cat(p, pts[k]);
    send(T_TRAJ_DATA, p);
  }
  return exec(pts, id);
}

uint8_t Rig::exec(const Points& pts, uint16_t id) { return send(T_TRAJ_EXEC, cat(u16(id), u16(pointsCrc(pts)))); }

// Independent reference of RoboEye IV-C interpolation.
static Points referencePath(std::vector<uint8_t> cur, const Points& keypoints, int baseMin = 0, int baseMax = 180) {
  Points path;
  auto toward = [](uint8_t& v, int t) { v = static_cast<uint8_t>(v < t ? v + 1 : v - 1); };
  for (auto& kp : keypoints) {
    if (std::abs(kp[0] - cur[0]) > 5) {
      int over = std::max(baseMin, std::min(baseMax, kp[0] > cur[0] ? kp[0] + 5 : kp[0] - 5));
      while (cur[0] != over) toward(cur[0], over), path.push_back(cur);
    }
    while (cur[0] != kp[0]) toward(cur[0], kp[0]), path.push_back(cur);
    for (;;) {
      bool moved = false;
      for (int j = 1; j < 6; ++j)
        if (cur[j] != kp[j]) toward(cur[j], kp[j]), moved = true;
      if (!moved) break;
      path.push_back(cur);
    }
  }
  return path;
}

static const std::vector<uint8_t> kHome = {90, 90, 90, 90, 90, 73};
static const std::vector<uint8_t> kRelease = {90, 90, 90, 90, 90, 10};

// ------------------------------------------------------------------------------- framing
TEST(crc_check_value) {
  const uint8_t data[] = {'1', '2', '3', '4', '5', '6', '7', '8', '9'};
  CHECK_EQ(crc16(data, 9), 0x29B1);  // CRC-16/CCITT-FALSE check value
}

TEST(parser_accepts_frames_behind_garbage_and_back_to_back) {
  FrameParser p;
  Collector c;
  std::vector<uint8_t> bytes = {0x00, 0x13, 0xA5};  // a lone SOF followed by a frame
  bytes = cat(bytes, frameBytes(7, 0x21, {}));
  bytes = cat(bytes, frameBytes(8, 0x13, {1, 2, 3}));
  for (uint8_t b : bytes) p.feed(b, 0, c);
  CHECK_EQ(c.frames.size(), 2);
  CHECK_EQ(c.frames[0].seq, 7);
  CHECK_EQ(c.frames[1].payload.size(), 3);
  CHECK_EQ(c.frames[1].payload[2], 3);
  CHECK_EQ(p.pending(), 0);
}

TEST(parser_rescans_after_bad_crc) {
  FrameParser p;
  Collector c;
  // A false SOF whose LEN swallows the real frame: the real frame must still be found.
  std::vector<uint8_t> bytes = {0xA5, 3, 9, 9};
  bytes = cat(bytes, frameBytes(5, 0x22, {}));
  for (uint8_t b : bytes) p.feed(b, 0, c);
  CHECK_EQ(c.frames.size(), 1);
  CHECK_EQ(c.frames[0].seq, 5);
  CHECK_EQ(c.errors.size(), 1);
  CHECK_EQ(c.errors[0].first, E_BAD_CRC);
  CHECK_EQ(c.errors[0].second, 9);
}

TEST(parser_rejects_corrupted_and_oversized) {
  FrameParser p;
  Collector c;
  std::vector<uint8_t> good = frameBytes(3, 0x10, {});
  std::vector<uint8_t> bad = good;
  bad[3] ^= 0x40;  // type flipped: CRC mismatch
  for (uint8_t b : bad) p.feed(b, 0, c);
  for (uint8_t b : std::vector<uint8_t>{0xA5, 65}) p.feed(b, 0, c);  // LEN above 64
  for (uint8_t b : good) p.feed(b, 0, c);
  CHECK_EQ(c.frames.size(), 1);
  CHECK_EQ(c.frames[0].type, 0x10);
  CHECK_EQ(c.errors.size(), 2);
  CHECK_EQ(c.errors[0].first, E_BAD_CRC);
  CHECK_EQ(c.errors[1].first, E_BAD_LENGTH);
  std::vector<uint8_t> big(64, 0xA5);  // maximum payload, full of SOF bytes
  for (uint8_t b : frameBytes(1, 0x13, big)) p.feed(b, 0, c);
  CHECK_EQ(c.frames.size(), 2);
  CHECK(c.frames[1].payload == big);
}

TEST(parser_timeout_drops_stale_partial_frame) {
  FrameParser p;
  Collector c;
  std::vector<uint8_t> partial = {0xA5, 10, 1, 0x13, 1, 2};  // waits for 10 payload bytes
  for (uint8_t b : partial) p.feed(b, 0, c);
  p.poll(50, c);
  CHECK_EQ(p.pending(), 6);  // 50 ms is not late yet
  p.poll(51, c);
  CHECK_EQ(p.pending(), 0);
  for (uint8_t b : frameBytes(2, 0x21, {})) p.feed(b, 60, c);
  CHECK_EQ(c.frames.size(), 1);
  // A complete frame swallowed by a false SOF is delivered when the false SOF times out.
  FrameParser q;
  Collector d;
  std::vector<uint8_t> bytes = cat({0xA5, 40}, frameBytes(4, 0x21, {}));
  for (uint8_t b : bytes) q.feed(b, 100, d);
  CHECK_EQ(d.frames.size(), 0);
  q.poll(151, d);
  CHECK_EQ(d.frames.size(), 1);
  CHECK_EQ(d.frames[0].seq, 4);
}

// --------------------------------------------------------------------------------- boot
TEST(boot_banner_then_nop) {
  Rig r;
  CHECK_EQ(r.frames().size(), 2);
  const Frame& b = r.frames()[0];
  CHECK_EQ(b.type, T_BANNER);
  CHECK_EQ(b.seq, 0);
  CHECK_EQ(b.payload.size(), kBannerSize);
  CHECK_EQ(b.payload[0], 1);
  CHECK_EQ(b.payload[1], CAP_POINTWISE | CAP_KEYPOINTS | CAP_WATCHDOG | CAP_SOFT_START);
  CHECK_EQ(b.payload[2], 6);
  CHECK_EQ(b.payload[3] | (b.payload[4] << 8), kMaxPoints);
  CHECK(std::vector<uint8_t>(b.payload.begin() + 5, b.payload.begin() + 11) == kHome);
  CHECK_EQ(b.payload[11 + 1], 15);  // shoulder minimum
  CHECK_EQ(b.payload[17 + 5], 73);  // gripper maximum
  CHECK_EQ(b.payload[23] | (b.payload[24] << 8), 1000);
  CHECK_EQ(b.payload[25] | (b.payload[26] << 8), 10);
  CHECK_EQ(b.payload[27] | (b.payload[28] << 8), 30);
  const Frame& s = r.frames()[1];
  CHECK_EQ(s.type, T_STATE);
  CHECK_EQ(s.seq, 1);
  CHECK(s.payload == (std::vector<uint8_t>{START, NOP, 0}));
  CHECK_EQ(r.ctl.state(), NOP);
  CHECK(!r.hal.servosOn);
}

// BANNER_REQUEST (added): the boot banner again, in any state, with the request's SEQ.
TEST(banner_request_repeats_the_boot_banner_in_any_state) {
  Rig r;
  const std::vector<uint8_t> boot = r.frames()[0].payload;
  auto banner = [&r](uint8_t s) {
    const Frame* f = r.replyTo(s);
    return f && f->type == T_BANNER ? f->payload : std::vector<uint8_t>();
  };
  CHECK(banner(r.send(T_BANNER_REQUEST)) == boot);  // NOP
  r.send(T_INITIALIZE);
  r.advance(100);
  CHECK(banner(r.send(T_BANNER_REQUEST)) == boot);  // INITIALIZE (soft start)
  CHECK(r.runUntil(READY, 10000));
  r.send(T_TRAJ_BEGIN, beginPayload(TRAJ_KEYPOINTS, 1, 20, 61));
  CHECK(banner(r.send(T_BANNER_REQUEST)) == boot);  // LOAD_TRAJECTORY
  CHECK_EQ(r.ctl.state(), LOAD_TRAJECTORY);
  r.send(T_CANCEL);
  r.load(TRAJ_KEYPOINTS, {{150, 60, 90, 90, 90, 40}}, 20, 62);
  r.advance(300);
  const size_t writes = r.hal.writes.size();
  r.clear();
  const uint8_t s = r.send(T_BANNER_REQUEST);  // mid-trajectory: answered, motion goes on
  CHECK(banner(s) == boot);
  CHECK_EQ(r.frames().size(), 1);  // the BANNER alone: no ACK, no event
  CHECK_EQ(r.ctl.state(), KEYPOINTS_TRAJECTORY);
  r.resend(s, T_BANNER_REQUEST);  // never deduplicated: answered again, the same
  CHECK_EQ(r.count(T_BANNER), 2);
  r.advance(100);
  CHECK(r.hal.writes.size() > writes);
  r.send(T_ESTOP);
  CHECK(banner(r.send(T_BANNER_REQUEST)) == boot);  // ERROR_STATE
  CHECK_EQ(r.ctl.lastError(), E_ESTOP);             // last_error untouched
}

TEST(banner_request_leaves_the_dedup_memory_alone) {
  Rig r;
  const uint8_t s = r.send(T_HOME);  // NAK BAD_STATE in NOP, stored
  r.resend(s, T_BANNER_REQUEST);     // same SEQ, real time: the banner, not the stored NAK
  CHECK_EQ(r.replyTo(s)->type, T_BANNER);
  r.clear();
  r.resend(s, T_HOME);  // the HOME retransmission still gets its stored reply
  CHECK_EQ(r.frames().size(), 1);
  CHECK(isNak(r.replyTo(s), E_BAD_STATE));
}

TEST(pca9685_build_has_no_soft_start) {
  ArmConfig c = defaultArmConfig();
  c.softStart = false;
  c.capabilities = CAP_POINTWISE | CAP_KEYPOINTS | CAP_WATCHDOG | CAP_PCA9685;
  Rig r(c);
  CHECK_EQ(r.frames()[0].payload[1], c.capabilities);
  r.send(T_INITIALIZE);
  r.advance(1);
  CHECK_EQ(r.hal.power, POWER_ON);
  CHECK(r.runUntil(READY, 2000));
}

// ------------------------------------------------------------------------ transitions
TEST(initialize_soft_start_then_home) {
  Rig r;
  r.clear();
  const uint8_t s = r.send(T_INITIALIZE);
  CHECK(isAck(r.replyTo(s), INITIALIZE));
  CHECK(r.frames().back().type == T_STATE);
  CHECK(r.frames().back().payload == (std::vector<uint8_t>{NOP, INITIALIZE, 0}));
  CHECK(r.hal.servosOn);
  CHECK_EQ(r.hal.power, POWER_SOFT_1);
  CHECK(r.hal.writes.size() == 1 && r.hal.writes[0] == kRelease);  // pulses start where the arm is
  r.advance(1999);
  CHECK_EQ(r.hal.power, POWER_SOFT_1);
  r.advance(1);
  CHECK_EQ(r.hal.power, POWER_SOFT_2);
  r.advance(3999);
  CHECK_EQ(r.hal.power, POWER_SOFT_2);
  CHECK_EQ(r.hal.writes.size(), 1);  // nothing moves during the soft start
  r.advance(1);
  CHECK_EQ(r.hal.power, POWER_ON);
  CHECK(r.runUntil(READY, 5000));
  CHECK(std::vector<uint8_t>(r.ctl.joints(), r.ctl.joints() + 6) == kHome);
  CHECK_EQ(r.hal.writes.size(), 1 + 63);  // gripper 10 -> 73, one degree per step
  CHECK(r.hal.writes.back() == kHome);
}

TEST(bad_state_in_each_state) {
  Rig r;
  CHECK(isNak(r.replyTo(r.send(T_HOME)), E_BAD_STATE));
  CHECK(isNak(r.replyTo(r.send(T_TRAJ_BEGIN, beginPayload(2, 1, 20, 1))), E_BAD_STATE));
  CHECK(isNak(r.replyTo(r.send(T_RELEASE)), E_BAD_STATE));
  CHECK(isNak(r.replyTo(r.send(T_CANCEL)), E_BAD_STATE));
  CHECK(isNak(r.replyTo(r.send(T_TRAJ_DATA, cat(u16(0), kHome))), E_BAD_STATE));
  CHECK(isNak(r.replyTo(r.send(T_TRAJ_EXEC, cat(u16(1), u16(0)))), E_BAD_STATE));
  CHECK_EQ(r.ctl.lastError(), E_BAD_STATE);
  r.ready();
  CHECK(isNak(r.replyTo(r.send(T_INITIALIZE)), E_BAD_STATE));
  CHECK(isNak(r.replyTo(r.send(T_END)), E_BAD_STATE));
  CHECK(isNak(r.replyTo(r.send(T_CANCEL)), E_BAD_STATE));
  CHECK(isNak(r.replyTo(r.send(T_TRAJ_DATA, cat(u16(0), kHome))), E_BAD_STATE));
  // While executing only real-time commands are accepted.
  r.load(TRAJ_KEYPOINTS, {{120, 90, 90, 90, 90, 73}}, 20, 11);
  CHECK_EQ(r.ctl.state(), KEYPOINTS_TRAJECTORY);
  CHECK(isNak(r.replyTo(r.send(T_HOME)), E_BAD_STATE));
  CHECK(isNak(r.replyTo(r.send(T_TRAJ_BEGIN, beginPayload(2, 1, 20, 12))), E_BAD_STATE));
  CHECK(isNak(r.replyTo(r.send(T_RELEASE)), E_BAD_STATE));
  CHECK(isAck(r.replyTo(r.send(T_HEARTBEAT)), KEYPOINTS_TRAJECTORY));
  CHECK_EQ(r.replyTo(r.send(T_STATUS))->type, T_STATUS_REPLY);
  CHECK(r.runUntil(READY));
}

TEST(bad_length_and_bad_type) {
  Rig r;
  CHECK(isNak(r.replyTo(r.send(T_INITIALIZE, {0})), E_BAD_LENGTH));
  CHECK(isNak(r.replyTo(r.send(T_STATUS, {0})), E_BAD_LENGTH));
  CHECK(isNak(r.replyTo(r.send(T_ESTOP, {1, 2})), E_BAD_LENGTH));
  CHECK_EQ(r.ctl.state(), NOP);  // a malformed e-stop does nothing
  CHECK(isNak(r.replyTo(r.send(0x18)), E_BAD_TYPE));
  CHECK(isNak(r.replyTo(r.send(0x24)), E_BAD_TYPE));
  CHECK(isNak(r.replyTo(r.send(T_BANNER_REQUEST, {0})), E_BAD_LENGTH));
  CHECK(isNak(r.replyTo(r.send(0x80, {0, 0})), E_BAD_TYPE));
  r.ready();
  CHECK(isNak(r.replyTo(r.send(T_TRAJ_BEGIN, {2, 1, 0, 20, 0, 1})), E_BAD_LENGTH));
  r.send(T_TRAJ_BEGIN, beginPayload(2, 2, 20, 1));
  CHECK(isNak(r.replyTo(r.send(T_TRAJ_DATA, cat(u16(0), {90, 90, 90}))), E_BAD_LENGTH));
  CHECK(isNak(r.replyTo(r.send(T_TRAJ_DATA, u16(0))), E_BAD_LENGTH));
  CHECK(isNak(r.replyTo(r.send(T_TRAJ_EXEC, u16(1))), E_BAD_LENGTH));
  CHECK_EQ(r.ctl.state(), LOAD_TRAJECTORY);
}

TEST(framing_errors_are_nakked) {
  Rig r;
  r.clear();
  std::vector<uint8_t> bad = frameBytes(42, T_STATUS, {});
  bad.back() ^= 1;
  r.sendRaw(bad);
  CHECK(isNak(r.replyTo(42), E_BAD_CRC));
  r.sendRaw({0xA5, 200});
  CHECK(isNak(r.replyTo(0), E_BAD_LENGTH));
  CHECK_EQ(r.ctl.lastError(), E_NONE);  // line noise is not a command error
}

TEST(end_is_final) {
  Rig r;
  CHECK(isAck(r.replyTo(r.send(T_END)), END));
  CHECK_EQ(r.ctl.state(), END);
  CHECK(isNak(r.replyTo(r.send(T_INITIALIZE)), E_BAD_STATE));
  CHECK(isAck(r.replyTo(r.send(T_ESTOP)), END));
  CHECK_EQ(r.ctl.state(), END);
}

TEST(home_runs_as_keypoint_move) {
  Rig r;
  r.ready();
  r.load(TRAJ_KEYPOINTS, {{100, 80, 90, 90, 90, 40}}, 10, 3);
  CHECK(r.runUntil(READY));
  r.clear();
  const uint8_t s = r.send(T_HOME);
  CHECK(isAck(r.replyTo(s), KEYPOINTS_TRAJECTORY));
  CHECK(r.runUntil(READY));
  CHECK(std::vector<uint8_t>(r.ctl.joints(), r.ctl.joints() + 6) == kHome);
  CHECK_EQ(r.count(T_TRAJ_DONE), 0);
  CHECK_EQ(r.ctl.lastDoneTrajId(), 3);
}

TEST(release_then_nop_and_reinitialize) {
  Rig r;
  r.ready();
  CHECK(isAck(r.replyTo(r.send(T_RELEASE)), RELEASE));
  CHECK(r.runUntil(NOP));
  CHECK(std::vector<uint8_t>(r.ctl.joints(), r.ctl.joints() + 6) == kRelease);
  CHECK(!r.hal.servosOn);
  CHECK_EQ(r.hal.power, POWER_OFF);
  CHECK(isAck(r.replyTo(r.send(T_INITIALIZE)), INITIALIZE));
  CHECK(r.runUntil(READY, 10000));
}

TEST(cancel_and_restart_load) {
  Rig r;
  r.ready();
  r.send(T_TRAJ_BEGIN, beginPayload(1, 100, 20, 5));
  CHECK_EQ(r.ctl.freeCapacity(), kMaxPoints - 100);
  CHECK(isAck(r.replyTo(r.send(T_TRAJ_BEGIN, beginPayload(1, 2, 20, 6))), LOAD_TRAJECTORY));
  CHECK_EQ(r.ctl.freeCapacity(), kMaxPoints - 2);
  CHECK(isAck(r.replyTo(r.send(T_CANCEL)), READY));
  CHECK_EQ(r.ctl.freeCapacity(), kMaxPoints);
}

// ------------------------------------------------------------------------------ checks
TEST(trajectory_checks) {
  Rig r;
  r.ready();
  CHECK(isNak(r.replyTo(r.send(T_TRAJ_BEGIN, beginPayload(3, 1, 20, 1))), E_BAD_PAYLOAD));
  CHECK(isNak(r.replyTo(r.send(T_TRAJ_BEGIN, beginPayload(1, 0, 20, 1))), E_BAD_PAYLOAD));
  CHECK(isNak(r.replyTo(r.send(T_TRAJ_BEGIN, beginPayload(1, kMaxPoints + 1, 20, 1))), E_CAPACITY));
  CHECK(isNak(r.replyTo(r.send(T_TRAJ_BEGIN, beginPayload(2, kMaxPoints + 1, 20, 1))), E_CAPACITY));
  CHECK(isNak(r.replyTo(r.send(T_TRAJ_BEGIN, beginPayload(1, 1, 9, 1))), E_BAD_PAYLOAD));
  CHECK(isNak(r.replyTo(r.send(T_TRAJ_BEGIN, beginPayload(1, 1, 31, 1))), E_BAD_PAYLOAD));
  CHECK(isNak(r.replyTo(r.send(T_TRAJ_BEGIN, beginPayload(1, 1, 20, 0))), E_BAD_PAYLOAD));
  CHECK_EQ(r.ctl.state(), READY);
  CHECK(isAck(r.replyTo(r.send(T_TRAJ_BEGIN, beginPayload(1, kMaxPoints, 10, 1))), LOAD_TRAJECTORY));
  CHECK(isAck(r.replyTo(r.send(T_TRAJ_BEGIN, beginPayload(1, 3, 30, 1))), LOAD_TRAJECTORY));
  CHECK(isNak(r.replyTo(r.send(T_TRAJ_DATA, cat(u16(3), kHome))), E_BAD_PAYLOAD));
  CHECK(isNak(r.replyTo(r.send(T_TRAJ_DATA, cat(cat(u16(2), kHome), kHome))), E_BAD_PAYLOAD));
  // Joint limits: shoulder 14 < 15, gripper 74 > 73; nothing of the frame is stored.
  CHECK(isNak(r.replyTo(r.send(T_TRAJ_DATA, cat(cat(u16(0), kHome), {90, 14, 90, 90, 90, 73}))), E_LIMITS));
  CHECK(isNak(r.replyTo(r.send(T_TRAJ_DATA, cat(u16(1), {90, 90, 90, 90, 90, 74}))), E_LIMITS));
  Points pts = {kHome, kHome, kHome};
  CHECK(isNak(r.replyTo(r.exec(pts, 1)), E_TRAJ_MISMATCH));  // points missing
  r.send(T_TRAJ_DATA, cat(cat(cat(u16(0), kHome), kHome), kHome));
  CHECK(isNak(r.replyTo(r.exec(pts, 2)), E_TRAJ_MISMATCH));  // wrong traj_id
  CHECK(isNak(r.replyTo(r.exec({kHome, kHome, kRelease}, 1)), E_TRAJ_MISMATCH));  // data CRC
  CHECK_EQ(r.ctl.state(), LOAD_TRAJECTORY);
  CHECK(isAck(r.replyTo(r.exec(pts, 1)), POINTWISE_TRAJECTORY));
}

// ------------------------------------------------------------------------------ motion
TEST(keypoints_follow_reference_path_exactly) {
  Rig r;
  r.ready();
  Points kps = {{120, 60, 100, 90, 90, 30}, {118, 62, 100, 80, 100, 73}, {178, 15, 0, 180, 0, 10}, {40, 165, 180, 0, 180, 73}};
  const uint8_t s = r.load(TRAJ_KEYPOINTS, kps, 10, 77);
  CHECK(isAck(r.replyTo(s), KEYPOINTS_TRAJECTORY));
  const uint32_t t0 = r.now;
  CHECK(r.runUntil(READY, 100000));
  Points expected = referencePath(kHome, kps);
  CHECK(r.hal.writes == expected);
  CHECK(r.hal.writes.back() == kps.back());  // final target reached: no stop-one-short
  // Overshoot: the base passes 125 on the way to 120, clamps at 180 on the way to 178.
  int maxBase = 0;
  for (auto& w : r.hal.writes) maxBase = std::max<int>(maxBase, w[0]);
  CHECK_EQ(maxBase, 180);
  CHECK(std::find(expected.begin(), expected.end(), std::vector<uint8_t>{125, 90, 90, 90, 90, 73}) != expected.end());
  // One step per delta_t; TRAJ_DONE one step after the last.
  CHECK_EQ(r.now - t0, expected.size() * 10 + 1);  // the first step is at the next tick
  const Frame* done = nullptr;
  for (auto& f : r.frames())
    if (f.type == T_TRAJ_DONE) done = &f;
  CHECK(done && done->payload[0] == 77 && done->payload[2] == 0);
  CHECK(done && std::vector<uint8_t>(done->payload.begin() + 3, done->payload.end()) == kps.back());
  CHECK_EQ(r.ctl.progress(), expected.size());
  CHECK_EQ(r.ctl.lastDoneTrajId(), 77);
}

TEST(short_base_move_has_no_overshoot) {
  Rig r;
  r.ready();
  r.load(TRAJ_KEYPOINTS, {{95, 90, 90, 90, 90, 73}}, 10, 1);
  r.runUntil(READY);
  CHECK_EQ(r.hal.writes.size(), 5);
  CHECK_EQ(r.hal.writes.back()[0], 95);
}

TEST(pointwise_one_point_per_delta) {
  Rig r;
  r.ready();
  Points pts;
  for (int i = 0; i < 25; ++i) pts.push_back({static_cast<uint8_t>(90 + i), 90, static_cast<uint8_t>(90 - i), 90, 90, 73});
  r.load(TRAJ_POINTWISE, pts, 30, 9);
  const uint32_t t0 = r.now;
  std::vector<uint32_t> times;
  size_t seen = 0;
  while (r.ctl.state() != READY && r.now - t0 < 10000) {
    r.advance(1);
    if (r.hal.writes.size() != seen) seen = r.hal.writes.size(), times.push_back(r.now);
  }
  CHECK(r.hal.writes == pts);
  CHECK_EQ(r.now - t0, 25 * 30 + 1);
  for (size_t i = 1; i < times.size(); ++i) CHECK_EQ(times[i] - times[i - 1], 30);
}

// -------------------------------------------------------------------------- idempotence
TEST(retransmitted_exec_runs_once) {
  Rig r;
  r.ready();
  Points kps = {{110, 90, 90, 90, 90, 73}};
  const uint8_t s = r.load(TRAJ_KEYPOINTS, kps, 10, 21);
  r.advance(30);
  r.resend(s, T_TRAJ_EXEC, cat(u16(21), u16(pointsCrc(kps))));
  CHECK(isAck(r.replyTo(s), KEYPOINTS_TRAJECTORY));  // the stored reply, not a new execution
  CHECK(r.runUntil(READY));
  const size_t writes = r.hal.writes.size();
  r.resend(s, T_TRAJ_EXEC, cat(u16(21), u16(pointsCrc(kps))));  // late retransmission
  const uint8_t s2 = r.exec(kps, 21);                              // new seq, same traj_id
  const Frame* f = r.replyTo(s2);
  CHECK(f && f->type == T_ACK && f->payload[0] == READY && f->payload[1] == kAckDuplicate);
  r.advance(500);
  CHECK_EQ(r.hal.writes.size(), writes);
  CHECK_EQ(r.count(T_TRAJ_DONE), 1);
  CHECK_EQ(r.ctl.state(), READY);
}

TEST(retransmission_gets_stored_reply_even_after_realtime) {
  Rig r;
  const uint8_t s = r.send(T_HOME);  // NAK BAD_STATE in NOP
  r.send(T_STATUS);
  r.send(T_HEARTBEAT);
  r.clear();
  r.resend(s, T_HOME);
  CHECK_EQ(r.frames().size(), 1);
  CHECK(isNak(r.replyTo(s), E_BAD_STATE));
  const uint8_t i = r.send(T_INITIALIZE);
  r.clear();
  r.resend(i, T_INITIALIZE);  // not a second INITIALIZE, no NAK BAD_STATE
  CHECK(isAck(r.replyTo(i), INITIALIZE));
  CHECK_EQ(r.count(T_STATE), 0);
}

TEST(retransmitted_data_is_not_stored_twice) {
  Rig r;
  r.ready();
  r.send(T_TRAJ_BEGIN, beginPayload(1, 2, 10, 4));
  const uint8_t d = r.send(T_TRAJ_DATA, cat(u16(0), kHome));
  r.resend(d, T_TRAJ_DATA, cat(u16(0), kHome));
  CHECK(isAck(r.replyTo(d), LOAD_TRAJECTORY));
  CHECK(isNak(r.replyTo(r.exec({kHome, kHome}, 4)), E_TRAJ_MISMATCH));  // point 1 still missing
}

// --------------------------------------------------------------------------- real time
TEST(estop_mid_trajectory_holds_at_once) {
  Rig r;
  r.ready();
  r.load(TRAJ_KEYPOINTS, {{170, 30, 20, 20, 20, 10}}, 20, 31);
  r.advance(200);
  const size_t writes = r.hal.writes.size();
  CHECK(writes > 5);
  const std::vector<uint8_t> held(r.ctl.joints(), r.ctl.joints() + 6);
  r.clear();
  const uint8_t s = r.send(T_ESTOP);
  CHECK(isAck(r.replyTo(s), ERROR_STATE));
  CHECK_EQ(r.ctl.state(), ERROR_STATE);
  CHECK_EQ(r.ctl.lastError(), E_ESTOP);
  CHECK(r.hal.led);
  CHECK_EQ(r.count(T_TRAJ_DONE), 1);
  for (auto& f : r.frames()) {
    if (f.type == T_TRAJ_DONE) CHECK(f.payload[2] == E_ESTOP && f.payload[0] == 31);
    if (f.type == T_STATE) CHECK(f.payload == (std::vector<uint8_t>{KEYPOINTS_TRAJECTORY, ERROR_STATE, E_ESTOP}));
  }
  r.advance(3000);  // no further step
  CHECK_EQ(r.hal.writes.size(), writes);
  CHECK(std::vector<uint8_t>(r.ctl.joints(), r.ctl.joints() + 6) == held);
  CHECK(r.hal.servosOn);  // holding, not limp
  CHECK(isNak(r.replyTo(r.send(T_HOME)), E_BAD_STATE));
  CHECK(isNak(r.replyTo(r.send(T_INITIALIZE)), E_BAD_STATE));
  CHECK(isAck(r.replyTo(r.exec({{170, 30, 20, 20, 20, 10}}, 31)), ERROR_STATE | 0));  // still a duplicate
  CHECK(isAck(r.replyTo(r.send(T_RELEASE)), RELEASE));
  CHECK(r.runUntil(NOP));
  CHECK(std::vector<uint8_t>(r.ctl.joints(), r.ctl.joints() + 6) == kRelease);
  CHECK(!r.hal.led);
}

TEST(estop_in_nop_and_during_soft_start) {
  Rig r;
  CHECK(isAck(r.replyTo(r.send(T_ESTOP)), ERROR_STATE));
  CHECK(isAck(r.replyTo(r.send(T_RELEASE)), RELEASE));
  CHECK(r.runUntil(NOP, 100));
  r.send(T_INITIALIZE);
  r.advance(1000);
  r.send(T_ESTOP);
  CHECK_EQ(r.ctl.state(), ERROR_STATE);
  r.advance(8000);
  CHECK_EQ(r.hal.writes.size(), 1);  // the home move never starts
  CHECK_EQ(r.ctl.state(), ERROR_STATE);
}

TEST(watchdog_holds_when_host_is_silent) {
  Rig r;
  r.ready();
  r.advance(5000, false);  // READY: silence is fine
  CHECK_EQ(r.ctl.state(), READY);
  r.load(TRAJ_POINTWISE, Points(100, kHome), 30, 8);
  r.advance(2000, true);  // with heartbeats it keeps going
  CHECK_EQ(r.ctl.state(), POINTWISE_TRAJECTORY);
  r.clear();
  const size_t writes = r.hal.writes.size();
  r.send(T_HEARTBEAT);
  r.advance(1000, false);  // a gap of exactly watchdog_ms is still fine
  CHECK_EQ(r.ctl.state(), POINTWISE_TRAJECTORY);
  r.advance(1, false);
  CHECK_EQ(r.ctl.state(), ERROR_STATE);
  CHECK_EQ(r.ctl.lastError(), E_WATCHDOG);
  CHECK(r.hal.writes.size() < writes + 1000 / 30 + 2);
  const size_t held = r.hal.writes.size();
  r.advance(1000, false);
  CHECK_EQ(r.hal.writes.size(), held);
  bool doneSeen = false;
  for (auto& f : r.frames()) doneSeen |= f.type == T_TRAJ_DONE && f.payload[2] == E_WATCHDOG;
  CHECK(doneSeen);
}

TEST(status_reports_progress_and_capacity) {
  Rig r;
  r.ready();
  r.load(TRAJ_POINTWISE, Points(40, kHome), 10, 55);
  r.advance(105);
  const Frame* f = r.replyTo(r.send(T_STATUS));
  CHECK(f && f->payload.size() == kStatusSize);
  if (!f) return;
  const auto& p = f->payload;
  CHECK_EQ(p[0], POINTWISE_TRAJECTORY);
  CHECK(std::vector<uint8_t>(p.begin() + 2, p.begin() + 8) == kHome);
  CHECK_EQ(p[8] | (p[9] << 8), kMaxPoints - 40);
  CHECK_EQ(p[10] | (p[11] << 8), 55);
  CHECK_EQ(p[12] | (p[13] << 8), 0);
  CHECK_EQ(p[14] | (p[15] << 8), 11);
  CHECK_EQ(static_cast<uint32_t>(p[16] | (p[17] << 8) | (p[18] << 16) | (p[19] << 24)), r.now);
  r.runUntil(READY);
  const Frame* g = r.replyTo(r.send(T_STATUS));
  CHECK(g && (g->payload[12] | (g->payload[13] << 8)) == 55 && (g->payload[8] | (g->payload[9] << 8)) == kMaxPoints);
}

TEST(partial_frame_times_out_in_controller) {
  Rig r;
  r.sendRaw({0xA5, 5, 1});
  r.advance(60, false);
  const uint8_t s = r.send(T_STATUS);
  CHECK(r.replyTo(s) != nullptr);
}

int main() {
  int failedTests = 0;
  for (auto& t : registry()) {
    const int before = g_failures;
    t.fn();
    if (g_failures != before) {
      ++failedTests;
      fprintf(stderr, "FAIL %s\n", t.name);
    }
  }
  printf("%zu tests, %d failed, %d failed checks\n", registry().size(), failedTests, g_failures);
  return failedTests ? 1 : 0;
}
