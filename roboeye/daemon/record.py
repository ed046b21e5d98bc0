"""`roboeye run --record FILE.rrd`: the daemon's run, sampled into the run recorder.

A supervised task of its own, off the hot path: every RECORD_PERIOD_S of the daemon's clock it
takes the newest frame and its detections, the world model, the arm's servo angles, the paths
the runner planned since, and the task/fsm/fault events (its own bus subscription, bounded like
any client's), and hands them to `RunRecorder` in one call off the event loop. A slow recorder
records fewer samples; it never holds up capture, vision or the arm.
"""

from __future__ import annotations

import asyncio
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from roboeye.daemon.sources import offload
from roboeye.profiles import servo_deg_to_joints
from roboeye.recording.recorder import RunRecorder

if TYPE_CHECKING:
    from roboeye.daemon.supervisor import Daemon

#: Samples per second of the daemon's clock (a frame in each; the viewer needs a look).
RECORD_PERIOD_S = 0.5
RECORDED_EVENTS = ("task", "fsm", "fault")


class DaemonRecording:
    def __init__(self, path: Path, daemon: Daemon) -> None:
        self.recorder = RunRecorder(path, daemon.profile, name=f"roboeye run ({path.name})")
        self.d = daemon
        self._paths: list[tuple[float, np.ndarray]] = []
        self._last_frame_index: int | None = None

    def planned_path(self, t_s: float, tip_robot_m: np.ndarray) -> None:
        """The runner's planned tip path (robot frame, m); written with the next sample."""
        self._paths.append((t_s, np.asarray(tip_robot_m, float)))

    async def run(self) -> None:
        subscriber = self.d.bus.subscribe(RECORDED_EVENTS)
        try:
            while True:
                await asyncio.sleep(RECORD_PERIOD_S)
                await offload(self._write, self._sample(), _drain(subscriber.queue))
        finally:
            self.d.bus.unsubscribe(subscriber)
            # At shutdown: the events since the last sample (a task's end, the last faults).
            self._write_events(_drain(subscriber.queue))

    def _sample(self) -> dict[str, Any]:
        """What to write, taken on the loop (references only: the writing is off it)."""
        d = self.d
        frame, detections = d.latest_frame, d.latest_detections
        if frame is not None and frame.index == self._last_frame_index:
            frame = None
        elif frame is not None:
            self._last_frame_index = frame.index
        paths, self._paths = self._paths, []
        world = d.perception.world
        return {
            "t_s": d.now(), "frame": frame,
            "markers": [(m.marker_id, m.corners_px) for m in detections.markers]
            if detections is not None and frame is not None else [],
            "t_world_s": detections.t_capture_s if detections is not None else d.now(),
            "tracks": [(o.key, o.xyz_m) for o in world if o.kind == "marker"],
            "blocks": [(o.key, o.xyz_m) for o in world if o.kind == "block"],
            "servo_deg": d.arm.servo_deg, "paths": paths}

    def _write(self, sample: dict[str, Any], events: list[dict[str, Any]]) -> None:
        rec = self.recorder
        frame = sample["frame"]
        if frame is not None:
            rec.frame(frame.t_capture_s, frame.image_bgr, sample["markers"])
        rec.tracks(sample["t_world_s"], sample["tracks"])
        rec.blocks(sample["t_world_s"], sample["blocks"])
        servo = sample["servo_deg"]
        if servo is not None:
            n = self.d.profile.n_joints
            rec.joints(sample["t_s"], servo_deg_to_joints(self.d.profile, np.asarray(servo[:n])))
        for t_s, points in sample["paths"]:
            rec.path(t_s, "planned", points)
        self._write_events(events)

    def _write_events(self, events: list[dict[str, Any]]) -> None:
        for event in events:
            self.recorder.event(event["t_s"], event["event"], _event_text(event["data"]))

    def close(self) -> None:
        self.recorder.close()


def _drain(queue: asyncio.Queue) -> list[dict[str, Any]]:
    events = []
    while not queue.empty():
        events.append(queue.get_nowait())
    return events


def _event_text(data: dict[str, Any]) -> str:
    return " ".join(f"{k}={v}" for k, v in data.items())
