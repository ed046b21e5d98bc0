"""Error types shared by every module.

A `UserError` is a problem with what a person gave us (a file, a field, an argument, a
target): its message names the thing and what was expected, and the CLI prints it on one
line and exits with status 2. Programming errors stay ordinary exceptions.
"""


class UserError(Exception):
    """Bad input from a person: the message names the file/field/value and what was expected."""


class ProfileError(UserError):
    """A robot, object or camera profile is missing, malformed or inconsistent."""


class CalibrationFileError(UserError):
    """A calibration file is unreadable, truncated or inconsistent."""


class UnreachableError(UserError):
    """An IK or planning target cannot be reached; `reason` says why."""

    def __init__(self, message: str, reason: str) -> None:
        super().__init__(message)
        self.reason = reason


class SourceLost(Exception):
    """A camera source stopped delivering frames (unplugged, end of a replay, device error)."""
