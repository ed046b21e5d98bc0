"""Errors of the firmware link and the drivers, each with a message a person can act on."""

from __future__ import annotations

from roboeye.control.frames import ErrorCode, MsgType, State, enum_name
from roboeye.errors import UserError

_MEANING = {
    ErrorCode.BAD_CRC: "frame CRC mismatch",
    ErrorCode.BAD_LENGTH: "frame length wrong for its type",
    ErrorCode.BAD_TYPE: "unknown message type",
    ErrorCode.BAD_STATE: "command not accepted in this state",
    ErrorCode.LIMITS: "a point is outside the firmware's joint limits",
    ErrorCode.CAPACITY: "more points than the firmware can hold",
    ErrorCode.BAD_PAYLOAD: "a field is out of range",
    ErrorCode.TRAJ_MISMATCH: "trajectory points missing, data CRC or traj_id mismatch",
    ErrorCode.WATCHDOG: "host went silent while the arm moved: holding",
    ErrorCode.ESTOP: "emergency stop",
}


def describe_error(code: int) -> str:
    name = enum_name(ErrorCode, code)
    meaning = _MEANING.get(code)  # type: ignore[call-overload]
    return f"{name} ({meaning})" if meaning else name


class ArmError(Exception):
    """Base of every error reported by a driver or the link."""


class LinkTimeout(ArmError):
    """No reply after every retransmission."""


class LinkLost(ArmError):
    """The serial port closed or failed (unplugged, or never opened)."""


class FirmwareReset(ArmError):
    """The firmware rebooted (banner, or uptime going backwards); pending work is lost."""


class FirmwareNak(ArmError):
    """The firmware refused a command; `code` is the ErrorCode it sent."""

    def __init__(self, command: int, code: int, state: int) -> None:
        self.command = command
        self.code = code
        self.state = state
        super().__init__(
            f"firmware refused {enum_name(MsgType, command)}: {describe_error(code)}"
            f" (firmware state {enum_name(State, state)})"
        )


class MotionFailed(ArmError):
    """A motion started but did not complete (e-stop, watchdog, timeout waiting for its end)."""

    def __init__(self, message: str, code: int = ErrorCode.NONE) -> None:
        self.code = code
        super().__init__(message)


class TrajectoryRejected(ArmError, ValueError):
    """Refused by the host before sending: the firmware's banner says it would NAK it.
    `code` is the ErrorCode the firmware would send (LIMITS, CAPACITY, BAD_PAYLOAD)."""

    def __init__(self, message: str, code: int) -> None:
        self.code = code
        super().__init__(message)


class NotSupported(ArmError):
    """The driver's firmware has no such command."""


class ProtocolError(ArmError):
    """The firmware sent something the protocol does not allow."""


class ServoOutOfRange(UserError, ValueError):
    """A commanded servo value outside the limits the driver was given (or its firmware's
    published range): refused before anything is sent."""
