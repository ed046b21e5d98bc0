// Build-time configuration of the firmware core. Every value can be overridden with -D.
// Two arm families: the TinkerKit Braccio (Timer1 pulses, soft start) and the Visarm-type
// MG996R arm on a PCA9685 board (ROBOEYE_PCA9685). Angles are servo degrees 0..180.
#pragma once
#include <stdint.h>

#ifndef ROBOEYE_WATCHDOG_MS
#define ROBOEYE_WATCHDOG_MS 1000
#endif
#ifndef ROBOEYE_MIN_DELTA_T_MS
#define ROBOEYE_MIN_DELTA_T_MS 10
#endif
#ifndef ROBOEYE_MAX_DELTA_T_MS
#define ROBOEYE_MAX_DELTA_T_MS 30
#endif
#ifndef ROBOEYE_MOVE_DELTA_T_MS
#define ROBOEYE_MOVE_DELTA_T_MS 20  // step delay of INITIALIZE, HOME and RELEASE moves
#endif
#ifndef ROBOEYE_OVERSHOOT_DEG
#define ROBOEYE_OVERSHOOT_DEG 5  // base overshoot of keypoint moves (RoboEye IV-C)
#endif

// ROBOEYE_MAX_POINTS: trajectory points kept in RAM (6 bytes each), reported in the banner;
// chosen so that at least 512 bytes of the Uno's 2 KB stay free for the stack (make size).
#ifdef ROBOEYE_PCA9685
#ifndef ROBOEYE_MAX_POINTS
#define ROBOEYE_MAX_POINTS 140  // Wire's buffers take 160 bytes
#endif
// Visarm (-90..90 on the arm = 0..180 here): base -80..90, shoulder -80..80, gripper 65..90.
#ifndef ROBOEYE_HOME
#define ROBOEYE_HOME {90, 90, 90, 90, 90, 180}
#endif
#ifndef ROBOEYE_LIMIT_MIN
#define ROBOEYE_LIMIT_MIN {10, 10, 0, 0, 0, 155}
#endif
#ifndef ROBOEYE_LIMIT_MAX
#define ROBOEYE_LIMIT_MAX {180, 170, 180, 180, 180, 180}
#endif
#ifndef ROBOEYE_SOFT_START
#define ROBOEYE_SOFT_START 0
#endif
#else
#ifndef ROBOEYE_MAX_POINTS
#define ROBOEYE_MAX_POINTS 170  // as RoboEye
#endif
// Braccio: shoulder 15..165, gripper 10 (open) .. 73 (closed); nominal home.
#ifndef ROBOEYE_HOME
#define ROBOEYE_HOME {90, 90, 90, 90, 90, 73}
#endif
#ifndef ROBOEYE_LIMIT_MIN
#define ROBOEYE_LIMIT_MIN {0, 15, 0, 0, 0, 10}
#endif
#ifndef ROBOEYE_LIMIT_MAX
#define ROBOEYE_LIMIT_MAX {180, 165, 180, 180, 180, 73}
#endif
#ifndef ROBOEYE_SOFT_START
#define ROBOEYE_SOFT_START 1
#endif
#endif

// The soft start on pin 12 (Braccio shield): 80 us high / 450 us low until 2 s, then
// 75 / 430 until 6 s, then HIGH.
const uint16_t kSoftStartPhase1Ms = 2000;
const uint16_t kSoftStartMs = 6000;
