"""The daemon: concurrent supervised tasks on one event loop.

capture -> [latest frame] -> vision (off the loop) -> [latest detections] -> tracking and the
world model; the arm link's watcher; the task runner; the API server; health. Each arrow is a
one-item slot: a slow stage drops the older item and counts it, it never builds a backlog.
A task that raises is logged, counted and restarted with backoff; if the arm was moving it is
stopped first. SIGTERM/SIGINT: the current motion completes (or is stopped), the running
task goes back to the queue as interrupted, the queue is on disk, the process exits 0.
"""

from __future__ import annotations

import asyncio
import contextlib
import signal
from collections import deque
from collections.abc import Awaitable, Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Generic, TypeVar

import numpy as np

from roboeye.control.errors import ArmError, FirmwareReset, LinkLost, LinkTimeout, ProtocolError
from roboeye.control.transport import LinkFactory
from roboeye.daemon.arm import ArmLink
from roboeye.daemon.config import DaemonConfig, check_config
from roboeye.daemon.estop import EStopLatch
from roboeye.daemon.events import EventBus
from roboeye.daemon.perception import Detections, Perception, SeenObject, bound_opencv_threads
from roboeye.daemon.queue import QueueError, TaskStore
from roboeye.daemon.runner import TaskFailed, TaskRunner
from roboeye.daemon.service import log, sd_notify, watchdog_interval_s
from roboeye.daemon.sources import offload, on_virtual_time, open_source
from roboeye.errors import SourceLost, UserError
from roboeye.vision.sources import CameraSource, Frame

if TYPE_CHECKING:
    from roboeye.daemon.record import DaemonRecording

T = TypeVar("T")
SHUTDOWN_MOTION_TIMEOUT_S = 60.0
HEALTH_PERIOD_S = 0.5
CONNECT_RESETS = 3  # firmware resets tolerated while connecting
RUNNER_CRASHED = "runner crashed"  # the history note of a task the runner crashed on


class LatestSlot(Generic[T]):
    """Holds only the newest item; `dropped` counts items replaced before anyone took them."""

    def __init__(self) -> None:
        self._item: T | None = None
        self._ready = asyncio.Event()
        self.dropped = 0

    def put(self, item: T) -> None:
        if self._item is not None:
            self.dropped += 1
        self._item = item
        self._ready.set()

    async def get(self) -> T:
        while self._item is None:
            self._ready.clear()
            await self._ready.wait()
        item, self._item = self._item, None
        return item


@dataclass
class TaskHealth:
    count: int = 0
    errors: int = 0
    restarts: int = 0
    latency_ms: float | None = None
    times: deque[float] = field(default_factory=lambda: deque(maxlen=30))
    alive: bool = False

    def to_json(self, now: float) -> dict[str, Any]:
        recent = [t for t in self.times if now - t < 5.0]
        rate = (len(recent) - 1) / (recent[-1] - recent[0]) if len(recent) > 1 and \
            recent[-1] > recent[0] else 0.0
        return {"rate_hz": round(rate, 2), "latency_ms": None if self.latency_ms is None
                else round(self.latency_ms, 2), "errors": self.errors,
                "restarts": self.restarts, "alive": self.alive, "count": self.count}


class Health:
    def __init__(self) -> None:
        self.tasks: dict[str, TaskHealth] = {}

    def of(self, name: str) -> TaskHealth:
        return self.tasks.setdefault(name, TaskHealth())

    def tick(self, name: str, latency_ms: float | None = None) -> None:
        h = self.of(name)
        h.count += 1
        h.times.append(asyncio.get_running_loop().time())
        if latency_ms is not None:
            h.latency_ms = latency_ms


class Daemon:
    def __init__(self, config: DaemonConfig, *, camera_source: CameraSource | None = None,
                 link_factory: LinkFactory | None = None,
                 sim_truth: Callable[[], dict] | None = None,
                 record_path: Path | None = None) -> None:
        self.config = config
        # `roboeye config check`'s checks, all of them, before anything is opened.
        checked = check_config(config, sim_camera=camera_source is not None)
        self.profile, self.objects = checked.profile, checked.objects
        self.calibration = checked.calibration
        self.perception = Perception(config, self.profile, self.calibration, self.objects,
                                     checked.layout)
        self.source = open_source(config.camera, self.calibration.camera, camera_source,
                                  zenoh=config.zenoh)
        self.sim_truth = sim_truth
        self.bus = EventBus()
        self.health = Health()
        self.latch = EStopLatch.load(config.state_dir, self.bus)
        self.arm = ArmLink(config.arm, self.profile, self.bus, self.latch, link_factory)
        self.store: TaskStore = None  # type: ignore[assignment]  # opened in run()
        self.runner = TaskRunner(self)
        self.frames: LatestSlot[tuple[Frame, tuple[float, ...] | None]] = LatestSlot()
        self.detections: LatestSlot[Detections] = LatestSlot()
        self.latest_frame: Frame | None = None
        self.latest_detections: Detections | None = None
        self.track_latency_ms: deque[float] = deque(maxlen=300)
        self._tracked_times: deque[float] = deque(maxlen=64)
        self._tracked = asyncio.Event()
        self._tracking_idle = asyncio.Event()  # no detections waiting for or in tracking
        self._tracking_idle.set()
        self.stopping = False
        self._stop = asyncio.Event()
        self.ready = False
        self._tasks: dict[str, asyncio.Task[None]] = {}
        self.server = None
        self.cell = None  # the Zenoh cell ([zenoh] enabled = true)
        self.recording: DaemonRecording | None = None  # `roboeye run --record FILE.rrd`
        if record_path is not None:
            from roboeye.daemon.record import DaemonRecording

            self.recording = DaemonRecording(record_path, self)

    def now(self) -> float:
        return asyncio.get_running_loop().time()

    # ------------------------------------------------------------------ pipeline
    async def _capture(self) -> None:
        backoff = 0.2
        opened = False
        while True:
            try:
                if not opened:
                    await self.source.open()
                    opened = True
                frame = await self.source.read()
                backoff = 0.2
            except SourceLost as error:
                self.bus.publish("fault", {"fault": "camera_lost", "reason": str(error)})
                log.warning("camera lost, reopening", error=str(error), backoff_s=backoff)
                with contextlib.suppress(Exception):
                    await self.source.close()
                opened = False
                await asyncio.sleep(backoff)
                backoff = min(backoff * 2, 5.0)
                continue
            self.frames.put((frame, self.arm.servo_deg))
            self.health.tick("capture")

    async def _vision(self) -> None:
        # On the wall clock the next detection waits for the tracking of the last one: side
        # by side (a loaded machine, frames waiting), the two threads hand the GIL to and fro
        # at every numpy and OpenCV call, and the tracking, which ends a frame's latency,
        # took about 1.5 times as long. The frames slot keeps only the newest frame meanwhile.
        wait_for_tracking = not on_virtual_time()
        while True:
            if wait_for_tracking:
                await self._tracking_idle.wait()
            frame, servo = await self.frames.get()
            detections = await offload(self.perception.detect, frame, servo)
            self.latest_frame, self.latest_detections = frame, detections
            self._tracking_idle.clear()
            self.detections.put(detections)
            self.health.tick("vision", detections.detect_ms)

    async def _tracking(self) -> None:
        while True:
            detections = await self.detections.get()
            try:
                world = self.perception.track(detections)
            finally:  # a crash too: the vision stage must not wait for a restart
                self._tracking_idle.set()
            latency_ms = 1000.0 * (self.now() - detections.t_capture_s)
            self.track_latency_ms.append(latency_ms)
            self._tracked_times.append(detections.t_capture_s)
            self._tracked.set()
            self.health.tick("tracking", latency_ms)
            self.bus.publish("detections", {
                "frame": detections.frame_index,
                "markers": [m.marker_id for m in detections.markers],
                "blocks": [b.colour for b in detections.blocks],
                "board": detections.board_ids, "objects": [o.key for o in world]})

    async def fresh_world(self, frames: int, timeout_s: float) -> list[SeenObject]:
        """The world model once `frames` frames captured from now on have been tracked (their
        markers searched for in the whole frame: a look may be for something new)."""
        t0 = self.now()
        deadline = t0 + timeout_s
        while (fresh := sum(t >= t0 for t in self._tracked_times)) < frames:
            self.perception.search.search_everywhere(frames - fresh)
            self._tracked.clear()
            remaining = deadline - self.now()
            if remaining <= 0:
                raise TaskFailed(f"camera: fewer than {frames} fresh frames in {timeout_s:g} s")
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(self._tracked.wait(), remaining)
        return self.perception.world

    def frame_to_track_p95_ms(self) -> float | None:
        if not self.track_latency_ms:
            return None
        return float(np.percentile(np.array(self.track_latency_ms), 95))

    async def _health(self) -> None:
        interval = watchdog_interval_s()
        period = min(HEALTH_PERIOD_S, interval) if interval else HEALTH_PERIOD_S
        while True:
            await asyncio.sleep(period)
            self.health.tick("health")
            if not self.ready and self.arm.state != "UNKNOWN" and self.latest_frame is not None:
                self.ready = True
                sd_notify("READY=1\nSTATUS=arm link and camera up")
                log.info("ready", fsm=self.arm.state)
            alive = all(not t.done() for t in self._tasks.values())
            if self.ready and alive:
                sd_notify("WATCHDOG=1")

    # ------------------------------------------------------------------ supervision
    async def _supervise(self, name: str, body: Callable[[], Awaitable[None]]) -> None:
        health = self.health.of(name)
        delay = 0.1
        while True:
            health.alive = True
            try:
                await body()
                return
            except asyncio.CancelledError:
                health.alive = False
                raise
            except Exception as error:
                health.alive = False
                health.errors += 1
                health.restarts += 1
                if name == "runner" and isinstance(error, QueueError):
                    await self._queue_down(error)  # not the task's fault: it is not counted
                else:
                    log.exception("task crashed, restarting", daemon_task=name, backoff_s=delay)
                    self.bus.publish("fault", {"fault": "task_crash", "task": name,
                                               "reason": f"{type(error).__name__}: {error}"})
                    await self.arm.stop_if_moving()
                    if name == "runner":
                        await self._runner_crashed(f"{type(error).__name__}: {error}")
                await asyncio.sleep(delay)
                delay = min(delay * 2, 10.0)

    async def _runner_crashed(self, reason: str) -> None:
        """The task it ran is re-run first (interrupted), but a task that crashed the runner
        before fails: a poison task must not loop, and the queue behind it must run."""
        record, self.runner.current = self.runner.current, None
        if record is None:
            return
        crashes = 1 + sum(str(h.get("note", "")).startswith(RUNNER_CRASHED)
                          for h in record.history)
        if crashes >= 2:
            state, note = "failed", f"the runner crashed twice on this task: {reason}"
        else:
            state, note = "interrupted", f"{RUNNER_CRASHED}: {reason}"
        await _retrying(lambda: self._store_end(record.id, state, note))

    async def _queue_down(self, error: QueueError) -> None:
        """The queue's database failed the runner (locked by another process, the disk full):
        one fault, the task it ran back to the queue as interrupted, and retries with backoff
        until the queue serves the runner again."""
        log.warning("task queue unavailable, the runner waits for it", reason=str(error))
        self.bus.publish("fault", {"fault": "queue_unavailable", "reason": str(error)})
        await self.arm.stop_if_moving()
        record, self.runner.current = self.runner.current, None
        if record is not None:
            await _retrying(lambda: self._store_end(
                record.id, "interrupted", f"the task queue was unavailable: {error}"))
        await _retrying(self.store.check_usable)
        log.info("task queue available again")

    async def _store_end(self, task_id: int, state: str, note: str) -> None:
        result = {"reason": note, "objects": []} if state == "failed" else None
        await self.store.set_state(task_id, state, self.now(), note, result=result)
        self.bus.publish("task", {"id": task_id, "state": state, "reason": note})

    def _start(self, name: str, body: Callable[[], Awaitable[None]]) -> None:
        self._tasks[name] = asyncio.create_task(self._supervise(name, body), name=name)

    def request_stop(self, why: str = "stop requested") -> None:
        if not self.stopping:
            log.info("stopping", reason=why, fsm=self.arm.state)
        self.stopping = True
        self._stop.set()
        self.runner.wake.set()

    # ------------------------------------------------------------------ lifecycle
    async def connect_arm(self) -> None:
        for attempt in range(CONNECT_RESETS + 1):
            try:
                state = await self.arm.connect()
                break
            except FirmwareReset:  # it rebooted while we synchronised: sync again
                await self.arm.close()
                if attempt == CONNECT_RESETS:
                    raise UserError(f"arm port {self.config.arm.port!r}: the firmware reset "
                                    f"{CONNECT_RESETS + 1} times while connecting") from None
            except (LinkLost, LinkTimeout, ProtocolError) as error:
                raise UserError(
                    f"arm port {self.config.arm.port!r} ({self.config.arm.driver} driver): "
                    f"{_why_not(error)}") from None
        log.info("arm connected", port=self.config.arm.port, fsm=state.state)

    async def run(self, on_ready: Callable[[Daemon], None] | None = None) -> int:
        from roboeye.daemon.server import ApiServer

        loop = asyncio.get_running_loop()
        if self.config.camera.source != "sim":
            bound_opencv_threads()
        self.config.state_dir.mkdir(parents=True, exist_ok=True)
        self.store = await TaskStore.open(self.config.state_dir / "tasks.sqlite")
        interrupted = await self.store.recover(self.now())
        if interrupted:
            log.warning("tasks interrupted by the last stop", tasks=interrupted)
        for sig, name in ((signal.SIGTERM, "SIGTERM"), (signal.SIGINT, "SIGINT")):
            with contextlib.suppress(NotImplementedError, RuntimeError):
                loop.add_signal_handler(sig, self.request_stop, name)
        self.server = ApiServer(self, self.config.socket_path)
        try:
            await self.connect_arm()
            await self.server.start()
            if self.config.zenoh.enabled:
                from roboeye.daemon.zenoh_cell import ZenohCell

                self.cell = ZenohCell(self)
                await self.cell.start()
                self._start("zenoh", self.cell.run)
            self._start("arm", self.arm.watch)
            self._start("capture", self._capture)
            self._start("vision", self._vision)
            self._start("tracking", self._tracking)
            self._start("runner", self.runner.run)
            self._start("health", self._health)
            if self.recording is not None:
                self._start("recorder", self.recording.run)
            log.info("daemon up", socket=str(self.config.socket_path),
                     state_dir=str(self.config.state_dir))
            if on_ready is not None:
                on_ready(self)
            await self._stop.wait()
            await self._shutdown()
        finally:
            for task in self._tasks.values():
                task.cancel()
            for task in self._tasks.values():
                with contextlib.suppress(asyncio.CancelledError, Exception):
                    await task
            if self.cell is not None:
                await self.cell.close()
            await self.server.close()
            with contextlib.suppress(Exception):
                await self.source.close()
            await self.arm.close()
            await self.store.close()
            if self.recording is not None:
                self.recording.close()
            for sig in (signal.SIGTERM, signal.SIGINT):
                with contextlib.suppress(NotImplementedError, RuntimeError):
                    loop.remove_signal_handler(sig)
        return 0

    async def _shutdown(self) -> None:
        """The runner stops at its next step boundary (the motion in progress completes); if
        it does not within the timeout, the arm is stopped."""
        sd_notify("STOPPING=1")
        deadline = self.now() + SHUTDOWN_MOTION_TIMEOUT_S
        while self.runner.current is not None and self.now() < deadline:
            await asyncio.sleep(0.05)
        if self.runner.current is not None:
            await self.arm.estop()
        runner = self._tasks.pop("runner", None)
        if runner is not None:
            runner.cancel()
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await runner
        if self.runner.current is not None:
            await self.store.set_state(self.runner.current.id, "interrupted", self.now(),
                                       "the daemon stopped; the arm was stopped")
        log.info("stopped", fsm=self.arm.state)


async def _retrying(work: Callable[[], Awaitable[None]]) -> None:
    """`work()`, again with backoff while the task queue is unavailable."""
    delay = 0.5
    while True:
        try:
            await work()
            return
        except QueueError:
            await asyncio.sleep(delay)
            delay = min(delay * 2, 5.0)


def _why_not(error: ArmError) -> str:
    if isinstance(error, LinkLost):
        return f"not available ({error})"
    return f"no reply in our firmware's protocol: not our firmware, or the wrong --driver ({error})"
