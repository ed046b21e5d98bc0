"""Codec of the framed firmware protocol (firmware/PROTOCOL.md, version 1).

Pure functions and small value types, no I/O: the transport, the FSM mirror, the Python
emulator and the firmware tests all share this one codec.

Frame: SOF 0xA5, LEN (0..64), SEQ, TYPE, payload, CRC-16/CCITT-FALSE (little-endian) over
LEN, SEQ, TYPE and payload. Every multi-byte field is little-endian.
"""

from __future__ import annotations

import struct
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from enum import IntEnum, IntFlag
from typing import ClassVar

SOF = 0xA5
MAX_PAYLOAD = 64
HEADER_SIZE = 4  # SOF, LEN, SEQ, TYPE
CRC_SIZE = 2
FRAME_TIMEOUT_S = 0.050  # a frame not completed within 50 ms of its SOF is dropped
PROTOCOL_VERSION = 1
N_JOINTS = 6
JOINT_NAMES = ("base", "shoulder", "elbow", "wrist pitch", "wrist roll", "gripper")
MAX_POINTS_PER_DATA = 10
ACK_DUPLICATE = 0x01
BOOT_BANNER_SEQ = 0  # the boot banner is the firmware's first frame; host SEQs are 1..255


class MsgType(IntEnum):
    """Message types; 0x10-0x1F deduplicated commands, 0x20-0x2F real-time, 0x80+ replies."""

    INITIALIZE = 0x10
    HOME = 0x11
    TRAJ_BEGIN = 0x12
    TRAJ_DATA = 0x13
    TRAJ_EXEC = 0x14
    RELEASE = 0x15
    END = 0x16
    CANCEL = 0x17
    ESTOP = 0x20
    STATUS = 0x21
    HEARTBEAT = 0x22
    BANNER_REQUEST = 0x23  # (added to version 1) replied with the BANNER, request's SEQ
    ACK = 0x80
    NAK = 0x81
    BANNER = 0x82
    STATUS_REPLY = 0x83
    STATE = 0x84
    TRAJ_DONE = 0x85


def is_realtime(msg_type: int) -> bool:
    """Real-time commands act at once and are never deduplicated."""
    return 0x20 <= msg_type <= 0x2F


class State(IntEnum):
    """Firmware states, numbered as in RoboEye."""

    START = 0
    NOP = 1
    INITIALIZE = 2
    READY = 3
    LOAD_TRAJECTORY = 4
    POINTWISE_TRAJECTORY = 5
    KEYPOINTS_TRAJECTORY = 6
    RELEASE = 7
    ERROR_STATE = 8
    END = 9


MOVING_STATES = frozenset(
    {State.INITIALIZE, State.POINTWISE_TRAJECTORY, State.KEYPOINTS_TRAJECTORY, State.RELEASE}
)


class ErrorCode(IntEnum):
    NONE = 0
    BAD_CRC = 1
    BAD_LENGTH = 2
    BAD_TYPE = 3
    BAD_STATE = 4
    LIMITS = 5
    CAPACITY = 6
    BAD_PAYLOAD = 7
    TRAJ_MISMATCH = 8
    WATCHDOG = 9
    ESTOP = 10


class TrajType(IntEnum):
    POINTWISE = 1
    KEYPOINTS = 2


class Capability(IntFlag):
    POINTWISE = 0x01
    KEYPOINTS = 0x02
    WATCHDOG = 0x04
    SOFT_START = 0x08
    PCA9685 = 0x10


def enum_name(enum_type: type[IntEnum], value: int) -> str:
    """The member name, or the raw number when the firmware sent a value we do not know."""
    try:
        return enum_type(value).name
    except ValueError:
        return f"{enum_type.__name__}({value})"


# ---------------------------------------------------------------------------------- CRC
def _crc_table() -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) if crc & 0x8000 else (crc << 1)
        table.append(crc & 0xFFFF)
    return tuple(table)


_CRC_TABLE = _crc_table()


def crc16_ccitt(data: bytes, crc: int = 0xFFFF) -> int:
    """CRC-16/CCITT-FALSE: poly 0x1021, init 0xFFFF, no reflection, no xorout."""
    for byte in data:
        crc = ((crc << 8) & 0xFFFF) ^ _CRC_TABLE[((crc >> 8) ^ byte) & 0xFF]
    return crc


# -------------------------------------------------------------------------------- frames
@dataclass(frozen=True)
class Frame:
    seq: int
    msg_type: int
    payload: bytes


def encode_frame(seq: int, msg_type: int, payload: bytes) -> bytes:
    """One frame on the wire; ValueError for a field out of range."""
    if not 0 <= seq <= 255:
        raise ValueError(f"frame seq {seq} out of range 0..255")
    if not 0 <= msg_type <= 255:
        raise ValueError(f"frame type {msg_type} out of range 0..255")
    if len(payload) > MAX_PAYLOAD:
        raise ValueError(f"frame payload of {len(payload)} bytes exceeds {MAX_PAYLOAD}")
    body = bytes((len(payload), seq, msg_type)) + bytes(payload)
    return bytes((SOF,)) + body + struct.pack("<H", crc16_ccitt(body))


@dataclass
class DecoderStats:
    """What the decoder threw away, by reason."""

    bad_crc: int = 0
    bad_length: int = 0
    timeouts: int = 0
    skipped_bytes: int = 0  # bytes before a SOF, outside any frame

    @property
    def errors(self) -> int:
        return self.bad_crc + self.bad_length + self.timeouts


@dataclass
class FrameDecoder:
    """Incremental receiver that resynchronises on garbage as PROTOCOL.md says.

    Hunts for SOF; LEN > 64 drops that SOF; a CRC mismatch drops the SOF and rescans the
    bytes after it, so a real frame hidden behind garbage is still found. With a `clock`
    (seconds, e.g. `loop.time`), a partial frame older than 50 ms when more bytes arrive is
    dropped the same way; without one, partial frames never expire.
    """

    clock: Callable[[], float] | None = None
    timeout_s: float = FRAME_TIMEOUT_S
    stats: DecoderStats = field(default_factory=DecoderStats)
    #: called with (ErrorCode.BAD_LENGTH, 0) or (ErrorCode.BAD_CRC, seq of the bad frame)
    on_error: Callable[[int, int], None] | None = None
    _buffer: bytearray = field(default_factory=bytearray, repr=False)
    _sof_time: float | None = field(default=None, repr=False)

    @property
    def errors(self) -> int:
        return self.stats.errors

    @property
    def pending(self) -> int:
        """Bytes held for an incomplete frame."""
        return len(self._buffer)

    def reset(self) -> None:
        self._buffer.clear()
        self._sof_time = None

    def feed(self, data: bytes) -> list[Frame]:
        now = self.clock() if self.clock is not None else None
        frames: list[Frame] = []
        if (
            now is not None
            and self._buffer
            and self._sof_time is not None
            and now - self._sof_time > self.timeout_s
        ):
            self.stats.timeouts += 1
            del self._buffer[:1]
            self._sof_time = None
            self._scan(frames, now)
        self._buffer += data
        self._scan(frames, now)
        return frames

    def _scan(self, frames: list[Frame], now: float | None) -> None:
        buf = self._buffer
        while buf:
            start = buf.find(SOF)
            if start < 0:
                self.stats.skipped_bytes += len(buf)
                buf.clear()
                break
            if start:
                self.stats.skipped_bytes += start
                del buf[:start]
                self._sof_time = None
            if len(buf) < 2:
                break
            length = buf[1]
            if length > MAX_PAYLOAD:
                self.stats.bad_length += 1
                if self.on_error is not None:
                    self.on_error(ErrorCode.BAD_LENGTH, 0)
                del buf[:1]
                self._sof_time = None
                continue
            total = HEADER_SIZE + length + CRC_SIZE
            if len(buf) < total:
                break
            body = bytes(buf[1 : HEADER_SIZE + length])
            (crc,) = struct.unpack_from("<H", buf, HEADER_SIZE + length)
            if crc != crc16_ccitt(body):
                self.stats.bad_crc += 1
                if self.on_error is not None:
                    self.on_error(ErrorCode.BAD_CRC, body[1])
                del buf[:1]
                self._sof_time = None
                continue
            frames.append(Frame(seq=body[1], msg_type=body[2], payload=body[3:]))
            del buf[:total]
            self._sof_time = None
        if buf and self._sof_time is None:
            self._sof_time = now


# ------------------------------------------------------------------------------ payloads
class PayloadError(ValueError):
    """A payload whose length or fields do not match its type."""


Joints = tuple[int, int, int, int, int, int]


def _joints(values: Sequence[int], name: str = "joints") -> Joints:
    if len(values) != N_JOINTS:
        raise PayloadError(f"{name}: expected {N_JOINTS} values, got {len(values)}")
    for value in values:
        if not 0 <= int(value) <= 255:
            raise PayloadError(f"{name}: value {value} out of range 0..255")
    return tuple(int(v) for v in values)  # type: ignore[return-value]


def _unpack(fmt: str, payload: bytes, what: str) -> tuple:
    if len(payload) != struct.calcsize(fmt):
        raise PayloadError(
            f"{what} payload: expected {struct.calcsize(fmt)} bytes, got {len(payload)}"
        )
    return struct.unpack(fmt, payload)


@dataclass(frozen=True)
class Ack:
    FORMAT: ClassVar[str] = "<BB"
    state: int
    flags: int = 0

    @property
    def duplicate(self) -> bool:
        return bool(self.flags & ACK_DUPLICATE)

    def encode(self) -> bytes:
        return struct.pack(self.FORMAT, self.state, self.flags)

    @classmethod
    def decode(cls, payload: bytes) -> Ack:
        return cls(*_unpack(cls.FORMAT, payload, "ACK"))


@dataclass(frozen=True)
class Nak:
    FORMAT: ClassVar[str] = "<BB"
    error: int
    state: int

    def encode(self) -> bytes:
        return struct.pack(self.FORMAT, self.error, self.state)

    @classmethod
    def decode(cls, payload: bytes) -> Nak:
        return cls(*_unpack(cls.FORMAT, payload, "NAK"))


@dataclass(frozen=True)
class Banner:
    """At boot with SEQ 0 (`BOOT_BANNER_SEQ`); as the reply to BANNER_REQUEST with its SEQ."""

    FORMAT: ClassVar[str] = "<BBBH6s6s6sHHH"
    protocol_version: int
    capabilities: int
    n_joints: int
    max_points: int
    home: Joints
    limit_min: Joints
    limit_max: Joints
    watchdog_ms: int
    min_delta_t_ms: int
    max_delta_t_ms: int

    def encode(self) -> bytes:
        return struct.pack(
            self.FORMAT,
            self.protocol_version,
            self.capabilities,
            self.n_joints,
            self.max_points,
            bytes(_joints(self.home, "home")),
            bytes(_joints(self.limit_min, "limit_min")),
            bytes(_joints(self.limit_max, "limit_max")),
            self.watchdog_ms,
            self.min_delta_t_ms,
            self.max_delta_t_ms,
        )

    @classmethod
    def decode(cls, payload: bytes) -> Banner:
        v, caps, n, max_pts, home, lo, hi, wd, dt_min, dt_max = _unpack(
            cls.FORMAT, payload, "BANNER"
        )
        return cls(v, caps, n, max_pts, tuple(home), tuple(lo), tuple(hi), wd, dt_min, dt_max)


@dataclass(frozen=True)
class Status:
    FORMAT: ClassVar[str] = "<BB6sHHHHI"
    state: int
    last_error: int
    joints: Joints
    free_capacity: int
    running_traj_id: int
    last_done_traj_id: int
    progress: int
    uptime_ms: int

    def encode(self) -> bytes:
        return struct.pack(
            self.FORMAT,
            self.state,
            self.last_error,
            bytes(_joints(self.joints)),
            self.free_capacity,
            self.running_traj_id,
            self.last_done_traj_id,
            self.progress,
            self.uptime_ms & 0xFFFFFFFF,
        )

    @classmethod
    def decode(cls, payload: bytes) -> Status:
        state, err, joints, free, running, done, progress, uptime = _unpack(
            cls.FORMAT, payload, "STATUS"
        )
        return cls(state, err, tuple(joints), free, running, done, progress, uptime)


@dataclass(frozen=True)
class StateEvent:
    FORMAT: ClassVar[str] = "<BBB"
    previous: int
    next: int
    error: int

    def encode(self) -> bytes:
        return struct.pack(self.FORMAT, self.previous, self.next, self.error)

    @classmethod
    def decode(cls, payload: bytes) -> StateEvent:
        return cls(*_unpack(cls.FORMAT, payload, "STATE"))


@dataclass(frozen=True)
class TrajDone:
    FORMAT: ClassVar[str] = "<HB6s"
    traj_id: int
    result: int
    joints: Joints

    def encode(self) -> bytes:
        return struct.pack(self.FORMAT, self.traj_id, self.result, bytes(_joints(self.joints)))

    @classmethod
    def decode(cls, payload: bytes) -> TrajDone:
        traj_id, result, joints = _unpack(cls.FORMAT, payload, "TRAJ_DONE")
        return cls(traj_id, result, tuple(joints))


@dataclass(frozen=True)
class TrajBegin:
    FORMAT: ClassVar[str] = "<BHHH"
    traj_type: int
    n_points: int
    delta_t_ms: int
    traj_id: int

    def encode(self) -> bytes:
        return struct.pack(
            self.FORMAT, self.traj_type, self.n_points, self.delta_t_ms, self.traj_id
        )

    @classmethod
    def decode(cls, payload: bytes) -> TrajBegin:
        return cls(*_unpack(cls.FORMAT, payload, "TRAJ_BEGIN"))


@dataclass(frozen=True)
class TrajData:
    start_index: int
    points: tuple[Joints, ...]

    def encode(self) -> bytes:
        if not 1 <= len(self.points) <= MAX_POINTS_PER_DATA:
            raise PayloadError(
                f"TRAJ_DATA: 1..{MAX_POINTS_PER_DATA} points, got {len(self.points)}"
            )
        return struct.pack("<H", self.start_index) + b"".join(
            bytes(_joints(p, "point")) for p in self.points
        )

    @classmethod
    def decode(cls, payload: bytes) -> TrajData:
        count, rest = divmod(len(payload) - 2, N_JOINTS)
        if len(payload) < 2 or rest or not 1 <= count <= MAX_POINTS_PER_DATA:
            raise PayloadError(
                f"TRAJ_DATA payload: expected 2 + k*6 bytes with k in 1..{MAX_POINTS_PER_DATA},"
                f" got {len(payload)}"
            )
        (start,) = struct.unpack_from("<H", payload)
        points = tuple(
            tuple(payload[2 + i * N_JOINTS : 2 + (i + 1) * N_JOINTS]) for i in range(count)
        )
        return cls(start, points)  # type: ignore[arg-type]


@dataclass(frozen=True)
class TrajExec:
    FORMAT: ClassVar[str] = "<HH"
    traj_id: int
    data_crc: int

    def encode(self) -> bytes:
        return struct.pack(self.FORMAT, self.traj_id, self.data_crc)

    @classmethod
    def decode(cls, payload: bytes) -> TrajExec:
        return cls(*_unpack(cls.FORMAT, payload, "TRAJ_EXEC"))


Message = Ack | Nak | Banner | Status | StateEvent | TrajDone | TrajBegin | TrajData | TrajExec

#: Payload classes by message type; types not listed carry an empty payload.
PAYLOAD_TYPES: dict[int, type] = {
    MsgType.ACK: Ack,
    MsgType.NAK: Nak,
    MsgType.BANNER: Banner,
    MsgType.STATUS_REPLY: Status,
    MsgType.STATE: StateEvent,
    MsgType.TRAJ_DONE: TrajDone,
    MsgType.TRAJ_BEGIN: TrajBegin,
    MsgType.TRAJ_DATA: TrajData,
    MsgType.TRAJ_EXEC: TrajExec,
}

EMPTY_PAYLOAD_TYPES = frozenset(
    {
        MsgType.INITIALIZE,
        MsgType.HOME,
        MsgType.RELEASE,
        MsgType.END,
        MsgType.CANCEL,
        MsgType.ESTOP,
        MsgType.STATUS,
        MsgType.HEARTBEAT,
        MsgType.BANNER_REQUEST,
    }
)


def decode_payload(frame: Frame) -> Message | None:
    """The typed payload of a frame (None for the empty-payload commands).

    Raises PayloadError for a length that does not fit the type, or an unknown type.
    """
    cls = PAYLOAD_TYPES.get(frame.msg_type)
    if cls is not None:
        return cls.decode(frame.payload)
    if frame.msg_type in EMPTY_PAYLOAD_TYPES:
        if frame.payload:
            raise PayloadError(
                f"{enum_name(MsgType, frame.msg_type)} payload: expected 0 bytes,"
                f" got {len(frame.payload)}"
            )
        return None
    raise PayloadError(f"unknown message type 0x{frame.msg_type:02X}")


def points_crc(points: Sequence[Sequence[int]]) -> int:
    """The TRAJ_EXEC data_crc: CRC-16 over all point bytes in order."""
    return crc16_ccitt(b"".join(bytes(_joints(p, "point")) for p in points))
