// The RoboEye FSM behind the framed protocol: states, commands, trajectories, watchdog.
// Plain C++ without Arduino: the AVR sketch and the host tests drive it through Hal.
#pragma once
#include <stdint.h>

#include "config.h"
#include "frame.h"
#include "motion.h"
#include "protocol.h"

enum PowerMode : uint8_t { POWER_OFF, POWER_SOFT_1, POWER_SOFT_2, POWER_ON };

// What the controller needs from the board.
class Hal {
 public:
  virtual void send(const uint8_t* data, uint8_t len) = 0;
  virtual void writeServos(const uint8_t deg[proto::kJoints]) = 0;
  virtual void enableServos(bool on) = 0;
  virtual void setPower(PowerMode mode) = 0;  // servo supply (the Braccio soft-start pin)
  virtual void setLed(bool on) = 0;
};

struct ArmConfig {
  uint8_t home[proto::kJoints];
  uint8_t limitMin[proto::kJoints];
  uint8_t limitMax[proto::kJoints];
  uint8_t capabilities;
  bool softStart;
};

// The build's configuration (config.h).
ArmConfig defaultArmConfig();

const uint16_t kMaxPoints = ROBOEYE_MAX_POINTS;

class Controller : public FrameSink {
 public:
  Controller(Hal& hal, const ArmConfig& config);
  void begin(uint32_t nowMs);  // START: banner, then NOP
  void onByte(uint8_t byte, uint32_t nowMs);
  void tick(uint32_t nowMs);  // call often: steps, watchdog, soft start, frame timeout

  proto::State state() const { return state_; }
  proto::Error lastError() const { return lastError_; }
  const uint8_t* joints() const { return cur_; }
  uint16_t progress() const { return progress_; }
  uint16_t runningTrajId() const { return runningId_; }
  uint16_t lastDoneTrajId() const { return lastDoneId_; }
  uint16_t freeCapacity() const { return static_cast<uint16_t>(kMaxPoints - nPoints_); }
  const ArmConfig& config() const { return config_; }

  void onFrame(uint8_t seq, uint8_t type, const uint8_t* payload, uint8_t len) override;
  void onFrameError(uint8_t error, uint8_t seq) override;

 private:
  enum Motion : uint8_t { MOTION_NONE, MOTION_POINTWISE, MOTION_KEYPOINTS, MOTION_TARGET };

  void handleCommand(uint8_t type, const uint8_t* payload, uint8_t len);
  void handleRealtime(uint8_t seq, uint8_t type, uint8_t len);
  void trajBegin(const uint8_t* p, uint8_t len);
  void trajData(const uint8_t* p, uint8_t len);
  void trajExec(const uint8_t* p, uint8_t len);

  void reply(uint8_t type, uint8_t a, uint8_t b);
  void ack(proto::State next, uint8_t flags = 0) { reply(proto::T_ACK, next, flags); }
  void nak(proto::Error error);
  void accept(proto::State next) {
    ack(next);
    setState(next, proto::E_NONE);
  }
  void sendFrame(uint8_t seq, uint8_t type, const uint8_t* payload, uint8_t len);
  void sendEvent(uint8_t type, const uint8_t* payload, uint8_t len) { sendFrame(eventSeq_++, type, payload, len); }
  void sendBanner(uint8_t seq);
  void sendStatus(uint8_t seq);
  void setState(proto::State next, proto::Error error);

  void startMotion(Motion motion, uint16_t delayMs);
  void startMoveTo(const uint8_t target[proto::kJoints]);
  void startPowerRamp();
  void updatePower();
  void advance();
  void finishMove();
  void finishTrajectory(proto::Error result);
  void fault(proto::Error error);  // e-stop / watchdog: hold where we are, ERROR_STATE
  bool withinLimits(const uint8_t* point) const;
  bool allPointsReceived() const;
  void releasePose(uint8_t out[proto::kJoints]) const;

  Hal& hal_;
  ArmConfig config_;
  FrameParser parser_;
  proto::State state_;
  proto::Error lastError_;
  uint8_t cur_[proto::kJoints];
  uint32_t nowMs_;
  uint32_t lastRxMs_;
  uint32_t lastStepMs_;
  uint32_t powerStartMs_;
  PowerMode power_;
  uint8_t eventSeq_;

  // Deduplication memory of the last non-real-time command.
  bool storeReply_;
  uint8_t cmdSeq_, cmdType_;
  bool haveLast_;
  uint8_t lastSeq_, lastType_, lastReplyType_, lastReply_[2];

  // Trajectory: loaded (LOAD_TRAJECTORY) or running.
  uint8_t trajType_;
  uint16_t nPoints_, trajDelayMs_, loadedId_, runningId_, lastDoneId_;
  uint16_t nextIndex_, progress_;
  uint8_t points_[kMaxPoints][proto::kJoints];
  uint8_t received_[(kMaxPoints + 7) / 8];

  Motion motion_;
  uint16_t stepDelayMs_;
  KeypointMover mover_;
};
