"""Control of the arm: the framed protocol codec, the serial transport, the async FSM mirror
of the firmware, and drivers for our firmware and two existing ones (Visarm, RoboEye)."""

from roboeye.control.frames import (
    Frame,
    FrameDecoder,
    crc16_ccitt,
    encode_frame,
)

__all__ = ["Frame", "FrameDecoder", "crc16_ccitt", "encode_frame"]
