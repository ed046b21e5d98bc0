"""Feetech SCS/STS packets, from Feetech's protocol manual (FT-SCS communication protocol):

    FF FF | ID | LEN | INST | PARAM... | CHECKSUM

LEN counts INST (or the error byte of a status packet), the parameters and the checksum;
CHECKSUM = ~(ID + LEN + INST + PARAM...) & 0xFF. There is no byte stuffing; a status
packet carries the servo's status byte where an instruction packet has INST.
"""

from __future__ import annotations

from dataclasses import dataclass

from roboeye.sim.bus.stream import StreamReader

HEADER = b"\xff\xff"
BROADCAST_ID = 0xFE


def checksum(data: bytes) -> int:
    return ~sum(data) & 0xFF


def encode(servo_id: int, instruction: int, params: bytes = b"") -> bytes:
    """One packet; for a status packet `instruction` is the error (status) byte."""
    body = bytes([servo_id, len(params) + 2, instruction]) + params
    return HEADER + body + bytes([checksum(body)])


@dataclass(frozen=True)
class Packet:
    servo_id: int
    instruction: int
    params: bytes
    checksum_ok: bool


class PacketReader(StreamReader[Packet]):
    """Splits a byte stream into packets; a packet with a wrong checksum is returned
    with `checksum_ok=False` (servos ignore it)."""

    HEADER = HEADER

    def _length(self, buf: bytearray) -> int | None:
        if len(buf) < 4:
            return None
        if buf[2] == 0xFF or buf[3] < 2:  # FF FF FF: the header starts later
            return 0
        return 4 + buf[3]

    def _packet(self, frame: bytes) -> Packet:
        return Packet(frame[2], frame[4], frame[5:-1], checksum(frame[2:-1]) == frame[-1])
