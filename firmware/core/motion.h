// Keypoint interpolation of RoboEye IV-C: per keypoint the base moves first, 1 degree per
// step, overshooting the target by a few degrees on long moves (against backlash); then the
// other joints move together, 1 degree per step, each stopping exactly at its target.
#pragma once
#include <stdint.h>

#include "protocol.h"

class KeypointMover {
 public:
  KeypointMover() : phase_(DONE), overshootTarget_(0) {}
  // Starts a segment from cur to goal; baseMin/baseMax bound the overshoot.
  void start(const uint8_t cur[proto::kJoints], const uint8_t goal[proto::kJoints], uint8_t overshootDeg,
             uint8_t baseMin, uint8_t baseMax);
  // Moves cur one step; false (cur unchanged) once the segment is complete.
  bool step(uint8_t cur[proto::kJoints]);
  bool done() const { return phase_ == DONE; }
  void stop() { phase_ = DONE; }

 private:
  enum Phase : uint8_t { BASE_OVERSHOOT, BASE_FINAL, OTHERS, DONE };
  Phase phase_;
  uint8_t overshootTarget_;
  uint8_t goal_[proto::kJoints];
};

// One degree from value toward target.
inline uint8_t stepToward(uint8_t value, uint8_t target) {
  return value < target ? static_cast<uint8_t>(value + 1) : static_cast<uint8_t>(value - 1);
}
