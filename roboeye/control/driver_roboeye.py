"""The driver of our firmware: a thin face of the FSM mirror."""

from __future__ import annotations

from collections.abc import Sequence

from roboeye.control.driver import ArmDriver, ArmState, Lifecycle, state_name
from roboeye.control.errors import LinkLost
from roboeye.control.frames import ErrorCode, State, Status, enum_name
from roboeye.control.mirror import FirmwareMirror, MirrorConfig, Subscription
from roboeye.control.transport import LinkFactory


def _arm_state(status: Status) -> ArmState:
    """`error` says why the arm is in ERROR_STATE; elsewhere the firmware's last_error is
    only the latest refused command's (the connect-time CANCEL's, often) and is left out."""
    in_error = status.state == State.ERROR_STATE
    error = enum_name(ErrorCode, status.last_error) if in_error else None
    return ArmState(state_name(status.state), tuple(status.joints), error)


class RoboEyeDriver(ArmDriver):
    name = "roboeye"

    def __init__(self, factory: LinkFactory, config: MirrorConfig | None = None) -> None:
        super().__init__()
        self.mirror = FirmwareMirror(factory, config)

    def subscribe(self) -> Subscription:
        return self.mirror.subscribe()

    async def connect(self) -> ArmState:
        try:
            status = await self.mirror.connect()
        except LinkLost:
            self.lifecycle = Lifecycle.ERROR
            raise
        self.lifecycle = Lifecycle.ACTIVE
        return _arm_state(status)

    async def close(self) -> None:
        await self.mirror.close()
        self.lifecycle = Lifecycle.FINALIZED

    def _track_link(self) -> None:
        # The mirror reconnects by itself; the lifecycle mirrors whether the link is up.
        if self.lifecycle in (Lifecycle.ACTIVE, Lifecycle.ERROR):
            self.lifecycle = Lifecycle.ACTIVE if self.mirror.connected else Lifecycle.ERROR

    async def status(self) -> ArmState:
        self._track_link()
        return _arm_state(await self.mirror.status())

    async def initialize(self) -> ArmState:
        return _arm_state(await self.mirror.initialize())

    async def home(self) -> ArmState:
        return _arm_state(await self.mirror.home())

    async def execute_keypoints(
        self, points_servo_deg: Sequence[Sequence[int]], delta_t_ms: int
    ) -> ArmState:
        await self.mirror.execute_keypoints(points_servo_deg, delta_t_ms)
        return await self.status()

    async def execute_pointwise(
        self, points_servo_deg: Sequence[Sequence[int]], delta_t_ms: int
    ) -> ArmState:
        await self.mirror.execute_pointwise(points_servo_deg, delta_t_ms)
        return await self.status()

    async def release(self) -> ArmState:
        return _arm_state(await self.mirror.release())

    async def estop(self) -> ArmState:
        return _arm_state(await self.mirror.estop())
