#include "controller.h"

#include <string.h>

#include "crc16.h"

using namespace proto;

namespace {
inline uint16_t rd16(const uint8_t* p) { return static_cast<uint16_t>(p[0] | (p[1] << 8)); }
inline uint8_t* wr16(uint8_t* p, uint16_t v) {
  p[0] = static_cast<uint8_t>(v & 0xFF);
  p[1] = static_cast<uint8_t>(v >> 8);
  return p + 2;
}
bool isMovingState(State s) {
  return s == INITIALIZE || s == POINTWISE_TRAJECTORY || s == KEYPOINTS_TRAJECTORY || s == RELEASE;
}
}  // namespace

ArmConfig defaultArmConfig() {
  ArmConfig c = {ROBOEYE_HOME, ROBOEYE_LIMIT_MIN, ROBOEYE_LIMIT_MAX,
                 static_cast<uint8_t>(CAP_POINTWISE | CAP_KEYPOINTS | CAP_WATCHDOG), ROBOEYE_SOFT_START != 0};
  if (c.softStart) c.capabilities |= CAP_SOFT_START;
#ifdef ROBOEYE_PCA9685
  c.capabilities |= CAP_PCA9685;
#endif
  return c;
}

Controller::Controller(Hal& hal, const ArmConfig& config)
    : hal_(hal),
      config_(config),
      state_(START),
      lastError_(E_NONE),
      nowMs_(0),
      lastRxMs_(0),
      lastStepMs_(0),
      powerStartMs_(0),
      power_(POWER_OFF),
      eventSeq_(0),
      storeReply_(false),
      cmdSeq_(0),
      cmdType_(0),
      haveLast_(false),
      lastSeq_(0),
      lastType_(0),
      lastReplyType_(0),
      trajType_(0),
      nPoints_(0),
      trajDelayMs_(0),
      loadedId_(0),
      runningId_(0),
      lastDoneId_(0),
      nextIndex_(0),
      progress_(0),
      motion_(MOTION_NONE),
      stepDelayMs_(ROBOEYE_MOVE_DELTA_T_MS) {
  // At power-up the arm is assumed where RELEASE leaves it: the release pose.
  releasePose(cur_);
  lastReply_[0] = lastReply_[1] = 0;
  memset(received_, 0, sizeof(received_));
}

void Controller::releasePose(uint8_t out[kJoints]) const {
  memcpy(out, config_.home, kJoints);
  out[kJoints - 1] = config_.limitMin[kJoints - 1];  // gripper open
}

void Controller::begin(uint32_t nowMs) {
  nowMs_ = nowMs;
  hal_.setPower(POWER_OFF);
  hal_.enableServos(false);
  hal_.setLed(false);
  sendBanner(eventSeq_++);  // the first frame after boot: SEQ 0
  setState(NOP, E_NONE);
}

void Controller::onByte(uint8_t byte, uint32_t nowMs) {
  nowMs_ = nowMs;
  parser_.feed(byte, nowMs, *this);
}

void Controller::tick(uint32_t nowMs) {
  nowMs_ = nowMs;
  parser_.poll(nowMs, *this);
  updatePower();
  if (isMovingState(state_) && nowMs - lastRxMs_ > ROBOEYE_WATCHDOG_MS) {
    fault(E_WATCHDOG);
    return;
  }
  if (state_ == INITIALIZE && motion_ == MOTION_NONE && power_ == POWER_ON) {
    startMoveTo(config_.home);
  }
  if (motion_ != MOTION_NONE && nowMs - lastStepMs_ >= stepDelayMs_) {
    lastStepMs_ = nowMs;
    advance();
  }
}

// ------------------------------------------------------------------------------ frames in
void Controller::onFrameError(uint8_t error, uint8_t seq) {
  const uint8_t p[2] = {error, state_};
  sendFrame(seq, T_NAK, p, 2);
}

void Controller::onFrame(uint8_t seq, uint8_t type, const uint8_t* payload, uint8_t len) {
  lastRxMs_ = nowMs_;
  if (isRealtime(type)) {
    handleRealtime(seq, type, len);
    return;
  }
  cmdSeq_ = seq;
  cmdType_ = type;
  if (type < T_INITIALIZE || type > T_CANCEL) {
    storeReply_ = false;
    nak(E_BAD_TYPE);
    return;
  }
  if (haveLast_ && seq == lastSeq_ && type == lastType_) {
    const uint8_t p[2] = {lastReply_[0], lastReply_[1]};
    sendFrame(seq, lastReplyType_, p, 2);  // a retransmission: same reply, not executed again
    return;
  }
  storeReply_ = true;
  handleCommand(type, payload, len);
  storeReply_ = false;
}

void Controller::handleRealtime(uint8_t seq, uint8_t type, uint8_t len) {
  cmdSeq_ = seq;
  cmdType_ = type;
  storeReply_ = false;
  if (type != T_ESTOP && type != T_STATUS && type != T_HEARTBEAT && type != T_BANNER_REQUEST) {
    nak(E_BAD_TYPE);
    return;
  }
  if (len != 0) {
    nak(E_BAD_LENGTH);
    return;
  }
  if (type == T_STATUS) {
    sendStatus(seq);
  } else if (type == T_BANNER_REQUEST) {
    sendBanner(seq);  // the reply: the request's SEQ, no ACK
  } else if (type == T_HEARTBEAT) {
    ack(state_);
  } else if (state_ == END) {
    ack(END);  // END is final: only a reset leaves it
  } else {
    ack(ERROR_STATE);
    fault(E_ESTOP);
  }
}

void Controller::handleCommand(uint8_t type, const uint8_t* p, uint8_t len) {
  switch (type) {
    case T_TRAJ_BEGIN:
      trajBegin(p, len);
      return;
    case T_TRAJ_DATA:
      trajData(p, len);
      return;
    case T_TRAJ_EXEC:
      trajExec(p, len);
      return;
    default:
      break;
  }
  if (len != 0) {
    nak(E_BAD_LENGTH);
    return;
  }
  switch (type) {
    case T_INITIALIZE:
      if (state_ != NOP) break;
      accept(INITIALIZE);
      hal_.writeServos(cur_);
      hal_.enableServos(true);
      startPowerRamp();
      progress_ = 0;
      return;
    case T_HOME:
      if (state_ != READY) break;
      accept(KEYPOINTS_TRAJECTORY);
      startMoveTo(config_.home);
      return;
    case T_RELEASE: {
      if (state_ != READY && state_ != ERROR_STATE) break;
      accept(RELEASE);  // servos stay as they are: off only after an e-stop in NOP
      uint8_t pose[kJoints];
      releasePose(pose);
      startMoveTo(pose);
      return;
    }
    case T_END:
      if (state_ != NOP) break;
      accept(END);
      return;
    case T_CANCEL:
      if (state_ != LOAD_TRAJECTORY) break;
      nPoints_ = 0;
      accept(READY);
      return;
    default:
      break;
  }
  nak(E_BAD_STATE);
}

// -------------------------------------------------------------------------- trajectories
void Controller::trajBegin(const uint8_t* p, uint8_t len) {
  if (len != 7) return nak(E_BAD_LENGTH);
  if (state_ != READY && state_ != LOAD_TRAJECTORY) return nak(E_BAD_STATE);
  const uint8_t type = p[0];
  const uint16_t n = rd16(p + 1), delay = rd16(p + 3), id = rd16(p + 5);
  if (type != TRAJ_POINTWISE && type != TRAJ_KEYPOINTS) return nak(E_BAD_PAYLOAD);
  if (n == 0) return nak(E_BAD_PAYLOAD);
  if (n > kMaxPoints) return nak(E_CAPACITY);
  if (delay < ROBOEYE_MIN_DELTA_T_MS || delay > ROBOEYE_MAX_DELTA_T_MS) return nak(E_BAD_PAYLOAD);
  if (id == 0) return nak(E_BAD_PAYLOAD);
  trajType_ = type;
  nPoints_ = n;
  trajDelayMs_ = delay;
  loadedId_ = id;
  memset(received_, 0, sizeof(received_));
  accept(LOAD_TRAJECTORY);
}

void Controller::trajData(const uint8_t* p, uint8_t len) {
  if (len < 2 + kJoints || (len - 2) % kJoints != 0 || (len - 2) / kJoints > kMaxPointsPerData) {
    return nak(E_BAD_LENGTH);
  }
  if (state_ != LOAD_TRAJECTORY) return nak(E_BAD_STATE);
  const uint16_t start = rd16(p);
  const uint8_t k = static_cast<uint8_t>((len - 2) / kJoints);
  if (start >= nPoints_ || k > nPoints_ - start) return nak(E_BAD_PAYLOAD);
  for (uint8_t i = 0; i < k; ++i) {
    if (!withinLimits(p + 2 + i * kJoints)) return nak(E_LIMITS);
  }
  for (uint8_t i = 0; i < k; ++i) {
    const uint16_t idx = static_cast<uint16_t>(start + i);
    memcpy(points_[idx], p + 2 + i * kJoints, kJoints);
    received_[idx >> 3] = static_cast<uint8_t>(received_[idx >> 3] | (1 << (idx & 7)));
  }
  ack(state_);
}

void Controller::trajExec(const uint8_t* p, uint8_t len) {
  if (len != 4) return nak(E_BAD_LENGTH);
  const uint16_t id = rd16(p), dataCrc = rd16(p + 2);
  if (id != 0 && (id == runningId_ || id == lastDoneId_)) return ack(state_, kAckDuplicate);
  if (state_ != LOAD_TRAJECTORY) return nak(E_BAD_STATE);
  if (id != loadedId_ || !allPointsReceived()) return nak(E_TRAJ_MISMATCH);
  if (crc16(&points_[0][0], static_cast<uint16_t>(nPoints_ * kJoints)) != dataCrc) return nak(E_TRAJ_MISMATCH);
  runningId_ = id;
  nextIndex_ = 0;
  progress_ = 0;
  if (trajType_ == TRAJ_POINTWISE) {
    accept(POINTWISE_TRAJECTORY);
    startMotion(MOTION_POINTWISE, trajDelayMs_);
  } else {
    accept(KEYPOINTS_TRAJECTORY);
    mover_.stop();  // the first step fetches keypoint 0
    startMotion(MOTION_KEYPOINTS, trajDelayMs_);
  }
}

bool Controller::withinLimits(const uint8_t* point) const {
  for (uint8_t j = 0; j < kJoints; ++j) {
    if (point[j] < config_.limitMin[j] || point[j] > config_.limitMax[j]) return false;
  }
  return true;
}

bool Controller::allPointsReceived() const {
  for (uint16_t i = 0; i < nPoints_; ++i) {
    if (!(received_[i >> 3] & (1 << (i & 7)))) return false;
  }
  return true;
}

// -------------------------------------------------------------------------------- motion
void Controller::startMotion(Motion motion, uint16_t delayMs) {
  motion_ = motion;
  stepDelayMs_ = delayMs;
  lastStepMs_ = nowMs_ - delayMs;  // the first step happens at the next tick
}

void Controller::startMoveTo(const uint8_t target[kJoints]) {
  progress_ = 0;
  mover_.start(cur_, target, ROBOEYE_OVERSHOOT_DEG, config_.limitMin[0], config_.limitMax[0]);
  startMotion(MOTION_TARGET, ROBOEYE_MOVE_DELTA_T_MS);
}

// One step per delay: a trajectory ends one delay after its last step, so the last position
// has been held for a full step before TRAJ_DONE.
void Controller::advance() {
  switch (motion_) {
    case MOTION_POINTWISE:
      if (nextIndex_ < nPoints_) {
        memcpy(cur_, points_[nextIndex_], kJoints);
        progress_ = ++nextIndex_;
        hal_.writeServos(cur_);
      } else {
        finishTrajectory(E_NONE);
      }
      return;
    case MOTION_KEYPOINTS:
      for (;;) {
        if (mover_.step(cur_)) {
          ++progress_;
          hal_.writeServos(cur_);
          return;
        }
        if (nextIndex_ >= nPoints_) {
          finishTrajectory(E_NONE);
          return;
        }
        mover_.start(cur_, points_[nextIndex_++], ROBOEYE_OVERSHOOT_DEG, config_.limitMin[0], config_.limitMax[0]);
      }
    case MOTION_TARGET:
      if (mover_.step(cur_)) {
        ++progress_;
        hal_.writeServos(cur_);
      } else {
        finishMove();
      }
      return;
    case MOTION_NONE:
    default:
      return;
  }
}

void Controller::finishMove() {
  motion_ = MOTION_NONE;
  if (state_ == RELEASE) {
    hal_.enableServos(false);
    power_ = POWER_OFF;
    hal_.setPower(POWER_OFF);
    setState(NOP, E_NONE);
  } else {
    setState(READY, E_NONE);  // INITIALIZE, or HOME (KEYPOINTS_TRAJECTORY)
  }
}

void Controller::finishTrajectory(Error result) {
  motion_ = MOTION_NONE;
  mover_.stop();
  nPoints_ = 0;
  uint8_t p[9];
  uint8_t* q = wr16(p, runningId_);
  *q++ = result;
  memcpy(q, cur_, kJoints);
  lastDoneId_ = runningId_;
  runningId_ = 0;
  sendEvent(T_TRAJ_DONE, p, sizeof(p));
  if (result == E_NONE) setState(READY, E_NONE);
}

void Controller::fault(Error error) {
  lastError_ = error;
  const bool trajectory = motion_ == MOTION_POINTWISE || motion_ == MOTION_KEYPOINTS;
  motion_ = MOTION_NONE;  // no further step: hold the current position
  mover_.stop();
  if (trajectory) finishTrajectory(error);
  if (state_ == LOAD_TRAJECTORY) nPoints_ = 0;
  setState(ERROR_STATE, error);
}

// Soft start of the Braccio shield: the servo supply is ramped by a PWM on pin 12.
void Controller::startPowerRamp() {
  powerStartMs_ = nowMs_;
  power_ = config_.softStart ? POWER_SOFT_1 : POWER_ON;
  hal_.setPower(power_);
}

void Controller::updatePower() {
  if (power_ != POWER_SOFT_1 && power_ != POWER_SOFT_2) return;
  const uint32_t elapsed = nowMs_ - powerStartMs_;
  const PowerMode next = elapsed >= kSoftStartMs ? POWER_ON : elapsed >= kSoftStartPhase1Ms ? POWER_SOFT_2 : POWER_SOFT_1;
  if (next != power_) {
    power_ = next;
    hal_.setPower(next);
  }
}

// ----------------------------------------------------------------------------- frames out
void Controller::sendFrame(uint8_t seq, uint8_t type, const uint8_t* payload, uint8_t len) {
  uint8_t out[kMaxFrame];
  hal_.send(out, encodeFrame(seq, type, payload, len, out));
}

void Controller::reply(uint8_t type, uint8_t a, uint8_t b) {
  const uint8_t p[2] = {a, b};
  sendFrame(cmdSeq_, type, p, 2);
  if (storeReply_) {
    haveLast_ = true;
    lastSeq_ = cmdSeq_;
    lastType_ = cmdType_;
    lastReplyType_ = type;
    lastReply_[0] = a;
    lastReply_[1] = b;
  }
}

void Controller::nak(Error error) {
  lastError_ = error;
  reply(T_NAK, error, state_);
}

void Controller::setState(State next, Error error) {
  if (next == state_) return;
  const uint8_t p[3] = {state_, next, error};
  state_ = next;
  hal_.setLed(next == ERROR_STATE);
  sendEvent(T_STATE, p, 3);
}

// At boot an event (SEQ from the firmware's counter), else the reply to BANNER_REQUEST.
void Controller::sendBanner(uint8_t seq) {
  uint8_t p[kBannerSize];
  uint8_t* q = p;
  *q++ = kVersion;
  *q++ = config_.capabilities;
  *q++ = kJoints;
  q = wr16(q, kMaxPoints);
  memcpy(q, config_.home, kJoints);
  q += kJoints;
  memcpy(q, config_.limitMin, kJoints);
  q += kJoints;
  memcpy(q, config_.limitMax, kJoints);
  q += kJoints;
  q = wr16(q, ROBOEYE_WATCHDOG_MS);
  q = wr16(q, ROBOEYE_MIN_DELTA_T_MS);
  wr16(q, ROBOEYE_MAX_DELTA_T_MS);
  sendFrame(seq, T_BANNER, p, sizeof(p));
}

void Controller::sendStatus(uint8_t seq) {
  uint8_t p[kStatusSize];
  uint8_t* q = p;
  *q++ = state_;
  *q++ = lastError_;
  memcpy(q, cur_, kJoints);
  q += kJoints;
  q = wr16(q, freeCapacity());
  q = wr16(q, runningId_);
  q = wr16(q, lastDoneId_);
  q = wr16(q, progress_);
  q = wr16(q, static_cast<uint16_t>(nowMs_ & 0xFFFF));
  wr16(q, static_cast<uint16_t>(nowMs_ >> 16));
  sendFrame(seq, T_STATUS_REPLY, p, sizeof(p));
}
