// Framing of PROTOCOL.md: an incremental, resynchronising receiver and an encoder.
#pragma once
#include <stdint.h>

#include "protocol.h"

// Receives what the parser finds. The payload pointer is valid only during the call.
class FrameSink {
 public:
  virtual void onFrame(uint8_t seq, uint8_t type, const uint8_t* payload, uint8_t len) = 0;
  // A framing error: BAD_LENGTH (seq unknown: 0) or BAD_CRC (seq as received, untrusted).
  virtual void onFrameError(uint8_t error, uint8_t seq) = 0;
};

class FrameParser {
 public:
  FrameParser() : n_(0), sofMs_(0) {}
  void feed(uint8_t byte, uint32_t nowMs, FrameSink& sink);
  // Drops a frame not completed within kFrameTimeoutMs of its SOF (then rescans its bytes).
  void poll(uint32_t nowMs, FrameSink& sink);
  uint8_t pending() const { return n_; }

 private:
  void scan(uint32_t nowMs, FrameSink& sink);
  void consume(uint8_t count, uint32_t nowMs);

  uint8_t buf_[proto::kMaxFrame];
  uint8_t n_;
  uint32_t sofMs_;
};

// Writes one frame into out (at least kMaxFrame bytes); returns its size. len <= kMaxPayload.
uint8_t encodeFrame(uint8_t seq, uint8_t type, const uint8_t* payload, uint8_t len, uint8_t* out);
