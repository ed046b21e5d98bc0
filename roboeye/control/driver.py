"""One interface for every arm firmware, with a lifecycle like ros2_control's hardware
components: UNCONFIGURED -> (connect) ACTIVE -> (close) FINALIZED, ERROR when the link is
lost. Commands return the arm's state afterwards; failures raise `ArmError` subclasses.

Servo degrees are in each firmware's own convention, as the robot profile's
`servo_limits_deg` (ours: 0..180; Visarm: -90..90), joints in order with the gripper last.
"""

from __future__ import annotations

import abc
import enum
from collections.abc import Sequence
from dataclasses import dataclass

from roboeye.control.errors import LinkLost
from roboeye.control.frames import State, enum_name
from roboeye.control.transport import BufferedReader, LinkFactory


class Lifecycle(enum.Enum):
    UNCONFIGURED = "unconfigured"
    ACTIVE = "active"
    ERROR = "error"
    FINALIZED = "finalized"


@dataclass(frozen=True)
class ArmState:
    """What a driver knows after a command: the FSM state name and the commanded angles."""

    state: str
    servo_deg: tuple[float, ...] | None
    error: str | None = None


def state_name(value: int | None) -> str:
    return "UNKNOWN" if value is None else enum_name(State, value)


class ArmDriver(abc.ABC):
    name: str = ""

    def __init__(self) -> None:
        self.lifecycle = Lifecycle.UNCONFIGURED

    @abc.abstractmethod
    async def connect(self) -> ArmState: ...

    @abc.abstractmethod
    async def close(self) -> None: ...

    @abc.abstractmethod
    async def status(self) -> ArmState: ...

    @abc.abstractmethod
    async def initialize(self) -> ArmState: ...

    @abc.abstractmethod
    async def home(self) -> ArmState: ...

    @abc.abstractmethod
    async def execute_keypoints(
        self, points_servo_deg: Sequence[Sequence[int]], delta_t_ms: int
    ) -> ArmState: ...

    @abc.abstractmethod
    async def execute_pointwise(
        self, points_servo_deg: Sequence[Sequence[int]], delta_t_ms: int
    ) -> ArmState: ...

    @abc.abstractmethod
    async def release(self) -> ArmState: ...

    @abc.abstractmethod
    async def estop(self) -> ArmState: ...

    async def recover(self) -> ArmState:
        """Out of ERROR_STATE (an e-stop, a fault) into a state `initialize` starts from.
        The firmwares leave it by RELEASE; a driver whose arm holds itself up (smart servos)
        overrides this so that recovering does not drop the arm."""
        return await self.release()

    async def __aenter__(self) -> ArmDriver:
        await self.connect()
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.close()


class StreamDriver(ArmDriver):
    """Base of the drivers that read their firmware's replies straight off the byte stream."""

    def __init__(self, factory: LinkFactory) -> None:
        super().__init__()
        self._factory = factory
        self._reader: BufferedReader | None = None

    async def _open(self) -> BufferedReader:
        try:
            link = await self._factory()
        except LinkLost:
            self.lifecycle = Lifecycle.ERROR
            raise
        self._reader = BufferedReader(link)
        return self._reader

    async def close(self) -> None:
        if self._reader is not None:
            await self._reader.link.close()
            self._reader = None
        self.lifecycle = Lifecycle.FINALIZED
