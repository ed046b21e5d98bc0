"""Trajectories through a faulty link: nothing may run twice or with wrong data, and every
trajectory must end confirmed or reported failed to the caller.

The FSM mirror drives the Python firmware emulator in process, on virtual time, through a
fake cable with 1 % byte corruption and 0.5 % byte loss in each direction, and a firmware
reset on about one host frame in 200 (heartbeats and polls included). After each failure the
caller recovers (release / initialize) and goes on with the next trajectory; failed ones are
not retried. The emulator's own record of what it executed is the ground truth.

Peer: the same run with a clean link (no faults), as a ratio of virtual time per trajectory.

    python benchmarks/link_faults.py [--quick] [--seed N]
"""

from __future__ import annotations

import argparse
import asyncio
import json
import random
import statistics
import time
from collections import Counter
from dataclasses import dataclass, field

from roboeye.control.errors import ArmError
from roboeye.control.frames import MOVING_STATES, State, TrajType
from roboeye.control.mirror import FirmwareMirror, MirrorConfig
from roboeye.sim.emulator import FirmwareConfig, FirmwareEmulator
from roboeye.sim.faults import ByteFaults, FirmwareFaults
from roboeye.sim.harness import InProcessFirmware
from roboeye.sim.virtual_time import run_virtual

CORRUPT_RATE = 0.01
DROP_RATE = 0.005
RESET_RATE = 1 / 200


@dataclass
class Trajectory:
    traj_type: TrajType
    points: tuple[tuple[int, ...], ...]
    delta_t_ms: int

    @property
    def key(self) -> tuple:
        return (int(self.traj_type), self.points, self.delta_t_ms)


@dataclass
class Outcome:
    trajectories: int = 0
    confirmed: int = 0
    reported_failed: int = 0
    failures: Counter = field(default_factory=Counter)
    recovery_ms: list[float] = field(default_factory=list)
    virtual_s: float = 0.0
    wall_s: float = 0.0
    executed_twice: int = 0
    executed_wrong: int = 0
    confirmed_not_executed: int = 0
    resets: int = 0
    retransmits: int = 0


def random_trajectory(rng: random.Random, config: FirmwareConfig) -> Trajectory:
    def point() -> tuple[int, ...]:
        return tuple(
            rng.randint(lo, hi) for lo, hi in zip(config.limit_min, config.limit_max, strict=True)
        )

    if rng.random() < 0.5:
        # Keypoints near the current region keep the motions short (a few hundred ms).
        base = point()
        pts = [
            tuple(
                min(max(v + rng.randint(-15, 15), lo), hi)
                for v, lo, hi in zip(base, config.limit_min, config.limit_max, strict=True)
            )
            for _ in range(rng.randint(1, 3))
        ]
        return Trajectory(TrajType.KEYPOINTS, tuple(pts), rng.randint(10, 20))
    return Trajectory(
        TrajType.POINTWISE, tuple(point() for _ in range(rng.randint(2, 25))), rng.randint(10, 30)
    )


async def ensure_ready(mirror: FirmwareMirror) -> None:
    """What a caller does after a failure: bring the arm back to READY."""
    for _ in range(50):
        try:
            status = await mirror.status()
            state = State(status.state)
            if state is State.READY:
                return
            if state is State.ERROR_STATE:
                await mirror.release()
            elif state is State.NOP:
                await mirror.initialize()
            elif state is State.LOAD_TRAJECTORY:
                await mirror.cancel()
            elif state in MOVING_STATES:
                await asyncio.sleep(0.5)
        except ArmError:
            await asyncio.sleep(0.05)
    raise RuntimeError("could not bring the emulated arm back to READY")


async def run(n: int, seed: int, faulty: bool) -> Outcome:
    rng = random.Random(seed)
    config = FirmwareConfig()
    faults = FirmwareFaults(reset_rate=RESET_RATE if faulty else 0.0, seed=seed + 1)

    def link_faults(offset: int) -> ByteFaults | None:
        if not faulty:
            return None
        return ByteFaults(corrupt_rate=CORRUPT_RATE, drop_rate=DROP_RATE, seed=seed + offset)

    firmware = InProcessFirmware(
        lambda send: FirmwareEmulator(send, config, faults), link_faults(2), link_faults(3)
    )
    emulator: FirmwareEmulator = firmware.emulator  # type: ignore[assignment]
    mirror = FirmwareMirror(firmware.factory, MirrorConfig(first_seq=1))
    loop = asyncio.get_running_loop()
    outcome = Outcome()
    sent: dict[tuple, int] = {}
    confirmed_keys: list[tuple] = []
    wall_start = time.perf_counter()
    await mirror.connect()
    await ensure_ready(mirror)
    recovered_resets = len(emulator.reset_times)
    start = loop.time()
    for i in range(n):
        trajectory = random_trajectory(rng, config)
        while trajectory.key in sent:
            trajectory = random_trajectory(rng, config)
        sent[trajectory.key] = i
        outcome.trajectories += 1
        try:
            if trajectory.traj_type is TrajType.KEYPOINTS:
                await mirror.execute_keypoints(trajectory.points, trajectory.delta_t_ms)
            else:
                await mirror.execute_pointwise(trajectory.points, trajectory.delta_t_ms)
            outcome.confirmed += 1
            confirmed_keys.append(trajectory.key)
        except ArmError as error:
            outcome.reported_failed += 1
            outcome.failures[type(error).__name__] += 1
        await ensure_ready(mirror)
        if len(emulator.reset_times) > recovered_resets:
            outcome.recovery_ms.append((loop.time() - emulator.reset_times[-1]) * 1000)
            recovered_resets = len(emulator.reset_times)
    outcome.virtual_s = loop.time() - start
    outcome.wall_s = time.perf_counter() - wall_start
    outcome.resets = len(emulator.reset_times)
    outcome.retransmits = mirror.stats.retransmits
    await mirror.close()
    firmware.close()

    executed = Counter(
        (e.traj_type, e.points, e.delta_t_ms) for e in emulator.executions
    )
    outcome.executed_twice = sum(1 for count in executed.values() if count > 1)
    outcome.executed_wrong = sum(count for key, count in executed.items() if key not in sent)
    completed = Counter(
        (e.traj_type, e.points, e.delta_t_ms) for e in emulator.executions if e.result == 0
    )
    outcome.confirmed_not_executed = sum(1 for key in confirmed_keys if not completed[key])
    return outcome


def percentile(values: list[float], q: float) -> float | None:
    if not values:
        return None
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, round(q / 100 * (len(ordered) - 1)))]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="100 trajectories instead of 1000")
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args()
    n = 100 if args.quick else 1000
    faulty = run_virtual(run(n, args.seed, faulty=True))
    clean = run_virtual(run(n, args.seed, faulty=False))
    median = statistics.median(faulty.recovery_ms) if faulty.recovery_ms else None
    p95 = percentile(faulty.recovery_ms, 95)
    print(f"{'link':<8}{'traj':>6}{'confirmed':>11}{'failed':>8}{'twice':>7}{'wrong':>7}"
          f"{'resets':>8}{'retx':>7}{'virtual s':>11}{'wall s':>8}")
    for name, o in (("faulty", faulty), ("clean", clean)):
        print(f"{name:<8}{o.trajectories:>6}{o.confirmed:>11}{o.reported_failed:>8}"
              f"{o.executed_twice:>7}{o.executed_wrong:>7}{o.resets:>8}{o.retransmits:>7}"
              f"{o.virtual_s:>11.1f}{o.wall_s:>8.2f}")
    print(f"failures by kind: {dict(faulty.failures)}")
    if median is not None:
        print(f"recovery after a reset: median {median:.0f} ms, p95 {p95:.0f} ms"
              f" over {len(faulty.recovery_ms)} resets (virtual time)")
    ratio = (faulty.virtual_s / faulty.trajectories) / (clean.virtual_s / clean.trajectories)
    print(f"time per trajectory, faulty / clean link: {ratio:.2f}")
    print(json.dumps({
        "trajectories": faulty.trajectories,
        "confirmed": faulty.confirmed,
        "reported_failed": faulty.reported_failed,
        "unaccounted": faulty.trajectories - faulty.confirmed - faulty.reported_failed,
        "executed_twice": faulty.executed_twice,
        "executed_wrong": faulty.executed_wrong,
        "confirmed_not_executed": faulty.confirmed_not_executed,
        "resets": faulty.resets,
        "retransmits": faulty.retransmits,
        "recovery_ms_median": median,
        "recovery_ms_p95": p95,
        "virtual_s": round(faulty.virtual_s, 1),
        "wall_s": round(faulty.wall_s, 2),
        "clean_confirmed": clean.confirmed,
        "time_per_trajectory_ratio_faulty_vs_clean": round(ratio, 3),
    }))


if __name__ == "__main__":
    main()
