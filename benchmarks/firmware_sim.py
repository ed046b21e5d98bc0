"""The real Braccio firmware in simavr: how closely the servo pulses follow the commands.

Runs random keypoint trajectories (seeded) and one e-stop mid-trajectory through the pty,
then a few on the PCA9685 build against the bridge's PCA9685 register model,
then reads the recorded pulses (simulated timestamps): the largest deviation of any 20 ms
servo frame from the commanded 1-degree path, the final-pose error (median over the held
frames), the pulse-width error against the Servo-library formula, and the e-stop: steps
made after it, frames until the pulses freeze.

Peer: the wall clock, as the ratio of simulated to wall time (simavr paces itself to wall
time while the firmware sleeps; below 1 means the machine was too slow to keep up).

    python benchmarks/firmware_sim.py [--quick] [--seed N]
"""

from __future__ import annotations

import argparse
import json
import random
import statistics
import sys
import tempfile
import time
from pathlib import Path

from roboeye.control.frames import MsgType, State, Status, encode_frame
from roboeye.progress import progress

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the simavr test helpers
from tests.firmware.simlink import (
    BRACCIO_ELF,
    PCA9685_ELF,
    SimFirmware,
    read_pca9685_widths,
    read_pulse_frames,
    running,
)
from tests.firmware.trajectories import (
    deviation,
    frames_between,
    held_position,
    keypoint_path,
    match_path,
)

HOME = (90, 90, 90, 90, 90, 73)
LIMIT_MIN = (0, 15, 0, 0, 0, 10)
LIMIT_MAX = (180, 165, 180, 180, 180, 73)
DELTA_T_MS = 20
HOLD_S = 0.4


def random_keypoints(rng: random.Random, n: int) -> list[tuple[int, ...]]:
    return [
        tuple(rng.randint(lo, hi) for lo, hi in zip(LIMIT_MIN, LIMIT_MAX, strict=True))
        for _ in range(n)
    ]


def run_one(sim: SimFirmware, pulses: Path, keypoints, traj_id: int) -> dict:
    start = sim.status()
    sim.load(2, keypoints, DELTA_T_MS, traj_id)
    t0 = sim.status().uptime_ms
    sim.clear_events()
    sim.ack(MsgType.TRAJ_EXEC, sim.exec_payload(keypoints, traj_id))
    sim.wait_traj_done(traj_id, timeout=120)
    t1 = sim.status().uptime_ms
    time.sleep(HOLD_S)
    t2 = sim.status().uptime_ms
    frames = read_pulse_frames(pulses)
    path = keypoint_path(start.joints, keypoints)
    held = held_position(frames_between(frames, t1, t2))
    return {
        "steps": len(path) - 1,
        "frames": len(frames_between(frames, t0, t1)),
        "max_dev_deg": match_path(frames_between(frames, t0, t1), path),
        "final_err_deg": max(abs(h - k) for h, k in zip(held, keypoints[-1], strict=True)),
        "held_frames": frames_between(frames, t1, t2),
        "target": keypoints[-1],
    }


def run_estop(sim: SimFirmware, pulses: Path, rng: random.Random) -> dict:
    target = (5, 150, 30, 160, 20, 20)
    sim.load(2, [target], 30, 999)
    sim.clear_events()
    sim.ack(MsgType.TRAJ_EXEC, sim.exec_payload([target], 999))
    at_progress = rng.randint(20, 120)
    while sim.status().progress < at_progress:
        time.sleep(0.02)
    stop, query = sim.next_seq(), sim.next_seq()
    sim.write(encode_frame(stop, MsgType.ESTOP, b"") + encode_frame(query, MsgType.STATUS, b""))
    sim.reply(stop)
    at_stop = Status.decode(sim.reply(query).payload)
    assert at_stop.state == State.ERROR_STATE
    time.sleep(1.0)
    frames = read_pulse_frames(pulses)
    t_us = at_stop.uptime_ms * 1000
    after = [f for f in frames if f.t_us > t_us]
    before = [f for f in frames if f.t_us < t_us - 1000]
    moving = [f for f in after if deviation(f, at_stop.joints) > 1.0]
    held = held_position(after)
    return {
        "progress_at_stop": at_stop.progress,
        "steps_after": round(max(abs(h - j) for h, j in zip(held, at_stop.joints, strict=True))),
        "frames_until_frozen": len(moving),
        "last_frame_before_deg": deviation(before[-1], at_stop.joints),
    }


def pca9685_counts(deg: int) -> int:
    """The PCA9685 build's counts for a servo degree (firmware/src/pca9685.cpp)."""
    return 102 + (deg * (512 - 102) + 90) // 180


def run_pca9685(rng: random.Random, n_traj: int) -> dict:
    """The PCA9685 build against the bridge's register model: after each trajectory, every
    channel's counts against the firmware's formula for the target, and every degree of the
    interpolated path seen on the outputs."""
    with tempfile.TemporaryDirectory() as tmp:
        log_path = Path(tmp) / "pca9685.csv"
        with running(PCA9685_ELF, pca9685=log_path) as sim:
            banner = sim.banner()
            lo, hi = banner.limit_min, banner.limit_max
            sim.initialize()
            wrong, steps, missed = 0, 0, 0
            for i in range(n_traj):
                start = sim.status()
                keypoints = [tuple(rng.randint(a, b) for a, b in zip(lo, hi, strict=True))]
                sim.load(2, keypoints, 10, 100 + i)
                t0 = sim.status().uptime_ms
                sim.clear_events()
                sim.ack(MsgType.TRAJ_EXEC, sim.exec_payload(keypoints, 100 + i))
                sim.wait_traj_done(100 + i, timeout=120)
                t1 = sim.wait_sim_ms(20)
                log = read_pca9685_widths(log_path)
                final = [0] * 16
                for t, ch, _, counts in log:
                    if t <= t1 * 1000:
                        final[ch] = counts
                wrong += sum(f != pca9685_counts(k) for f, k in zip(final, keypoints[0],
                                                                   strict=False))
                path = keypoint_path(start.joints, keypoints, lo[0], hi[0])
                steps += len(path) - 1
                for ch in range(6):  # every degree of the path on the outputs
                    seen = {c for t, c_ch, _, c in log if c_ch == ch and t0 * 1000 <= t}
                    degrees = {p[ch] for p in path} - {start.joints[ch]}
                    missed += sum(pca9685_counts(d) not in seen for d in degrees)
    return {"pca_trajectories": n_traj, "pca_channels_wrong": wrong,
            "pca_steps": steps, "pca_degrees_missed": missed}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="2 trajectories instead of 8")
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args()
    rng = random.Random(args.seed)
    n_traj = 2 if args.quick else 8
    with tempfile.TemporaryDirectory() as tmp:
        pulses = Path(tmp) / "pulses.csv"
        wall0 = time.monotonic()
        with running(BRACCIO_ELF, pulses) as sim:
            sim_t0 = sim.status().uptime_ms
            sim.initialize()
            runs = [
                run_one(sim, pulses, random_keypoints(rng, 3), traj_id=i + 1)
                for i in progress(range(n_traj), "trajectories")
            ]
            estop = run_estop(sim, pulses, rng)
            sim_ms = sim.status().uptime_ms - sim_t0
        wall_ms = (time.monotonic() - wall0) * 1000
    pca = run_pca9685(rng, 2 if args.quick else 4)
    width_err_us = [
        abs(d - k) * (2400 - 544) / 180
        for r in runs
        for f in r["held_frames"]
        for d, k in zip(f.deg, r["target"], strict=True)
    ]
    width_err_us.sort()
    result = {
        "trajectories": n_traj,
        "steps": sum(r["steps"] for r in runs),
        "frames": sum(r["frames"] for r in runs),
        "max_path_dev_deg": round(max(r["max_dev_deg"] for r in runs), 3),
        "max_final_err_deg": round(max(r["final_err_deg"] for r in runs), 3),
        "width_err_us_median": round(statistics.median(width_err_us), 2),
        "width_err_us_p99": round(width_err_us[int(0.99 * (len(width_err_us) - 1))], 2),
        "width_err_us_max": round(width_err_us[-1], 2),
        "estop_steps_after": estop["steps_after"],
        "estop_frames_until_frozen": estop["frames_until_frozen"],
        "estop_last_frame_before_deg": round(estop["last_frame_before_deg"], 3),
        "sim_over_wall": round(sim_ms / wall_ms, 3),
        **pca,
    }
    print(f"{'trajectories (3 random keypoints each, 20 ms/deg)':<52}{n_traj:>10}")
    print(f"{'1-degree steps / servo frames checked':<52}{result['steps']:>5} / {result['frames']}")
    print(f"{'max deviation of a frame from the path (deg)':<52}{result['max_path_dev_deg']:>10}")
    print(f"{'max final-pose error, median of held frames (deg)':<52}"
          f"{result['max_final_err_deg']:>10}")
    print(f"{'pulse width error median / p99 / max (us)':<52}{result['width_err_us_median']:>5} / "
          f"{result['width_err_us_p99']} / {result['width_err_us_max']}")
    print(f"{'e-stop: steps after it / frames until frozen':<52}{estop['steps_after']:>5} / "
          f"{estop['frames_until_frozen']}")
    print(f"{'simulated / wall time (peer: wall clock)':<52}{result['sim_over_wall']:>10}")
    print(f"{'PCA9685: channels off target after a trajectory':<52}{pca['pca_channels_wrong']:>5}"
          f" of {6 * pca['pca_trajectories']}")
    print(f"{'PCA9685: degrees of the path never output / steps':<52}"
          f"{pca['pca_degrees_missed']:>5} / {pca['pca_steps']}")
    print(json.dumps(result))


if __name__ == "__main__":
    main()
