#include "frame.h"

#include <string.h>

#include "crc16.h"

using namespace proto;

void FrameParser::feed(uint8_t byte, uint32_t nowMs, FrameSink& sink) {
  if (n_ == 0) {
    if (byte != kSof) return;  // hunting
    sofMs_ = nowMs;
  }
  buf_[n_++] = byte;
  scan(nowMs, sink);
}

void FrameParser::poll(uint32_t nowMs, FrameSink& sink) {
  if (n_ != 0 && nowMs - sofMs_ > kFrameTimeoutMs) {
    consume(1, nowMs);
    scan(nowMs, sink);
  }
}

// Removes count bytes, then everything up to the next SOF. A candidate found by the rescan
// gets a fresh timeout.
void FrameParser::consume(uint8_t count, uint32_t nowMs) {
  uint8_t start = count;
  while (start < n_ && buf_[start] != kSof) ++start;
  n_ = static_cast<uint8_t>(n_ - start);
  memmove(buf_, buf_ + start, n_);
  sofMs_ = nowMs;
}

void FrameParser::scan(uint32_t nowMs, FrameSink& sink) {
  while (n_ >= 2) {
    const uint8_t len = buf_[1];
    if (len > kMaxPayload) {
      consume(1, nowMs);
      sink.onFrameError(E_BAD_LENGTH, 0);
      continue;
    }
    const uint8_t total = static_cast<uint8_t>(kHeaderSize + len + kCrcSize);
    if (n_ < total) return;
    const uint16_t expected = crc16(buf_ + 1, static_cast<uint16_t>(len + 3));
    const uint16_t got = static_cast<uint16_t>(buf_[kHeaderSize + len] | (buf_[kHeaderSize + len + 1] << 8));
    if (expected != got) {
      const uint8_t seq = buf_[2];
      consume(1, nowMs);
      sink.onFrameError(E_BAD_CRC, seq);
      continue;
    }
    sink.onFrame(buf_[2], buf_[3], buf_ + kHeaderSize, len);  // the sink never feeds us
    consume(total, nowMs);
  }
}

uint8_t encodeFrame(uint8_t seq, uint8_t type, const uint8_t* payload, uint8_t len, uint8_t* out) {
  out[0] = kSof;
  out[1] = len;
  out[2] = seq;
  out[3] = type;
  if (len) memcpy(out + kHeaderSize, payload, len);
  const uint16_t crc = crc16(out + 1, static_cast<uint16_t>(len + 3));
  out[kHeaderSize + len] = static_cast<uint8_t>(crc & 0xFF);
  out[kHeaderSize + len + 1] = static_cast<uint8_t>(crc >> 8);
  return static_cast<uint8_t>(kHeaderSize + len + kCrcSize);
}
