"""The feedback contract of the bus drivers, one suite against both emulators: a trajectory
counts as executed only when the read-back reached each keypoint in time; each fault fails
the motion with its reason and the servo named; e-stop; the daemon-loop watchdog; deadband."""

from __future__ import annotations

import asyncio
import statistics
import time

import pytest

from roboeye.control.bus import BusError
from roboeye.control.errors import MotionFailed, ServoOutOfRange
from roboeye.sim.bus import BusFaults

from .bus_emulated import DELTA_T_MS, VENDORS, driver, emulator, profile, servo_id, specs

KEYPOINTS = [[12, 8, -6, 5, 0, 8], [-8, 4, 6, -5, 10, 0], [0, 0, 0, 0, 0, 0]]
TOLERANCE_DEG = 2.0


async def _ready(vendor: str, port: str, **options):
    arm = driver(vendor, port, **options)
    await arm.connect()
    await arm.initialize()
    return arm


def _sign(vendor: str, joint: int) -> int:
    return -1 if profile(vendor).bus.servos[joint].reverse else 1


def _true_deg(bus, vendor: str, joint: int) -> float:
    """Where the emulated shaft is, in the profile's degrees."""
    spec = profile(vendor).bus.servos[joint]
    return (bus.chain.servo(spec.id).position - spec.zero_tick) * _sign(vendor, joint) \
        * 360 / 4096


@pytest.mark.parametrize("vendor", VENDORS)
async def test_each_keypoint_is_confirmed_by_the_read_back(vendor: str) -> None:
    with emulator(vendor) as bus:
        arm = await _ready(vendor, bus.path, tolerance_deg=TOLERANCE_DEG)
        try:
            state = await arm.execute_keypoints(KEYPOINTS, DELTA_T_MS)
        finally:
            await arm.close()
        assert state.state == "READY"
        assert state.servo_deg == pytest.approx(KEYPOINTS[-1], abs=TOLERANCE_DEG)
        for joint in range(6):  # the emulated shafts, not just what the driver says
            assert _true_deg(bus, vendor, joint) == pytest.approx(0, abs=TOLERANCE_DEG)
        for keypoint in KEYPOINTS:  # every keypoint was passed within the tolerance
            assert min(max(abs(a - b) for a, b in zip(sample.servo_deg, keypoint, strict=True))
                       for sample in arm.trace) <= TOLERANCE_DEG
        # Read back at 50 Hz or more: the loop's own share of a cycle (beyond the sync read's
        # round trip) is at most 10 ms, so a bus that answers within 10 ms (4-5 ms here on an
        # idle machine) is read at 50 Hz; on a loaded one the round trip itself grows.
        own = [b.t_s - a.t_s - b.read_s for a, b in zip(arm.trace, arm.trace[1:], strict=False)]
        assert statistics.median(own) <= 0.010, own
        intervals = [b.t_s - a.t_s for a, b in zip(arm.trace, arm.trace[1:], strict=False)]
        if statistics.median(sample.read_s for sample in arm.trace) <= 0.010:
            assert statistics.median(intervals) <= 1 / 50


@pytest.mark.parametrize("vendor", VENDORS)
async def test_a_point_outside_the_limits_is_refused_before_sending(vendor: str) -> None:
    with emulator(vendor) as bus:
        arm = await _ready(vendor, bus.path)
        try:
            with pytest.raises(ServoOutOfRange, match="outside"):
                await arm.execute_keypoints([[0, 150, 0, 0, 0, 0]], DELTA_T_MS)
            assert (await arm.status()).state == "READY"
        finally:
            await arm.close()


def _fault(name: str, bus, vendor: str, joint: int) -> None:
    servo = servo_id(vendor, joint)
    if name in ("overload", "stall"):  # which is seen first: the servo's overload_s
        bus.chain.set_load(servo, 2.0)
    elif name == "overheat":
        bus.chain.set_temperature(servo, 95.0)
    elif name == "undervoltage":
        bus.chain.set_supply(3.0)


@pytest.mark.parametrize("vendor", VENDORS)
@pytest.mark.parametrize(("fault", "reason", "overload_s"), [
    ("overload", "overload", 0.05),
    ("stall", "stalled", 30.0),  # a load the motor cannot turn, no overload bit (yet)
    ("overheat", "overheat", 30.0),
    ("undervoltage", "undervoltage", 30.0),
])
async def test_a_fault_fails_the_motion_with_its_reason(vendor, fault, reason,
                                                        overload_s) -> None:
    joint = 2
    with emulator(vendor, specs(vendor, overload_s=overload_s)) as bus:
        arm = await _ready(vendor, bus.path, stall_s=0.1)
        try:
            _fault(fault, bus, vendor, joint)
            with pytest.raises(MotionFailed) as caught:
                await arm.execute_keypoints(KEYPOINTS[:1], DELTA_T_MS)
            state = await arm.status()
        finally:
            await arm.close()
    message = str(caught.value)
    assert reason in message
    if fault != "undervoltage":  # the supply is every servo's: the first one is named
        assert f"servo id {servo_id(vendor, joint)} ({profile(vendor).joints[joint].name})" \
            in message
    assert state.state == "ERROR_STATE"


@pytest.mark.parametrize("vendor", VENDORS)
async def test_release_reboots_after_a_hardware_error_and_the_arm_moves_again(vendor) -> None:
    joint = 1
    with emulator(vendor, specs(vendor, overload_s=0.05)) as bus:
        arm = await _ready(vendor, bus.path)
        try:
            bus.chain.set_load(servo_id(vendor, joint), 2.0)
            with pytest.raises(MotionFailed, match="overload"):
                await arm.execute_keypoints(KEYPOINTS[:1], DELTA_T_MS)
            with pytest.raises(MotionFailed, match="ERROR_STATE"):
                await arm.execute_keypoints(KEYPOINTS[:1], DELTA_T_MS)
            bus.chain.set_load(servo_id(vendor, joint), 0.0)
            assert (await arm.release()).state == "RELEASE"
            assert arm.bus.stats["reboots"] >= 1
            await arm.initialize()
            state = await arm.execute_keypoints(KEYPOINTS[:1], DELTA_T_MS)
        finally:
            await arm.close()
        assert state.state == "READY" and state.error is None
        assert state.servo_deg == pytest.approx(KEYPOINTS[0], abs=TOLERANCE_DEG)


@pytest.mark.parametrize("vendor", VENDORS)
async def test_a_servo_that_stops_answering_is_named(vendor: str) -> None:
    joint = 3
    with emulator(vendor) as bus:
        arm = await _ready(vendor, bus.path)
        try:
            bus.chain.silence(servo_id(vendor, joint))
            with pytest.raises(BusError) as caught:
                await arm.execute_keypoints(KEYPOINTS[:1], DELTA_T_MS)
            assert (arm._arm_state()).state == "ERROR_STATE"
        finally:
            await arm.close()
    name = profile(vendor).joints[joint].name
    assert f"servo id {servo_id(vendor, joint)} ({name}) stopped answering" in str(caught.value)


@pytest.mark.parametrize("vendor", VENDORS)
async def test_a_brown_out_mid_motion_fails_it_naming_the_servo(vendor: str) -> None:
    joint = 1
    with emulator(vendor, specs(vendor, boot_s=0.05)) as bus:
        arm = await _ready(vendor, bus.path)
        try:
            motion = asyncio.ensure_future(arm.execute_keypoints(
                [[20, 20, -20, 20, 20, 20]], 10))
            await asyncio.sleep(0.1)
            bus.chain.brown_out(servo_id(vendor, joint))
            with pytest.raises((MotionFailed, BusError)) as caught:
                await motion
        finally:
            await arm.close()
    assert f"servo id {servo_id(vendor, joint)}" in str(caught.value)


@pytest.mark.parametrize("vendor", VENDORS)
async def test_lost_and_corrupted_packets_are_read_again(vendor: str) -> None:
    faults = BusFaults(reply_lost_rate=0.01, reply_corrupt_rate=0.01, seed=7)
    with emulator(vendor, faults=faults) as bus:
        arm = await _ready(vendor, bus.path)
        try:
            state = await arm.execute_keypoints(KEYPOINTS, DELTA_T_MS)
        finally:
            await arm.close()
    assert state.servo_deg == pytest.approx(KEYPOINTS[-1], abs=TOLERANCE_DEG)
    assert faults.counts["reply_lost"] + faults.counts["reply_corrupt"] > 0
    assert arm.bus.stats["retries"] > 0


@pytest.mark.parametrize("vendor", VENDORS)
@pytest.mark.parametrize("mode", ["torque-off", "hold"])
async def test_estop_stops_the_motion_torque_off_or_holding(vendor: str, mode: str) -> None:
    with emulator(vendor) as bus:
        arm = await _ready(vendor, bus.path, estop=mode)
        try:
            motion = asyncio.ensure_future(arm.execute_keypoints([[40, 0, 0, 0, 0, 0]], 20))
            await asyncio.sleep(0.25)
            state = await arm.estop()
            with pytest.raises(MotionFailed, match="e-stop"):
                await motion
            stopped_at = _true_deg(bus, vendor, 0)
            await asyncio.sleep(0.1)
            torque = [bus.chain.servo(s.id).torque_enabled for s in profile(vendor).bus.servos]
            assert _true_deg(bus, vendor, 0) == pytest.approx(stopped_at, abs=2.0)
        finally:
            await arm.close()
    assert state.state == "ERROR_STATE" and state.error == "ESTOP"
    assert 1 < stopped_at < 30  # stopped on its way, not at the goal
    assert torque == [mode == "hold"] * 6


@pytest.mark.parametrize("vendor", VENDORS)
async def test_recovering_from_a_hold_estop_never_lets_the_arm_go_limp(vendor: str) -> None:
    """After a `hold` e-stop, the daemon's way out of ERROR_STATE (`recover`) keeps every
    servo's torque on and the arm where it stopped, then the arm moves again; a servo in a
    hardware error is rebooted. It used to be RELEASE then INITIALIZE: torque off for every
    servo, and an RX200 or SO-101 arm drops under its own weight."""
    with emulator(vendor) as bus:
        arm = await _ready(vendor, bus.path, estop="hold")
        torque_offs: list[list[int]] = []
        set_torque = arm.bus.set_torque
        arm.bus.set_torque = lambda ids, on: (torque_offs.append(list(ids)) if not on
                                              else None, set_torque(ids, on))[1]
        try:
            motion = asyncio.ensure_future(arm.execute_keypoints([[40, 0, 0, 0, 0, 0]], 20))
            await asyncio.sleep(0.25)
            await arm.estop()
            with pytest.raises(MotionFailed):
                await motion
            bus.chain.set_load(servo_id(vendor, 1), 1.5)  # the shoulder overloads meanwhile
            await asyncio.sleep(profile_overload_s := 1.2)
            stopped_at = _true_deg(bus, vendor, 0)
            recovered = await arm.recover()
            torque = [bus.chain.servo(s.id).torque_enabled for s in profile(vendor).bus.servos]
            held_at = _true_deg(bus, vendor, 0)
            overloaded = bus.chain.state(servo_id(vendor, 1))
            bus.chain.set_load(servo_id(vendor, 1), 0.0)
            moved = await arm.execute_keypoints([[10, 0, 0, 0, 0, 0]], DELTA_T_MS)
        finally:
            await arm.close()
    assert profile_overload_s > 1.0  # past the emulated servos' overload time
    assert torque_offs == []
    assert recovered.state == "READY" and recovered.error is None
    assert held_at == pytest.approx(stopped_at, abs=0.5)
    assert torque == [True] * 6
    # A Dynamixel latches its overload until rebooted; an STS3215's status is live (its
    # unloading condition took the torque off, which recover turned back on).
    assert overloaded.reboots == (vendor == "dynamixel") and overloaded.error_bits == 0
    assert moved.servo_deg[0] == pytest.approx(10, abs=TOLERANCE_DEG)


@pytest.mark.parametrize("vendor", VENDORS)
async def test_the_watchdog_stops_the_arm_when_the_event_loop_stalls(vendor: str) -> None:
    """The buses have no watchdog of ours: a thread stops the arm when the loop that
    commands it has not run for loop_stall_s while the arm moves."""
    with emulator(vendor) as bus:
        arm = await _ready(vendor, bus.path, loop_stall_s=0.15)
        try:
            motion = asyncio.ensure_future(arm.execute_keypoints([[40, 0, 0, 0, 0, 0]], 20))
            await asyncio.sleep(0.1)
            time.sleep(0.5)  # the daemon's loop stuck in a blocking call
            torque = [bus.chain.servo(s.id).torque_enabled for s in profile(vendor).bus.servos]
            with pytest.raises(MotionFailed, match="e-stop"):
                await motion
        finally:
            await arm.close()
    assert arm.watchdog_stops == 1
    assert not any(torque)


@pytest.mark.parametrize("vendor", VENDORS)
async def test_a_still_target_is_not_sent_again_within_the_deadband(vendor: str) -> None:
    with emulator(vendor) as bus:
        arm = await _ready(vendor, bus.path, deadband_deg=0.5)
        try:
            await arm.execute_keypoints([[10, 10, 10, 10, 10, 10]], DELTA_T_MS)
            goals = [bus.chain.servo(s.id).table.get("goal_position")
                     for s in profile(vendor).bus.servos]
            jittered = [[10.3, 9.7, 10.4, 10, 9.6, 10.2]]
            await arm.execute_keypoints(jittered, DELTA_T_MS)
            after = [bus.chain.servo(s.id).table.get("goal_position")
                     for s in profile(vendor).bus.servos]
            await arm.execute_keypoints([[12, 10, 10, 10, 10, 10]], DELTA_T_MS)
            moved = bus.chain.servo(servo_id(vendor, 0)).table.get("goal_position")
        finally:
            await arm.close()
    assert after == goals
    assert moved != goals[0]


@pytest.mark.parametrize("vendor", VENDORS)
async def test_the_adapter_unplugged_is_one_line_and_a_new_connection_works(vendor) -> None:
    with emulator(vendor) as bus:
        arm = await _ready(vendor, bus.path)
        try:
            bus.unplug()
            with pytest.raises(BusError) as caught:
                await arm.execute_keypoints(KEYPOINTS[:1], DELTA_T_MS)
        finally:
            await arm.close()
        bus.replug()
        again = await _ready(vendor, bus.path)
        try:
            state = await again.execute_keypoints(KEYPOINTS[:1], DELTA_T_MS)
        finally:
            await again.close()
    assert "\n" not in str(caught.value) and bus.path in str(caught.value)
    assert state.servo_deg == pytest.approx(KEYPOINTS[0], abs=TOLERANCE_DEG)


#: One unit of each bus's profile velocity (deg/s) and acceleration (deg/s^2), from the
#: vendors' documents: Dynamixel 0.229 rev/min and 214.577 rev/min^2 (e-Manual, items 112
#: and 108); Feetech STS one step/s and 100 steps/s^2 of 4096 a turn (memory table 46, 41).
PROFILE_UNITS = {"dynamixel": (0.229 * 6.0, 214.577 / 10.0),
                 "feetech": (360 / 4096, 100 * 360 / 4096)}
PROFILE_ITEMS = {"dynamixel": ("profile_velocity", "profile_acceleration"),
                 "feetech": ("goal_speed", "acceleration")}


@pytest.mark.parametrize("vendor", VENDORS)
async def test_a_move_lasts_its_planned_time_and_reports_where_the_arm_rests(vendor) -> None:
    """The trapezoid the servos were given (distance / velocity + velocity / acceleration)
    lasts the planned 25 ms a degree, not a quarter more; the motion returns once the arm
    stopped, reporting where the shafts are (it used to return while they were still
    moving, 2 degrees short)."""
    target = [30, 10, -10, 20, 0, 20]
    delta_t_ms = 25
    with emulator(vendor) as bus:
        arm = await _ready(vendor, bus.path, tolerance_deg=TOLERANCE_DEG)
        try:
            state = await arm.execute_keypoints([target], delta_t_ms)
            true_deg = [_true_deg(bus, vendor, joint) for joint in range(6)]
            items = [(bus.chain.servo(s.id).table.get(PROFILE_ITEMS[vendor][0]),
                      bus.chain.servo(s.id).table.get(PROFILE_ITEMS[vendor][1]))
                     for s in profile(vendor).bus.servos]
        finally:
            await arm.close()
    assert state.servo_deg == pytest.approx(true_deg, abs=0.3)
    assert true_deg == pytest.approx(target, abs=0.3)
    velocity_unit, acceleration_unit = PROFILE_UNITS[vendor]
    planned_s = 30 * delta_t_ms / 1000
    for distance, (velocity, acceleration) in zip(target, items, strict=True):
        if distance == 0:
            continue
        v = abs(velocity) * velocity_unit
        lasts_s = abs(distance) / v + v / (acceleration * acceleration_unit)
        assert lasts_s == pytest.approx(planned_s, rel=0.1), (distance, velocity, acceleration)


@pytest.mark.parametrize("vendor", VENDORS)
async def test_the_same_driver_is_back_after_the_adapter_is_replugged(vendor) -> None:
    """Unplugged: the status is one line naming the port; replugged: the next status opens
    the port again by itself, the arm READY where it was (the servos stayed powered and kept
    their torque) and a move runs, with no new driver; after an e-stop, the replugged arm
    stays e-stopped."""
    with emulator(vendor) as bus:
        arm = await _ready(vendor, bus.path, estop="hold")
        try:
            await arm.execute_keypoints(KEYPOINTS[:1], DELTA_T_MS)
            bus.unplug()
            with pytest.raises(BusError) as caught:
                await arm.status()
            bus.replug()
            back = await arm.status()
            torque = [bus.chain.servo(s.id).torque_enabled for s in profile(vendor).bus.servos]
            moved = await arm.execute_keypoints(KEYPOINTS[1:2], DELTA_T_MS)
            await arm.estop()
            bus.unplug()
            with pytest.raises(BusError):
                await arm.status()
            bus.replug()
            still = await arm.status()
        finally:
            await arm.close()
    assert "\n" not in str(caught.value) and bus.path in str(caught.value)
    assert back.state == "READY" and back.error is None
    assert back.servo_deg == pytest.approx(KEYPOINTS[0], abs=TOLERANCE_DEG)
    assert torque == [True] * 6
    assert moved.servo_deg == pytest.approx(KEYPOINTS[1], abs=TOLERANCE_DEG)
    assert (still.state, still.error) == ("ERROR_STATE", "ESTOP")
