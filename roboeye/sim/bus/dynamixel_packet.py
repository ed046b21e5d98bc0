"""Dynamixel Protocol 2.0 packets, from the ROBOTIS e-Manual (Protocol 2.0 page):

    FF FF FD 00 | ID | LEN_L LEN_H | INST | PARAM... | CRC_L CRC_H

LEN counts INST, the (stuffed) parameters and the CRC. The CRC is CRC-16 with polynomial
0x8005 (x^16 + x^15 + x^2 + 1), initial value 0, no reflection, over every byte from the
header to the last parameter. Byte stuffing: wherever FF FF FD appears after the header
(in INST/PARAM), an extra FD is inserted, so the header pattern never occurs inside a packet.
A status packet has INST 0x55 and the error byte first among its parameters.
"""

from __future__ import annotations

from dataclasses import dataclass

from roboeye.sim.bus.stream import StreamReader

HEADER = b"\xff\xff\xfd\x00"
BROADCAST_ID = 0xFE
INST_STATUS = 0x55


def _crc_table() -> list[int]:
    table = []
    for byte in range(256):
        crc = byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x8005) if crc & 0x8000 else crc << 1
        table.append(crc & 0xFFFF)
    return table


_TABLE = _crc_table()


def crc16(data: bytes, crc: int = 0) -> int:
    for byte in data:
        crc = ((crc << 8) ^ _TABLE[((crc >> 8) ^ byte) & 0xFF]) & 0xFFFF
    return crc


def stuff(body: bytes) -> bytes:
    """Insert FD after each FF FF FD in `body` (INST and parameters)."""
    out = bytearray()
    for byte in body:
        out.append(byte)
        if byte == 0xFD and out[-3:-1] == b"\xff\xff":
            out.append(0xFD)
    return bytes(out)


def unstuff(body: bytes) -> bytes:
    """Remove the FD that follows each FF FF FD (the inverse of `stuff`)."""
    out = bytearray()
    i = 0
    while i < len(body):
        out.append(body[i])
        if body[i] == 0xFD and out[-3:-1] == b"\xff\xff" and i + 1 < len(body) \
                and body[i + 1] == 0xFD:
            i += 1
        i += 1
    return bytes(out)


def encode(servo_id: int, instruction: int, params: bytes = b"") -> bytes:
    """One packet (instruction or status), stuffed and with its CRC."""
    body = stuff(bytes([instruction]) + params)
    length = len(body) + 2
    head = HEADER + bytes([servo_id, length & 0xFF, length >> 8])
    crc = crc16(head + body)
    return head + body + bytes([crc & 0xFF, crc >> 8])


def encode_status(servo_id: int, error: int, params: bytes = b"") -> bytes:
    return encode(servo_id, INST_STATUS, bytes([error]) + params)


@dataclass(frozen=True)
class Packet:
    servo_id: int
    instruction: int
    params: bytes  # unstuffed
    crc_ok: bool


class PacketReader(StreamReader[Packet]):
    """Splits a byte stream into packets. A packet whose CRC fails is returned with
    `crc_ok=False` (the servo answers a CRC error when it is addressed); bytes before a
    header, and a header whose length is implausible, are skipped."""

    HEADER = HEADER[:3]  # FF FF FD; the reserved byte after it is checked with the length
    MAX_LENGTH = 1024

    def _length(self, buf: bytearray) -> int | None:
        if len(buf) < 7:
            return None
        length = buf[5] | buf[6] << 8
        return 7 + length if buf[3] == 0 and 3 <= length <= self.MAX_LENGTH else 0

    def _packet(self, frame: bytes) -> Packet:
        crc_ok = crc16(frame[:-2]) == (frame[-2] | frame[-1] << 8)
        body = unstuff(frame[7:-2])
        return Packet(frame[4], body[0], body[1:], crc_ok)
