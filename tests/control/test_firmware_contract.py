"""One suite, two firmwares: the Python emulator and the real ELF in simavr, each on a pty.

Every state transition and error path of firmware/PROTOCOL.md, through the FSM mirror and,
for what the mirror never sends (bad types, lengths, CRCs, retransmissions), through raw
frames. Tests bring the module's firmware to the state they need, so they run in any order.
No wall-clock timing is asserted (simavr's time is not ours).
"""

from __future__ import annotations

import asyncio

import pytest

from roboeye.control.errors import FirmwareNak, MotionFailed, TrajectoryRejected
from roboeye.control.frames import (
    ACK_DUPLICATE,
    BOOT_BANNER_SEQ,
    MOVING_STATES,
    SOF,
    Ack,
    Banner,
    ErrorCode,
    MsgType,
    Nak,
    State,
    StateEvent,
    Status,
    TrajBegin,
    TrajData,
    TrajDone,
    TrajExec,
    TrajType,
    encode_frame,
    points_crc,
)
from roboeye.control.mirror import FirmwareMirror, StateChanged

from .conftest import Backend, RawClient, read_boot_banner

NEAR = [(100, 85, 95, 90, 90, 60), (95, 88, 92, 90, 90, 70)]
FAR = (170, 30, 150, 20, 170, 20)  # several seconds at 30 ms per degree

pytestmark = pytest.mark.firmware


async def goto(mirror: FirmwareMirror, target: State) -> Status:
    """Walk the FSM to READY or NOP from wherever the last test left it."""
    for _ in range(40):  # a move left running (INITIALIZE: 6 s of soft start) is waited out
        status = await mirror.status()
        state = State(status.state)
        if state is target:
            return status
        if state in MOVING_STATES:
            await asyncio.sleep(0.5)
        elif state is State.LOAD_TRAJECTORY:
            await mirror.cancel()
        elif state is State.ERROR_STATE or (state is State.READY and target is State.NOP):
            await mirror.release()
        elif state is State.NOP and target is State.READY:
            await mirror.initialize()
        else:
            break
    raise AssertionError(f"cannot reach {target.name} from {state.name}")


async def with_mirror(backend: Backend, state: State):
    mirror = backend.mirror()
    await mirror.connect()
    await goto(mirror, state)
    return mirror


# ------------------------------------------------------------------------ NOP
async def test_nop_refuses_motion_and_trajectories(backend: Backend) -> None:
    mirror = await with_mirror(backend, State.NOP)
    try:
        with pytest.raises(FirmwareNak) as nak:
            await mirror.execute_keypoints([backend.build.fit(p) for p in NEAR], 20)
        assert (nak.value.code, nak.value.state) == (ErrorCode.BAD_STATE, State.NOP)
        for command in (mirror.home, mirror.release, mirror.cancel):
            with pytest.raises(FirmwareNak) as nak:
                await command()
            assert nak.value.code == ErrorCode.BAD_STATE
        status = await mirror.status()
        assert status.state == State.NOP
        assert status.free_capacity == backend.build.max_points
    finally:
        await mirror.close()


async def test_initialize_goes_through_initialize_to_ready_at_home(backend: Backend) -> None:
    mirror = await with_mirror(backend, State.NOP)
    try:
        with mirror.subscribe() as events:
            status = await mirror.initialize()
            seen = []
            while (event := events.get_nowait()) is not None:
                if isinstance(event, StateChanged):
                    seen.append(event.state)
        assert status.state == State.READY
        assert status.joints == backend.build.home
        assert seen[-2:] == [State.INITIALIZE, State.READY]
        with pytest.raises(FirmwareNak) as nak:
            await mirror.initialize()
        assert nak.value.code == ErrorCode.BAD_STATE
    finally:
        await mirror.close()


# ------------------------------------------------------------------------ READY
async def test_keypoints_stop_exactly_at_each_target(backend: Backend) -> None:
    mirror = await with_mirror(backend, State.READY)
    try:
        near = [backend.build.fit(p) for p in NEAR]
        result = await mirror.execute_keypoints(near, 10)
        assert result.joints == near[-1]
        status = await mirror.status()
        assert status.state == State.READY
        assert status.joints == near[-1]
        assert status.last_done_traj_id == result.traj_id
        assert status.running_traj_id == 0
    finally:
        await mirror.close()


async def test_pointwise_writes_every_point_and_home_returns(backend: Backend) -> None:
    mirror = await with_mirror(backend, State.READY)
    try:
        points = [backend.build.fit((90 + i, 90, 90 - i, 90, 90, 40 + i)) for i in range(23)]
        result = await mirror.execute_pointwise(points, 10)
        assert result.joints == points[-1]
        assert (await mirror.status()).progress == len(points)
        status = await mirror.home()
        assert status.state == State.READY
        assert status.joints == backend.build.home
    finally:
        await mirror.close()


BAD_TRAJECTORIES = [
    ([(90, 5, 90, 90, 90, 50)], 20, ErrorCode.LIMITS, "point 0, joint 2 (shoulder): 5"),
    # gripper outside 10..73 (Braccio) and 155..180 (PCA9685), in the second point
    ([(90, 90, 90, 90, 90, 60), (90, 90, 90, 90, 90, 80)], 20, ErrorCode.LIMITS,
     "point 1, joint 6 (gripper): 80"),
    ([(90, 90, 90, 90, 90, 50)] * 171, 20, ErrorCode.CAPACITY, "171 points"),  # 170 / 140
    ([(90, 90, 90, 90, 90, 50)], 5, ErrorCode.BAD_PAYLOAD, "delta_t_ms 5"),
    ([(90, 90, 90, 90, 90, 50)], 500, ErrorCode.BAD_PAYLOAD, "delta_t_ms 500"),
]


@pytest.mark.parametrize(("points", "delta_t_ms", "code", "named"), BAD_TRAJECTORIES)
async def test_the_mirror_refuses_what_the_banner_forbids_before_sending(
    backend: Backend, points, delta_t_ms: int, code: ErrorCode, named: str
) -> None:
    mirror = await with_mirror(backend, State.READY)
    try:
        assert mirror.banner is not None  # asked for at connect: the boot banner was flushed
        points = [backend.build.fit(p) for p in points[:-1]] + points[-1:]  # the last is bad
        before = await mirror.status()
        sent = mirror.stats.frames_sent
        with pytest.raises(TrajectoryRejected) as rejected:
            await mirror.execute_pointwise(points, delta_t_ms)
        assert rejected.value.code == code
        assert named in str(rejected.value)
        assert mirror.stats.frames_sent == sent  # nothing went to the firmware
        after = await mirror.status()
        assert (after.state, after.joints) == (State.READY, before.joints)
        assert after.last_done_traj_id == before.last_done_traj_id
    finally:
        await mirror.close()


@pytest.mark.parametrize(("points", "delta_t_ms", "code", "named"), BAD_TRAJECTORIES)
async def test_the_firmware_naks_bad_trajectories_itself(
    backend: Backend, points, delta_t_ms: int, code: ErrorCode, named: str
) -> None:
    raw = await raw_at(backend, State.READY)
    try:
        await raw.frame(150, MsgType.STATUS)
        before = Status.decode((await raw.reply(150, 3 * backend.slack)).payload)
        begin = TrajBegin(TrajType.POINTWISE, len(points), delta_t_ms, 6000).encode()
        await raw.frame(151, MsgType.TRAJ_BEGIN, begin)
        reply = await raw.reply(151, 3 * backend.slack)
        if code == ErrorCode.LIMITS:  # the points are checked as they arrive
            assert Ack.decode(reply.payload).state == State.LOAD_TRAJECTORY
            await raw.frame(152, MsgType.TRAJ_DATA, TrajData(0, tuple(points)).encode())
            reply = await raw.reply(152, 3 * backend.slack)
            assert Nak.decode(reply.payload) == Nak(code, State.LOAD_TRAJECTORY)
            await raw.frame(153, MsgType.CANCEL)
            assert Ack.decode((await raw.reply(153)).payload).state == State.READY
        else:
            assert Nak.decode(reply.payload) == Nak(code, State.READY)
        await raw.frame(154, MsgType.STATUS)
        after = Status.decode((await raw.reply(154, 3 * backend.slack)).payload)
        assert (after.state, after.joints) == (State.READY, before.joints)
        assert after.last_done_traj_id == before.last_done_traj_id
    finally:
        await raw.close()


async def test_estop_mid_trajectory_holds_and_fails_the_trajectory(backend: Backend) -> None:
    mirror = await with_mirror(backend, State.READY)
    try:
        far = [backend.build.fit(FAR)]
        with mirror.subscribe() as events:
            move = asyncio.ensure_future(mirror.execute_keypoints(far, 30))
            async for event in events:
                if isinstance(event, StateChanged) and event.state is State.KEYPOINTS_TRAJECTORY:
                    break
            await asyncio.sleep(0.3)
            stopped = await mirror.estop()
        with pytest.raises(MotionFailed) as failure:
            await move
        assert failure.value.code == ErrorCode.ESTOP
        assert stopped.state == State.ERROR_STATE
        assert stopped.last_error == ErrorCode.ESTOP
        assert stopped.joints != far[0]
        await asyncio.sleep(0.3)
        assert (await mirror.status()).joints == stopped.joints  # holds: no further step
        # ERROR_STATE accepts only RELEASE.
        for command in (mirror.home, mirror.initialize):
            with pytest.raises(FirmwareNak) as nak:
                await command()
            assert nak.value.code == ErrorCode.BAD_STATE
        status = await mirror.release()
        assert status.state == State.NOP
        assert status.joints[-1] == backend.build.release_pose[-1]
    finally:
        await mirror.close()


async def test_release_from_ready_opens_the_gripper_then_nop(backend: Backend) -> None:
    mirror = await with_mirror(backend, State.READY)
    try:
        status = await mirror.release()
        assert status.state == State.NOP
        assert status.joints[-1] == backend.build.release_pose[-1]
    finally:
        await mirror.close()


# ------------------------------------------------------------------------ raw frames
async def raw_at(backend: Backend, state: State) -> RawClient:
    mirror = await with_mirror(backend, state)
    await mirror.close()
    return await RawClient.open(backend.path)


async def test_framing_errors_do_not_disturb_the_next_frame(backend: Backend) -> None:
    raw = await raw_at(backend, State.NOP)
    try:
        # Garbage (with a SOF and an impossible LEN) and a corrupted frame, then a good one.
        corrupted = bytearray(encode_frame(201, MsgType.STATUS, b""))
        corrupted[-1] ^= 0x55
        await raw.send(b"\x00\x13" + bytes((SOF, 0xF0)) + bytes(corrupted))
        await raw.frame(202, MsgType.STATUS)
        reply = await raw.reply(202, 3 * backend.slack)
        assert reply is not None and reply.msg_type == MsgType.STATUS_REPLY
        # A corrupted frame is never executed: at most a NAK BAD_CRC comes back for it.
        naks = [f for f in raw.received if f.msg_type == MsgType.NAK]
        assert all(Nak.decode(f.payload).error in (ErrorCode.BAD_CRC, ErrorCode.BAD_LENGTH)
                   for f in naks)
        assert not any(f.msg_type in (MsgType.ACK, MsgType.STATUS_REPLY) for f in raw.received)
    finally:
        await raw.close()


@pytest.mark.parametrize(
    ("msg_type", "payload", "code"),
    [
        (0x1E, b"", ErrorCode.BAD_TYPE),
        (0x2E, b"", ErrorCode.BAD_TYPE),
        (MsgType.HOME, b"\x01", ErrorCode.BAD_LENGTH),
        (MsgType.STATUS, b"\x01", ErrorCode.BAD_LENGTH),
        (MsgType.BANNER_REQUEST, b"\x01", ErrorCode.BAD_LENGTH),
        (MsgType.TRAJ_BEGIN, b"\x01\x02", ErrorCode.BAD_LENGTH),
    ],
)
async def test_bad_type_and_length_are_naked(
    backend: Backend, msg_type: int, payload: bytes, code: ErrorCode
) -> None:
    raw = await raw_at(backend, State.NOP)
    try:
        await raw.frame(210, msg_type, payload)
        reply = await raw.reply(210, 3 * backend.slack)
        assert reply is not None and reply.msg_type == MsgType.NAK
        assert Nak.decode(reply.payload) == Nak(code, State.NOP)
    finally:
        await raw.close()


async def test_reply_comes_before_the_state_event_it_causes(backend: Backend) -> None:
    raw = await raw_at(backend, State.NOP)
    try:
        await raw.frame(215, MsgType.INITIALIZE)
        first = await raw.wait_for(lambda f: True, 3 * backend.slack)
        second = await raw.wait_for(lambda f: True, 3 * backend.slack)
        assert first is not None and second is not None
        assert (first.seq, first.msg_type) == (215, MsgType.ACK)
        assert Ack.decode(first.payload) == Ack(State.INITIALIZE, 0)
        assert second.msg_type == MsgType.STATE
        assert StateEvent.decode(second.payload) == StateEvent(State.NOP, State.INITIALIZE, 0)
    finally:
        await raw.close()


async def load(raw: RawClient, seq: int, traj_id: int, points, kind=TrajType.KEYPOINTS, dt=10):
    await raw.frame(seq, MsgType.TRAJ_BEGIN, TrajBegin(kind, len(points), dt, traj_id).encode())
    assert (await raw.reply(seq)).msg_type == MsgType.ACK
    await raw.frame(seq + 1, MsgType.TRAJ_DATA, TrajData(0, tuple(points)).encode())
    assert (await raw.reply(seq + 1)).msg_type == MsgType.ACK


async def test_retransmission_and_duplicate_traj_id_never_run_twice(backend: Backend) -> None:
    raw = await raw_at(backend, State.READY)
    try:
        points = [backend.build.fit((110, 80, 100, 90, 90, 50))]
        traj_id = 4000
        await load(raw, 220, traj_id, points)
        exec_payload = TrajExec(traj_id, points_crc(points)).encode()
        await raw.frame(222, MsgType.TRAJ_EXEC, exec_payload)
        first = await raw.reply(222)
        await raw.frame(222, MsgType.TRAJ_EXEC, exec_payload)  # same SEQ: stored reply
        again = await raw.reply(222)
        assert first is not None and again is not None
        assert first.payload == again.payload
        assert Ack.decode(first.payload).state == State.KEYPOINTS_TRAJECTORY
        done = await raw.wait_for(lambda f: f.msg_type == MsgType.TRAJ_DONE, 10 * backend.slack)
        assert done is not None
        assert TrajDone.decode(done.payload) == TrajDone(traj_id, ErrorCode.NONE, points[0])
        # A new SEQ with the same traj_id: ACKed as a duplicate, not executed.
        await raw.frame(223, MsgType.TRAJ_EXEC, exec_payload)
        dup = await raw.reply(223)
        assert dup is not None and dup.msg_type == MsgType.ACK
        assert Ack.decode(dup.payload).flags & ACK_DUPLICATE
        more = await raw.wait_for(lambda f: f.msg_type == MsgType.TRAJ_DONE, 0.5 * backend.slack)
        assert more is None
        await raw.frame(224, MsgType.STATUS)
        status = Status.decode((await raw.reply(224)).payload)
        assert status.state == State.READY and status.last_done_traj_id == traj_id
    finally:
        await raw.close()


async def test_exec_checks_traj_id_missing_points_and_data_crc(backend: Backend) -> None:
    raw = await raw_at(backend, State.READY)
    try:
        points = [backend.build.fit((100 + i, 90, 90, 90, 90, 50)) for i in range(2)]
        await raw.frame(230, MsgType.TRAJ_BEGIN, TrajBegin(2, 2, 10, 777).encode())
        await raw.reply(230)
        await raw.frame(231, MsgType.TRAJ_DATA, TrajData(0, (points[0],)).encode())
        await raw.reply(231)
        crc = points_crc(points)
        cases = [
            (232, TrajExec(777, crc)),  # point 1 missing
            (233, TrajExec(778, crc)),  # wrong traj_id
        ]
        for seq, message in cases:
            await raw.frame(seq, MsgType.TRAJ_EXEC, message.encode())
            reply = await raw.reply(seq)
            assert Nak.decode(reply.payload) == Nak(ErrorCode.TRAJ_MISMATCH, State.LOAD_TRAJECTORY)
        await raw.frame(234, MsgType.TRAJ_DATA, TrajData(1, (points[1],)).encode())
        assert (await raw.reply(234)).msg_type == MsgType.ACK
        await raw.frame(235, MsgType.TRAJ_DATA, TrajData(2, (points[1],)).encode())  # past n
        assert Nak.decode((await raw.reply(235)).payload).error == ErrorCode.BAD_PAYLOAD
        await raw.frame(236, MsgType.TRAJ_EXEC, TrajExec(777, crc ^ 1).encode())
        assert Nak.decode((await raw.reply(236)).payload).error == ErrorCode.TRAJ_MISMATCH
        await raw.frame(237, MsgType.CANCEL)
        assert Ack.decode((await raw.reply(237)).payload).state == State.READY
    finally:
        await raw.close()


async def test_silent_host_trips_the_watchdog(backend: Backend) -> None:
    raw = await raw_at(backend, State.READY)
    try:
        points = [backend.build.fit(FAR)]
        await raw.frame(240, MsgType.TRAJ_BEGIN, TrajBegin(2, 1, 30, 9001).encode())
        await raw.reply(240)
        await raw.frame(241, MsgType.TRAJ_DATA, TrajData(0, tuple(points)).encode())
        await raw.reply(241)
        await raw.frame(242, MsgType.TRAJ_EXEC, TrajExec(9001, points_crc(points)).encode())
        assert Ack.decode((await raw.reply(242)).payload).state == State.KEYPOINTS_TRAJECTORY

        def into_error(frame) -> bool:
            return (
                frame.msg_type == MsgType.STATE
                and StateEvent.decode(frame.payload).next == State.ERROR_STATE
            )

        # Silence: no heartbeat, no poll (any valid frame would feed the watchdog).
        assert await raw.wait_for(into_error, 6 * backend.slack) is not None
        await raw.frame(243, MsgType.STATUS)
        status = Status.decode((await raw.reply(243)).payload)
        assert status.state == State.ERROR_STATE
        assert status.last_error == ErrorCode.WATCHDOG
        assert status.joints != points[0]
    finally:
        await raw.close()


async def test_end_holds_until_a_reset(fresh_backend: Backend) -> None:
    mirror = fresh_backend.mirror()
    await mirror.connect()
    try:
        await mirror.end()
        assert mirror.state is State.END
        for command in (mirror.initialize, mirror.release):
            with pytest.raises(FirmwareNak) as nak:
                await command()
            assert nak.value.code == ErrorCode.BAD_STATE
        await mirror.estop()  # END is final: the e-stop is acknowledged, END stays
        assert (await mirror.status()).state == State.END
    finally:
        await mirror.close()


# ------------------------------------------------------------------------ BANNER_REQUEST
async def test_banner_request_is_answered_with_its_seq_and_never_deduplicated(
    backend: Backend,
) -> None:
    raw = await raw_at(backend, State.NOP)
    try:

        def banner_for(seq: int):
            return lambda f: f.seq == seq and f.msg_type == MsgType.BANNER

        await raw.frame(250, MsgType.HOME)  # NAKed in NOP: stored for SEQ 250
        first = await raw.reply(250, 3 * backend.slack)
        assert Nak.decode(first.payload).error == ErrorCode.BAD_STATE
        replies = []
        for _ in range(2):  # same SEQ, real time: answered each time, not the stored NAK
            await raw.frame(250, MsgType.BANNER_REQUEST)
            replies.append(await raw.wait_for(banner_for(250), 3 * backend.slack))
        assert all(r is not None for r in replies)
        assert replies[0].payload == replies[1].payload
        assert not any(f.msg_type == MsgType.ACK for f in raw.received)  # the BANNER only
        await raw.frame(250, MsgType.HOME)  # the HOME retransmission: its stored reply
        assert (await raw.reply(250, 3 * backend.slack)).payload == first.payload
    finally:
        await raw.close()


async def test_banner_request_returns_the_boot_banner_in_every_state(
    fresh_backend: Backend,
) -> None:
    backend = fresh_backend
    boot_frame = await asyncio.to_thread(read_boot_banner, backend.path, 10 * backend.slack)
    assert boot_frame is not None and boot_frame.seq == BOOT_BANNER_SEQ
    boot = Banner.decode(boot_frame.payload)
    build = backend.build
    assert (boot.home, boot.limit_min, boot.limit_max) == (build.home, build.limit_min,
                                                           build.limit_max)
    assert boot.max_points == build.max_points
    mirror = backend.mirror()
    await mirror.connect()  # pyserial flushes the port on open: the mirror has to ask
    try:
        assert mirror.banner == boot
        seen = {State.NOP: await mirror.request_banner()}
        with mirror.subscribe() as events:

            async def entered(state: State) -> None:
                async for event in events:
                    if isinstance(event, StateChanged) and event.state is state:
                        return

            init = asyncio.ensure_future(mirror.initialize())
            await asyncio.wait_for(entered(State.INITIALIZE), 10 * backend.slack)
            seen[State.INITIALIZE] = await mirror.request_banner()
            await init
            seen[State.READY] = await mirror.request_banner()
            target = build.fit((150, 60, 120, 60, 120, 40))
            move = asyncio.ensure_future(mirror.execute_keypoints([target], 10))
            await asyncio.wait_for(entered(State.KEYPOINTS_TRAJECTORY), 10 * backend.slack)
            seen[State.KEYPOINTS_TRAJECTORY] = await mirror.request_banner()
            running = await mirror.status()
            result = await move  # mid-trajectory requests do not disturb the motion
        assert running.state == State.KEYPOINTS_TRAJECTORY
        assert running.running_traj_id == result.traj_id
        assert result.joints == target and not result.duplicate
        await mirror.estop()
        seen[State.ERROR_STATE] = await mirror.request_banner()
        status = await mirror.status()
        assert (status.state, status.last_error) == (State.ERROR_STATE, ErrorCode.ESTOP)
        assert seen == {state: boot for state in seen}
        assert mirror.stats.resets == 0  # no banner reply was taken for a reboot
        await mirror.release()
    finally:
        await mirror.close()
