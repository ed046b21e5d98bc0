#include "motion.h"

#include <string.h>

void KeypointMover::start(const uint8_t cur[proto::kJoints], const uint8_t goal[proto::kJoints],
                          uint8_t overshootDeg, uint8_t baseMin, uint8_t baseMax) {
  memcpy(goal_, goal, proto::kJoints);
  const int16_t move = static_cast<int16_t>(goal[0]) - cur[0];
  if (move > overshootDeg || -move > overshootDeg) {
    int16_t over = move > 0 ? goal[0] + overshootDeg : goal[0] - overshootDeg;
    if (over < baseMin) over = baseMin;
    if (over > baseMax) over = baseMax;
    overshootTarget_ = static_cast<uint8_t>(over);
    phase_ = BASE_OVERSHOOT;
  } else {
    phase_ = BASE_FINAL;
  }
}

bool KeypointMover::step(uint8_t cur[proto::kJoints]) {
  for (;;) {
    switch (phase_) {
      case BASE_OVERSHOOT:
        if (cur[0] == overshootTarget_) {
          phase_ = BASE_FINAL;
          continue;
        }
        cur[0] = stepToward(cur[0], overshootTarget_);
        return true;
      case BASE_FINAL:
        if (cur[0] == goal_[0]) {
          phase_ = OTHERS;
          continue;
        }
        cur[0] = stepToward(cur[0], goal_[0]);
        return true;
      case OTHERS: {
        bool moved = false;
        for (uint8_t j = 1; j < proto::kJoints; ++j) {
          if (cur[j] != goal_[j]) {
            cur[j] = stepToward(cur[j], goal_[j]);
            moved = true;
          }
        }
        if (moved) return true;
        phase_ = DONE;
        return false;
      }
      case DONE:
      default:
        return false;
    }
  }
}
