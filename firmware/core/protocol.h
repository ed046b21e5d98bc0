// Wire protocol constants of firmware/PROTOCOL.md (version 1). Shared by the AVR and host builds.
#pragma once
#include <stdint.h>

namespace proto {

const uint8_t kSof = 0xA5;
const uint8_t kMaxPayload = 64;
const uint8_t kHeaderSize = 4;  // SOF, LEN, SEQ, TYPE
const uint8_t kCrcSize = 2;
const uint8_t kMaxFrame = kHeaderSize + kMaxPayload + kCrcSize;
const uint8_t kVersion = 1;
const uint8_t kJoints = 6;
const uint8_t kMaxPointsPerData = 10;
const uint16_t kFrameTimeoutMs = 50;

enum State : uint8_t {
  START = 0,
  NOP = 1,
  INITIALIZE = 2,
  READY = 3,
  LOAD_TRAJECTORY = 4,
  POINTWISE_TRAJECTORY = 5,
  KEYPOINTS_TRAJECTORY = 6,
  RELEASE = 7,
  ERROR_STATE = 8,
  END = 9,
};

enum Type : uint8_t {
  T_INITIALIZE = 0x10,
  T_HOME = 0x11,
  T_TRAJ_BEGIN = 0x12,
  T_TRAJ_DATA = 0x13,
  T_TRAJ_EXEC = 0x14,
  T_RELEASE = 0x15,
  T_END = 0x16,
  T_CANCEL = 0x17,
  T_ESTOP = 0x20,
  T_STATUS = 0x21,
  T_HEARTBEAT = 0x22,
  T_BANNER_REQUEST = 0x23,  // (added) the BANNER again, as the reply
  T_ACK = 0x80,
  T_NAK = 0x81,
  T_BANNER = 0x82,
  T_STATUS_REPLY = 0x83,
  T_STATE = 0x84,
  T_TRAJ_DONE = 0x85,
};

enum Error : uint8_t {
  E_NONE = 0,
  E_BAD_CRC = 1,
  E_BAD_LENGTH = 2,
  E_BAD_TYPE = 3,
  E_BAD_STATE = 4,
  E_LIMITS = 5,
  E_CAPACITY = 6,
  E_BAD_PAYLOAD = 7,
  E_TRAJ_MISMATCH = 8,
  E_WATCHDOG = 9,
  E_ESTOP = 10,
};

enum TrajType : uint8_t { TRAJ_POINTWISE = 1, TRAJ_KEYPOINTS = 2 };

const uint8_t kAckDuplicate = 0x01;

enum Capability : uint8_t {
  CAP_POINTWISE = 0x01,
  CAP_KEYPOINTS = 0x02,
  CAP_WATCHDOG = 0x04,
  CAP_SOFT_START = 0x08,
  CAP_PCA9685 = 0x10,
};

// Payload sizes of the firmware's frames.
const uint8_t kBannerSize = 29;
const uint8_t kStatusSize = 20;

inline bool isDeduplicated(uint8_t type) { return type >= 0x10 && type <= 0x1F; }
inline bool isRealtime(uint8_t type) { return type >= 0x20 && type <= 0x2F; }

}  // namespace proto
