"""The arm link of the daemon: one driver (roboeye.control.driver), its state, and its events.

Commands are serialised by a lock (a driver runs one at a time); `estop` bypasses it. While
the daemon's e-stop latch is set every command that can move the arm is refused here, below
every caller (tasks, requests, recoveries), whatever the driver. Who commands the arm (a task,
or one `home`/`jog`/`release` request) is decided by `ArmOwnership`, one owner at a time. The
FSM mirror's events (transitions with their ACKs, resets, link changes) go to the event bus.
"""

from __future__ import annotations

import asyncio
import contextlib
from collections import deque
from collections.abc import AsyncIterator, Iterator, Sequence
from typing import Any

import numpy as np

from roboeye.control.driver import ArmDriver, ArmState
from roboeye.control.errors import ArmError
from roboeye.control.transport import LinkFactory, serial_factory
from roboeye.daemon.config import ArmConfig
from roboeye.daemon.estop import EStopLatch
from roboeye.daemon.events import EventBus
from roboeye.daemon.service import log
from roboeye.errors import UserError
from roboeye.kinematics.safety import check_path
from roboeye.kinematics.trajectory import roboeye_path
from roboeye.profiles import RobotProfile

MOVING = ("INITIALIZE", "POINTWISE_TRAJECTORY", "KEYPOINTS_TRAJECTORY", "RELEASE", "MOVING")


def build_driver(config: ArmConfig, profile: RobotProfile,
                 factory: LinkFactory | None = None) -> ArmDriver:
    if config.driver in ("dynamixel", "feetech"):  # the vendor's SDK opens the port itself
        from roboeye.control.driver_bus import BusOptions, bus_driver

        options = BusOptions(estop=config.estop, tolerance_deg=config.tolerance_deg,
                             deadband_deg=config.deadband_deg,
                             time_factor=2.0 * config.time_scale)
        return bus_driver(profile, config.port, options, config.calibration,
                          vendor=config.driver)
    factory = factory or serial_factory(config.port)
    home = tuple(round(v) for v in profile.home_servo_deg)
    if config.driver == "visarm":
        from roboeye.control.driver_visarm import VisarmDriver

        return VisarmDriver(factory, home_deg=home, reset_wait_s=config.reset_wait_s)
    if config.driver == "roboeye-legacy":
        from roboeye.control.driver_legacy import LegacyRoboEyeDriver

        return LegacyRoboEyeDriver(factory, reset_wait_s=config.reset_wait_s)
    from roboeye.control.driver_roboeye import RoboEyeDriver
    from roboeye.control.mirror import MirrorConfig

    return RoboEyeDriver(factory, MirrorConfig(reply_timeout_s=config.reply_timeout_s,
                                               time_scale=config.time_scale,
                                               connect_timeout_s=config.connect_timeout_s))


class ArmBusy(Exception):
    """Someone else commands the arm (a task, or another request's motion)."""


class ArmOwnership:
    """One owner of the arm at a time. Claims test and set without an await in between, so
    on the event loop they are atomic: a `jog` and a task started together cannot both run."""

    def __init__(self) -> None:
        self.owner: str | None = None
        self._free = asyncio.Event()
        self._free.set()

    def _take(self, who: str) -> None:
        self.owner = who
        self._free.clear()

    def _let_go(self) -> None:
        self.owner = None
        self._free.set()

    @contextlib.contextmanager
    def claim_now(self, who: str) -> Iterator[None]:
        """Own the arm for the block, or ArmBusy at once (an operator's request)."""
        if self.owner is not None:
            raise ArmBusy(f"{who}: the arm is busy with {self.owner} (cancel it first)")
        self._take(who)
        try:
            yield
        finally:
            self._let_go()

    @contextlib.asynccontextmanager
    async def claim(self, who: str) -> AsyncIterator[None]:
        """Own the arm for the block, once its current owner lets go (the task runner)."""
        while self.owner is not None:
            await self._free.wait()
        self._take(who)
        try:
            yield
        finally:
            self._let_go()


class ArmLink:
    def __init__(self, config: ArmConfig, profile: RobotProfile, bus: EventBus,
                 latch: EStopLatch, factory: LinkFactory | None = None) -> None:
        self.config = config
        self.profile = profile
        self.bus = bus
        self.latch = latch
        self.ownership = ArmOwnership()
        self.driver = build_driver(config, profile, factory)
        self.state: str = "UNKNOWN"
        self.servo_deg: tuple[float, ...] | None = None
        self.moving = False
        self.transitions: deque[dict[str, Any]] = deque(maxlen=20)
        self._lock = asyncio.Lock()
        self.delta_t_ms = int(config.step_delay_ms or profile.step_delay_ms_default)
        gripper = profile.gripper.servo_limits_deg
        lo = [j.servo_limits_deg[0] for j in profile.joints] + [min(gripper)]
        hi = [j.servo_limits_deg[1] for j in profile.joints] + [max(gripper)]
        self.limits_deg = (np.array(lo), np.array(hi))

    @property
    def mirror(self):
        return getattr(self.driver, "mirror", None)

    def live_servo_deg(self) -> tuple[float, ...] | None:
        """Where the servos are commanded now: during a motion the firmware's STATUS replies
        (our firmware, polled by the mirror while it moves), else the last confirmed pose."""
        mirror = self.mirror
        if self.moving and mirror is not None and mirror.joints is not None:
            return tuple(float(v) for v in mirror.joints)
        return self.servo_deg

    def _update(self, state: ArmState) -> ArmState:
        if state.state != self.state:
            self.transitions.append({"t_s": round(asyncio.get_running_loop().time(), 3),
                                     "from": self.state, "to": state.state, "acked": True})
        self.state = state.state
        if state.servo_deg is not None:
            self.servo_deg = tuple(float(v) for v in state.servo_deg)
        return state

    async def connect(self) -> ArmState:
        return self._update(await self.driver.connect())

    async def close(self) -> None:
        with contextlib.suppress(ArmError):
            await self.driver.close()

    async def _run(self, what: str, coro_factory) -> ArmState:
        async with self._lock:
            self.latch.require_clear(what)  # also after waiting for the lock
            self.moving = True
            try:
                return self._update(await coro_factory())
            finally:
                self.moving = False
                log.debug("arm command", command=what, fsm=self.state)

    async def status(self) -> ArmState:
        async with self._lock:
            return self._update(await self.driver.status())

    async def ensure_ready(self) -> ArmState:
        """Bring the arm to READY from whatever state it is in (a known state to plan from)."""
        state = await self.status()
        if state.state == "ERROR_STATE":
            state = await self._run("recover", self.driver.recover)
        if state.state in ("NOP", "START", "UNKNOWN", "RELEASE"):
            state = await self._run("initialize", self.driver.initialize)
        if state.state != "READY":
            state = await self.status()
        return state

    async def execute(self, keypoints: Sequence[Sequence[float]]) -> ArmState:
        points = [[int(v) for v in np.rint(k)] for k in keypoints]
        return await self._run("keypoints", lambda: self.driver.execute_keypoints(
            points, self.delta_t_ms))

    async def home(self) -> ArmState:
        return await self._run("home", self.driver.home)

    async def release(self) -> ArmState:
        return await self._run("release", self.driver.release)

    async def estop(self) -> ArmState:
        """Real time: not behind the command lock (it stops whatever the lock holder runs)."""
        return self._update(await self.driver.estop())

    async def stop_if_moving(self) -> None:
        if self.moving:
            with contextlib.suppress(ArmError):
                await self.estop()

    async def jog(self, joint: int | str, step_deg: float) -> ArmState:
        if self.servo_deg is None:
            raise UserError("jog: the arm's position is not known yet")
        index = len(self.servo_deg) - 1 if joint == "gripper" else joint
        if not isinstance(index, int) or not 0 <= index < len(self.servo_deg):
            raise UserError(f"jog: field 'joint' = {joint!r}: expected 0..{len(self.servo_deg) - 2}"
                            " or \"gripper\"")
        target = np.array(self.servo_deg)
        target[index] += step_deg
        lo, hi = self.limits_deg
        if not lo[index] <= target[index] <= hi[index]:
            raise UserError(f"jog: joint {joint} to {target[index]:g} deg is outside the servo "
                            f"limits {lo[index]:g}..{hi[index]:g}")
        self._check_jog_path(np.array(self.servo_deg), target)
        return await self.execute([target])

    def _check_jog_path(self, start_deg: np.ndarray, target_deg: np.ndarray) -> None:
        """The ground and joint-radius checks of every plan, on the path the firmware will
        take. From a pose that already breaks them (the arm was stopped low, or moved by
        hand) a jog is allowed only if it comes no closer to the table anywhere on its way."""
        path = roboeye_path(self.profile, [start_deg, target_deg], self.delta_t_ms)
        report = check_path(self.profile, path, ["the arm", "the jog's target"])
        if report.ok:
            return
        at_start = check_path(self.profile, roboeye_path(
            self.profile, [start_deg, start_deg], self.delta_t_ms), ["the arm", "the arm"])
        if at_start.ok or report.min_clearance_m < at_start.min_clearance_m - 1e-6:
            raise UserError(f"jog refused: {report.violations[0].describe()}")

    async def watch(self) -> None:
        """Forward the mirror's events to the bus and keep the state current (a supervised
        task of the daemon)."""
        from roboeye.control.mirror import LinkDown, LinkUp, ResetDetected, StateChanged

        mirror = self.mirror
        if mirror is None:  # drivers without events: poll
            while True:
                await asyncio.sleep(1.0)
                if not self._lock.locked():
                    with contextlib.suppress(ArmError):
                        await self.status()
        with mirror.subscribe() as events:
            async for event in events:
                if isinstance(event, StateChanged):
                    previous = event.previous.name if event.previous is not None else None
                    self.state = event.state.name
                    self.transitions.append({"t_s": round(asyncio.get_running_loop().time(), 3),
                                             "from": previous, "to": self.state, "acked": True})
                    if mirror.joints is not None:
                        self.servo_deg = tuple(float(v) for v in mirror.joints)
                    self.bus.publish("fsm", {"from": previous, "to": self.state,
                                             "error": int(event.error), "acked": True})
                elif isinstance(event, ResetDetected):
                    self.bus.publish("fault", {"fault": "reset", "reason": event.reason})
                elif isinstance(event, LinkDown):
                    self.bus.publish("fault", {"fault": "link_lost", "reason": event.reason})
                elif isinstance(event, LinkUp):
                    self.bus.publish("fault", {"fault": "link_up"})

    def link_status(self) -> dict[str, Any]:
        mirror = self.mirror
        out: dict[str, Any] = {"port": self.config.port, "driver": self.config.driver,
                               "connected": self.driver.lifecycle.value == "active"}
        if mirror is not None:
            out.update(connected=mirror.connected, retransmissions=mirror.stats.retransmits,
                       resets=mirror.stats.resets, reconnects=mirror.stats.reconnects)
        return out

