"""The host's mirror of the firmware FSM (firmware/PROTOCOL.md), on asyncio.

It tracks the firmware's state from every ACK, NAK, STATUS and event, and offers the
commands as coroutines that return only once the firmware confirmed the outcome:

- every command waits for its reply with a timeout and is retransmitted with the same
  sequence number (the firmware deduplicates), never across a firmware reset;
- a trajectory is chunked into TRAJ_DATA frames, checked by a CRC in TRAJ_EXEC, and reported
  successful only on its TRAJ_DONE or a STATUS showing it as the last one done (polled when
  an event may have been lost); heartbeats flow while the firmware moves;
- a reset (the boot banner, a STATE event out of START, or uptime going backwards) fails
  whatever was pending with FirmwareReset; nothing is resent after it, so nothing runs twice;
- the banner (limits, home, capacity, step-delay bounds) is asked for with BANNER_REQUEST
  when the boot banner was missed, and trajectories the firmware would refuse by it are
  refused before anything is sent;
- a lost link fails pending commands with LinkLost and is reopened with backoff;
- state changes, trajectory ends, resets and link changes are published to subscribers.
"""

from __future__ import annotations

import asyncio
import contextlib
import random
from collections.abc import Awaitable, Callable, Sequence
from dataclasses import dataclass, field

from roboeye.control.errors import (
    FirmwareNak,
    FirmwareReset,
    LinkLost,
    LinkTimeout,
    MotionFailed,
    ProtocolError,
    TrajectoryRejected,
    describe_error,
)
from roboeye.control.frames import (
    BOOT_BANNER_SEQ,
    JOINT_NAMES,
    MAX_POINTS_PER_DATA,
    MOVING_STATES,
    N_JOINTS,
    Ack,
    Banner,
    ErrorCode,
    Frame,
    FrameDecoder,
    MsgType,
    Nak,
    PayloadError,
    State,
    StateEvent,
    Status,
    TrajBegin,
    TrajData,
    TrajDone,
    TrajExec,
    TrajType,
    decode_payload,
    encode_frame,
    enum_name,
    is_realtime,
    points_crc,
)
from roboeye.control.motion import keypoint_step_count
from roboeye.control.transport import ByteLink, LinkFactory

Joints = tuple[int, ...]
_POLL = object()  # an outcome that needs a fresh STATUS to decide

# Upper bounds of the firmware's own moves, before `time_scale`: the Braccio soft start (6 s)
# plus a full-range move at the slowest step delay.
_EXPECTED_S = {MsgType.INITIALIZE: 12.0, MsgType.HOME: 12.0, MsgType.RELEASE: 6.0}


@dataclass
class MirrorConfig:
    reply_timeout_s: float = 0.25
    retries: int = 12  # retransmissions after the first try
    heartbeat_s: float = 0.2
    poll_s: float = 0.5  # STATUS poll while waiting for the end of a motion
    motion_slack_s: float = 3.0  # added to the expected duration of a motion
    time_scale: float = 1.0  # >1 when the firmware's clock runs slower than ours (simavr)
    connect_timeout_s: float = 5.0
    reconnect_min_s: float = 0.05
    reconnect_max_s: float = 2.0
    points_per_frame: int = MAX_POINTS_PER_DATA  # at most; fewer on a noisy link
    first_seq: int | None = None  # None: random, so a new session rarely meets its old SEQs


# ----------------------------------------------------------------------------- events
@dataclass(frozen=True)
class StateChanged:
    previous: State | None
    state: State
    error: int = ErrorCode.NONE


@dataclass(frozen=True)
class TrajectoryFinished:
    traj_id: int
    result: int
    joints: Joints


@dataclass(frozen=True)
class ResetDetected:
    reason: str
    banner: Banner | None


@dataclass(frozen=True)
class LinkDown:
    reason: str


@dataclass(frozen=True)
class LinkUp:
    pass


MirrorEvent = StateChanged | TrajectoryFinished | ResetDetected | LinkDown | LinkUp


class Subscription:
    """An async iterator of events; old events are dropped when the subscriber lags."""

    def __init__(self, owner: set[Subscription], maxsize: int = 256) -> None:
        self._owner = owner
        self._queue: asyncio.Queue[MirrorEvent] = asyncio.Queue(maxsize)
        owner.add(self)

    def put(self, event: MirrorEvent) -> None:
        if self._queue.full():
            self._queue.get_nowait()
        self._queue.put_nowait(event)

    def __aiter__(self) -> Subscription:
        return self

    async def __anext__(self) -> MirrorEvent:
        return await self._queue.get()

    def get_nowait(self) -> MirrorEvent | None:
        return None if self._queue.empty() else self._queue.get_nowait()

    def close(self) -> None:
        self._owner.discard(self)

    def __enter__(self) -> Subscription:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


@dataclass(frozen=True)
class TrajectoryResult:
    traj_id: int
    joints: Joints
    duplicate: bool = False  # the firmware had already started it (a retransmitted EXEC)


@dataclass
class LinkStats:
    frames_sent: int = 0
    retransmits: int = 0
    resets: int = 0
    reconnects: int = 0
    decoder_errors: int = 0


@dataclass
class _Pending:
    expect: frozenset[int]
    future: asyncio.Future[Frame] = field(repr=False)


def _check_points(points: Sequence[Sequence[int]]) -> tuple[Joints, ...]:
    if not points:
        raise ValueError("a trajectory needs at least one point")
    checked = []
    for i, point in enumerate(points):
        if len(point) != N_JOINTS or not all(
            isinstance(v, int) and 0 <= v <= 255 for v in point
        ):
            raise ValueError(
                f"trajectory point {i}: expected {N_JOINTS} integer servo degrees, got {point!r}"
            )
        checked.append(tuple(point))
    return tuple(checked)


def _check_against_banner(banner: Banner, points: tuple[Joints, ...], delta_t_ms: int) -> None:
    """What the firmware would NAK, in its order of checks (TRAJ_BEGIN, then the points)."""
    if len(points) > banner.max_points:
        raise TrajectoryRejected(
            f"trajectory of {len(points)} points: the firmware holds at most"
            f" {banner.max_points} (banner max_points)",
            ErrorCode.CAPACITY,
        )
    if not banner.min_delta_t_ms <= delta_t_ms <= banner.max_delta_t_ms:
        raise TrajectoryRejected(
            f"delta_t_ms {delta_t_ms}: the firmware accepts"
            f" {banner.min_delta_t_ms}..{banner.max_delta_t_ms} ms (banner)",
            ErrorCode.BAD_PAYLOAD,
        )
    for i, point in enumerate(points):
        for j, (value, lo, hi) in enumerate(
            zip(point, banner.limit_min, banner.limit_max, strict=True)
        ):
            if not lo <= value <= hi:
                raise TrajectoryRejected(
                    f"trajectory point {i}, joint {j + 1} ({JOINT_NAMES[j]}): {value} servo"
                    f" degrees is outside the firmware's limits {lo}..{hi} (banner)",
                    ErrorCode.LIMITS,
                )


class FirmwareMirror:
    def __init__(self, factory: LinkFactory, config: MirrorConfig | None = None) -> None:
        self._factory = factory
        self.config = config or MirrorConfig()
        self.state: State | None = None
        self.banner: Banner | None = None
        self.last_status: Status | None = None
        self.last_error: int = ErrorCode.NONE
        self.stats = LinkStats()
        self._link: ByteLink | None = None
        self._decoder: FrameDecoder | None = None
        self._tasks: set[asyncio.Task[None]] = set()
        self._reader: asyncio.Task[None] | None = None
        self._reconnect: asyncio.Task[None] | None = None
        self._pending: dict[int, _Pending] = {}
        self._subscribers: set[Subscription] = set()
        self._changed = asyncio.Event()
        self._command_lock = asyncio.Lock()
        self._seq = (
            self.config.first_seq - 1
            if self.config.first_seq is not None
            else random.SystemRandom().randrange(255)
        )
        self._traj_id = 0
        self._epoch = 0  # bumped at every detected firmware reset
        self._status_count = 0
        self._done: dict[int, TrajDone] = {}
        self._last_poll = float("-inf")
        self._chunk = self.config.points_per_frame
        self._joints: Joints | None = None
        self._motions = 0  # motions being waited for: heartbeats flow while > 0
        self._closed = False

    # ------------------------------------------------------------------ lifecycle
    @property
    def connected(self) -> bool:
        return self._link is not None

    @property
    def joints(self) -> Joints | None:
        """The last commanded servo degrees the firmware reported (STATUS or TRAJ_DONE)."""
        return self._joints

    def subscribe(self, maxsize: int = 256) -> Subscription:
        return Subscription(self._subscribers, maxsize)

    def _clock(self) -> float:
        return asyncio.get_running_loop().time()

    async def connect(self) -> Status:
        """Open the link, learn the firmware's state and clear its deduplication memory."""
        self._closed = False
        deadline = self._clock() + self.config.connect_timeout_s
        delay = self.config.reconnect_min_s
        while True:
            try:
                await self._open()
                break
            except LinkLost:
                if self._clock() + delay > deadline:
                    raise
                await asyncio.sleep(delay)
                delay = min(delay * 2, self.config.reconnect_max_s)
        self._spawn(self._heartbeats())
        status = await self._sync(deadline)
        return status

    async def _open(self) -> None:
        link = await self._factory()
        self._link = link
        self._decoder = FrameDecoder(clock=self._clock)
        self._reader = self._spawn(self._read_loop(link))

    async def _sync(self, deadline: float) -> Status:
        """After (re)opening: STATUS until it answers (a real Uno reboots on port open), then
        the banner if the boot banner was missed (opened after boot, or flushed on open)."""
        while True:
            try:
                status = await self.status()
                if self.banner is None:
                    await self._learn_banner()
                break
            except (LinkTimeout, FirmwareReset):
                if self._clock() > deadline:
                    raise LinkTimeout(
                        "firmware did not answer STATUS within "
                        f"{self.config.connect_timeout_s:g} s of opening the port"
                    ) from None
        self._traj_id = max(self._traj_id, status.running_traj_id, status.last_done_traj_id)
        # A command from an earlier session may sit in the firmware's deduplication memory
        # with the SEQ we use next; it would get the old reply and not run. Overwrite it with
        # a harmless CANCEL (NAKed outside LOAD_TRAJECTORY; in it, it drops a half-loaded
        # trajectory), except in ERROR_STATE, where the NAK would overwrite the last_error
        # that says why. There the random first SEQ keeps the odds at 1/255, and a swallowed
        # command can only fail (the mirror waits for its effect), never succeed falsely.
        if status.state != State.ERROR_STATE:
            with contextlib.suppress(FirmwareNak):
                await self._command(MsgType.CANCEL)
        return status

    async def _learn_banner(self) -> None:
        try:
            await self.request_banner()
        except FirmwareNak as nak:
            if nak.code != ErrorCode.BAD_TYPE:
                raise
            # A firmware from before BANNER_REQUEST: no banner until it resets.

    async def close(self) -> None:
        self._closed = True
        tasks = list(self._tasks)
        for task in tasks:
            task.cancel()
        for task in tasks:
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await task
        link, self._link = self._link, None
        if link is not None:
            with contextlib.suppress(LinkLost):
                await link.close()
        self._fail_pending(LinkLost("mirror closed"))

    async def __aenter__(self) -> FirmwareMirror:
        await self.connect()
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.close()

    def _spawn(self, coro: Awaitable[None]) -> asyncio.Task[None]:
        task = asyncio.get_running_loop().create_task(coro)  # type: ignore[arg-type]
        self._tasks.add(task)
        task.add_done_callback(self._tasks.discard)
        return task

    # ------------------------------------------------------------------ events & state
    def _publish(self, event: MirrorEvent) -> None:
        for subscriber in list(self._subscribers):
            subscriber.put(event)
        self._poke()

    def _poke(self) -> None:
        self._changed.set()
        self._changed.clear()

    def _set_state(self, value: int, error: int = ErrorCode.NONE) -> None:
        try:
            state = State(value)
        except ValueError:
            return
        if error:
            self.last_error = error
        if state is not self.state:
            previous, self.state = self.state, state
            self._publish(StateChanged(previous, state, error))
        else:
            self._poke()

    def _on_reset(self, reason: str, banner: Banner | None) -> None:
        self._epoch += 1
        self.stats.resets += 1
        if banner is not None:
            self.banner = banner
        self.last_status = None
        self._fail_pending(FirmwareReset(f"firmware reset ({reason}); pending command lost"))
        self._publish(ResetDetected(reason, banner))
        self._set_state(State.START if banner is not None else State.NOP)

    def _fail_pending(self, error: Exception) -> None:
        for pending in self._pending.values():
            if not pending.future.done():
                pending.future.set_exception(error)
                pending.future.exception()  # mark retrieved: a waiter may be gone
        self._poke()

    # ------------------------------------------------------------------ reading
    async def _read_loop(self, link: ByteLink) -> None:
        try:
            while True:
                data = await link.read()
                assert self._decoder is not None
                for frame in self._decoder.feed(data):
                    self._on_frame(frame)
                self.stats.decoder_errors = self._decoder.errors
        except LinkLost as error:
            if link is self._link and not self._closed:
                self._on_link_lost(str(error))

    def _on_frame(self, frame: Frame) -> None:
        try:
            message = decode_payload(frame)
        except PayloadError:
            return  # an intact frame we cannot use: its command will time out and retry
        if isinstance(message, Banner) and frame.seq == BOOT_BANNER_SEQ:
            self._on_reset("boot banner", message)
        elif isinstance(message, StateEvent):
            if message.previous == State.START and self.state is not State.START:
                self._on_reset("STATE event out of START", None)
            self._set_state(message.next, message.error)
        elif isinstance(message, TrajDone):
            self._done[message.traj_id] = message
            self._joints = message.joints
            if message.result:
                self.last_error = message.result
            self._publish(TrajectoryFinished(message.traj_id, message.result, message.joints))
        else:
            pending = self._pending.get(frame.seq)
            if pending is None or frame.msg_type not in pending.expect or pending.future.done():
                return  # a late reply to a command already answered or abandoned
            pending.future.set_result(frame)  # first: a reset found below fails the others
            if isinstance(message, Status):
                self._on_status(message)
            elif isinstance(message, Ack | Nak):
                self._set_state(message.state)
            elif isinstance(message, Banner):
                self.banner = message

    def _on_status(self, status: Status) -> None:
        previous = self.last_status
        if previous is not None and status.uptime_ms < previous.uptime_ms:
            self._on_reset(
                f"uptime went back from {previous.uptime_ms} to {status.uptime_ms} ms", None
            )
        self.last_status = status
        self._joints = status.joints
        self._status_count += 1
        self.last_error = status.last_error
        self._set_state(status.state)

    def _on_link_lost(self, reason: str) -> None:
        self._link = None
        self._fail_pending(LinkLost(f"serial link lost: {reason}"))
        self._publish(LinkDown(reason))
        if self._reconnect is None or self._reconnect.done():
            self._reconnect = self._spawn(self._reconnect_loop())

    async def _reconnect_loop(self) -> None:
        delay = self.config.reconnect_min_s
        while not self._closed:
            await asyncio.sleep(delay)
            try:
                await self._open()
            except LinkLost:
                delay = min(delay * 2, self.config.reconnect_max_s)
                continue
            self.stats.reconnects += 1
            self._publish(LinkUp())
            with contextlib.suppress(LinkTimeout, LinkLost, FirmwareReset):
                await self._sync(self._clock() + self.config.connect_timeout_s)
            return

    # ------------------------------------------------------------------ writing
    def _next_seq(self) -> int:
        while True:
            self._seq = self._seq % 255 + 1
            if self._seq not in self._pending:
                return self._seq

    async def _write(self, wire: bytes) -> None:
        link = self._link
        if link is None:
            raise LinkLost("serial link is down (reconnecting)")
        try:
            await link.write(wire)
        except LinkLost as error:
            if link is self._link:
                self._on_link_lost(str(error))
            raise
        self.stats.frames_sent += 1

    async def _request(self, msg_type: int, payload: bytes = b"") -> Frame:
        """Send one command and return its reply, retransmitting with the same SEQ."""
        seq = self._next_seq()
        wire = encode_frame(seq, msg_type, payload)
        reply = {MsgType.STATUS: MsgType.STATUS_REPLY, MsgType.BANNER_REQUEST: MsgType.BANNER}
        expect = frozenset({reply.get(msg_type, MsgType.ACK), MsgType.NAK})
        future: asyncio.Future[Frame] = asyncio.get_running_loop().create_future()
        self._pending[seq] = _Pending(expect, future)
        epoch = self._epoch
        name = enum_name(MsgType, msg_type)
        timeout = self.config.reply_timeout_s * self.config.time_scale
        try:
            for attempt in range(self.config.retries + 1):
                if epoch != self._epoch:
                    raise FirmwareReset(f"firmware reset while sending {name}; not resent")
                if attempt:
                    self.stats.retransmits += 1
                await self._write(wire)
                try:
                    frame = await asyncio.wait_for(asyncio.shield(future), timeout)
                except TimeoutError:
                    continue
                nak_crc = frame.msg_type == MsgType.NAK and (
                    Nak.decode(frame.payload).error == ErrorCode.BAD_CRC
                )
                if nak_crc:  # the firmware saw our frame damaged: send it again
                    future = asyncio.get_running_loop().create_future()
                    self._pending[seq] = _Pending(expect, future)
                    continue
                return frame
            raise LinkTimeout(
                f"no reply to {name} (seq {seq}) after {self.config.retries + 1} tries"
                f" of {timeout:g} s"
            )
        finally:
            self._pending.pop(seq, None)

    async def _command(self, msg_type: int, payload: bytes = b"") -> Ack:
        """A command that must be ACKed; a NAK raises FirmwareNak."""
        if is_realtime(msg_type):
            frame = await self._request(msg_type, payload)
        else:
            async with self._command_lock:
                frame = await self._request(msg_type, payload)
        if frame.msg_type == MsgType.NAK:
            nak = Nak.decode(frame.payload)
            raise FirmwareNak(msg_type, nak.error, nak.state)
        return Ack.decode(frame.payload)

    async def _heartbeats(self) -> None:
        while True:
            await asyncio.sleep(self.config.heartbeat_s)
            moving = self._motions > 0 or self.state in MOVING_STATES
            if moving and self._link is not None:
                with contextlib.suppress(LinkLost):
                    await self._write(encode_frame(self._next_seq(), MsgType.HEARTBEAT, b""))

    # ------------------------------------------------------------------ waiting
    async def _until(
        self,
        outcome: Callable[[], object | None],
        timeout_s: float,
        epoch: int,
        what: str,
    ) -> object:
        """Wait for `outcome()` to return non-None, polling STATUS meanwhile (at once, or
        nearly, when it returns _POLL)."""
        deadline = self._clock() + timeout_s
        next_poll = self._clock() + self.config.poll_s
        while True:
            if epoch != self._epoch:
                raise FirmwareReset(f"firmware reset during {what}; not confirmed, not resent")
            result = outcome()
            now = self._clock()
            if result is _POLL:
                next_poll = min(next_poll, self._last_poll + self.config.poll_s / 10)
            elif result is not None:
                return result
            if now >= deadline:
                if self._link is None:
                    raise LinkLost(f"serial link lost during {what}; not confirmed")
                raise MotionFailed(f"{what} not confirmed within {timeout_s:.1f} s")
            if now >= next_poll:
                self._last_poll = now
                next_poll = now + self.config.poll_s
                with contextlib.suppress(LinkLost, LinkTimeout, FirmwareReset):
                    await self.status()
                continue
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(self._changed.wait(), min(deadline, next_poll) - now)

    def _confirm_slack_s(self) -> float:
        """Time past the expected end of a motion: the slack, plus one STATUS with all its
        retransmissions, so a noisy link delays the confirmation rather than failing it."""
        cfg = self.config
        return cfg.motion_slack_s + (cfg.retries + 1) * cfg.reply_timeout_s * cfg.time_scale

    def _error_outcome(self, what: str, since_count: int) -> object | None:
        """In ERROR_STATE, the failure with its cause from a STATUS taken in that state (the
        last error seen so far may be an older NAK's)."""
        if self.state is not State.ERROR_STATE:
            return None
        status = self.last_status
        if self._status_count > since_count and status and status.state == State.ERROR_STATE:
            code = status.last_error
            return MotionFailed(f"{what} failed: {describe_error(code)}", code)
        return _POLL

    async def _motion_command(
        self, msg_type: int, final: State, expected_joints: Joints | None = None
    ) -> Status:
        """INITIALIZE, HOME, RELEASE: ACK on acceptance, then wait for the final state."""
        epoch = self._epoch
        name = enum_name(MsgType, msg_type)
        self._motions += 1
        try:
            ack = await self._command(msg_type)
            count = self._status_count

            def outcome() -> object | None:
                error = self._error_outcome(name, count)
                if error is not None:
                    return error
                if self.state is not final:
                    return None
                if expected_joints is None and ack.state is not final:
                    return True  # the STATE event into `final` came after the ACK
                status = self.last_status
                if self._status_count > count and status is not None and status.state == final:
                    ok = expected_joints is None or status.joints == expected_joints
                    return True if ok else None
                return None

            timeout = _EXPECTED_S[MsgType(msg_type)] * self.config.time_scale
            result = await self._until(outcome, timeout + self._confirm_slack_s(), epoch, name)
        finally:
            self._motions -= 1
        if isinstance(result, MotionFailed):
            raise result
        return await self.status()

    # ------------------------------------------------------------------ commands
    async def _query(self, msg_type: int) -> Frame:
        """A real-time request answered with a frame of its own (STATUS, BANNER)."""
        frame = await self._request(msg_type)
        if frame.msg_type == MsgType.NAK:
            nak = Nak.decode(frame.payload)
            raise FirmwareNak(msg_type, nak.error, nak.state)
        return frame

    async def status(self) -> Status:
        return Status.decode((await self._query(MsgType.STATUS)).payload)

    async def request_banner(self) -> Banner:
        """BANNER_REQUEST, in any state: the boot banner again; also kept as `banner`."""
        return Banner.decode((await self._query(MsgType.BANNER_REQUEST)).payload)

    async def initialize(self) -> Status:
        """NOP -> INITIALIZE (soft start, move home) -> READY."""
        return await self._motion_command(MsgType.INITIALIZE, State.READY)

    async def home(self) -> Status:
        home = self.banner.home if self.banner is not None else None
        return await self._motion_command(MsgType.HOME, State.READY, home)

    async def release(self) -> Status:
        """READY or ERROR_STATE -> RELEASE (to the release pose) -> NOP."""
        return await self._motion_command(MsgType.RELEASE, State.NOP)

    async def end(self) -> Status:
        await self._command(MsgType.END)
        return await self.status()

    async def cancel(self) -> Status:
        await self._command(MsgType.CANCEL)
        return await self.status()

    async def estop(self) -> Status:
        """Real-time: the firmware holds where it is and enters ERROR_STATE."""
        await self._command(MsgType.ESTOP)
        return await self.status()

    async def heartbeat(self) -> Ack:
        return await self._command(MsgType.HEARTBEAT)

    async def execute_keypoints(
        self, points_servo_deg: Sequence[Sequence[int]], delta_t_ms: int
    ) -> TrajectoryResult:
        """Interpolated by the firmware, 1 degree per `delta_t_ms`, base first."""
        return await self._execute(TrajType.KEYPOINTS, points_servo_deg, delta_t_ms)

    async def execute_pointwise(
        self, points_servo_deg: Sequence[Sequence[int]], delta_t_ms: int
    ) -> TrajectoryResult:
        """Each point written as is, one per `delta_t_ms`."""
        return await self._execute(TrajType.POINTWISE, points_servo_deg, delta_t_ms)

    def _adapt_chunk(self, retransmitted: bool) -> None:
        """Points per TRAJ_DATA, additive increase, multiplicative decrease: on a noisy link
        a long frame is rarely intact, so after a retransmission the next frames get shorter."""
        if retransmitted:
            self._chunk = max(1, self._chunk // 2)
        else:
            self._chunk = min(self.config.points_per_frame, self._chunk + 1)

    def _next_traj_id(self) -> int:
        self._traj_id = self._traj_id % 0xFFFF + 1
        return self._traj_id

    def _expected_s(self, traj_type: int, points: tuple[Joints, ...], delta_t_ms: int) -> float:
        if traj_type == TrajType.POINTWISE:
            steps = len(points)
        else:
            start = self.joints or points[0]
            lo = self.banner.limit_min if self.banner else (0,) * N_JOINTS
            hi = self.banner.limit_max if self.banner else (180,) * N_JOINTS
            worst_first = 2 * 180 + 10
            steps = keypoint_step_count(start, points, lo, hi) + (0 if self.joints else worst_first)
        return steps * delta_t_ms / 1000

    async def _execute(
        self, traj_type: TrajType, points_servo_deg: Sequence[Sequence[int]], delta_t_ms: int
    ) -> TrajectoryResult:
        points = _check_points(points_servo_deg)
        if self.banner is not None:
            _check_against_banner(self.banner, points, delta_t_ms)
        traj_id = self._next_traj_id()
        what = f"trajectory {traj_id}"
        epoch = self._epoch
        expected_s = self._expected_s(traj_type, points, delta_t_ms)
        self._done.pop(traj_id, None)
        await self._command(
            MsgType.TRAJ_BEGIN, TrajBegin(traj_type, len(points), delta_t_ms, traj_id).encode()
        )
        start = 0
        while start < len(points):
            chunk = TrajData(start, points[start : start + self._chunk])
            retransmits = self.stats.retransmits
            await self._command(MsgType.TRAJ_DATA, chunk.encode())
            start += len(chunk.points)
            self._adapt_chunk(self.stats.retransmits > retransmits)
        self._motions += 1
        try:
            duplicate = await self._start(traj_id, points_crc(points), epoch, what)
            count = self._status_count

            def outcome() -> object | None:
                done = self._done.get(traj_id)
                if done is not None:
                    return done
                status = self.last_status
                if self._status_count > count and status is not None:
                    if status.last_done_traj_id == traj_id and status.state == State.READY:
                        return TrajDone(traj_id, ErrorCode.NONE, status.joints)
                    if status.last_done_traj_id == traj_id and status.state not in MOVING_STATES:
                        return TrajDone(traj_id, status.last_error or ErrorCode.NONE, status.joints)
                if status is not None and status.running_traj_id == traj_id:
                    return None
                return self._error_outcome(what, count)

            timeout = expected_s * self.config.time_scale + self._confirm_slack_s()
            result = await self._until(outcome, timeout, epoch, what)
        finally:
            self._motions -= 1
            self._done.pop(traj_id, None)
        if isinstance(result, MotionFailed):
            raise result
        assert isinstance(result, TrajDone)
        if result.result != ErrorCode.NONE:
            raise MotionFailed(f"{what} stopped: {describe_error(result.result)}", result.result)
        return TrajectoryResult(traj_id, result.joints, duplicate)

    async def _start(self, traj_id: int, data_crc: int, epoch: int, what: str) -> bool:
        """TRAJ_EXEC; True when the firmware reports it had already started this one."""
        try:
            ack = await self._command(MsgType.TRAJ_EXEC, TrajExec(traj_id, data_crc).encode())
        except FirmwareNak as nak:
            # A retransmitted EXEC may meet a firmware already executing it (BAD_STATE):
            # ask which trajectory runs rather than guess.
            if nak.code != ErrorCode.BAD_STATE or epoch != self._epoch:
                raise
            status = await self.status()
            if traj_id not in (status.running_traj_id, status.last_done_traj_id):
                raise
            return True
        if ack.state not in MOVING_STATES and not ack.duplicate:
            raise ProtocolError(
                f"{what}: TRAJ_EXEC ACKed in state {enum_name(State, ack.state)}, not executing"
            )
        return ack.duplicate
