"""The run recorder: camera frames (downscaled), marker detections, tracks and blocks in 3D, the
arm's joints and its FK skeleton, planned and executed paths, and task events, each stamped with
the daemon's clock (the `daemon` timeline, seconds) so the viewer replays the run as it was.

Entities: `camera/image` (+ `camera/image/markers`), `world/tracks`, `world/blocks`,
`world/arm` (link origins), `arm/joints/<name>` (radians), `world/paths/<planned|executed>`,
`events`. Robot frame, metres.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from roboeye.errors import UserError
from roboeye.kinematics.dh import DHChain, joint_origins
from roboeye.profiles import RobotProfile

#: Frames are stored at most this wide (the viewer needs a look, not the full 1080p).
FRAME_MAX_WIDTH_PX = 640
FRAME_JPEG_QUALITY = 80
TIMELINE = "daemon"


def import_rerun() -> Any:
    """The rerun module, or a one-line error that says how to install the extra."""
    try:
        import rerun
    except ImportError:
        raise UserError("--record needs the optional extra: pip install 'roboeye[rerun]' "
                        "(rerun-sdk is not installed)") from None
    return rerun


class RunRecorder:
    def __init__(self, path: Path, robot: RobotProfile, name: str = "roboeye run") -> None:
        self._rr = import_rerun()
        self.file_path = Path(path)
        self._robot = robot
        self._chain = DHChain.from_profile(robot)
        self._stream = self._rr.RecordingStream("roboeye", recording_id=None)
        self._stream.send_recording_name(name)
        try:
            self._stream.save(str(self.file_path))
        except Exception as error:  # rerun raises its own error types for a bad sink path
            raise UserError(f"--record {self.file_path}: cannot write the recording "
                            f"({error})") from None

    def _at(self, t_s: float) -> None:
        self._stream.set_time(TIMELINE, duration=float(t_s))

    def frame(self, t_s: float, image_bgr: NDArray[np.uint8],
              markers_px: Sequence[tuple[int, ArrayLike]] = ()) -> None:
        """A camera frame, downscaled, with each detected marker's outline (corners in px of
        the full-size image, TL TR BR BL)."""
        self._at(t_s)
        h, w = image_bgr.shape[:2]
        scale = min(1.0, FRAME_MAX_WIDTH_PX / w)
        small = cv2.resize(image_bgr, (round(w * scale), round(h * scale)),
                           interpolation=cv2.INTER_AREA) if scale < 1 else image_bgr
        ok, jpeg = cv2.imencode(".jpg", small, [cv2.IMWRITE_JPEG_QUALITY, FRAME_JPEG_QUALITY])
        if ok:
            self._stream.log("camera/image", self._rr.EncodedImage(
                contents=jpeg.tobytes(), media_type="image/jpeg"))
        if markers_px:
            quads = [np.asarray(corners, float).reshape(4, 2) for _, corners in markers_px]
            outlines = [np.vstack([quad, quad[:1]]) * scale for quad in quads]
            self._stream.log("camera/image/markers", self._rr.LineStrips2D(
                outlines, labels=[f"marker {marker_id}" for marker_id, _ in markers_px]))

    def tracks(self, t_s: float, tracks_robot_m: Sequence[tuple[str, ArrayLike]]) -> None:
        self._at(t_s)
        self._log_points("world/tracks", tracks_robot_m)

    def blocks(self, t_s: float, blocks_robot_m: Sequence[tuple[str, ArrayLike]]) -> None:
        self._at(t_s)
        self._log_points("world/blocks", blocks_robot_m)

    def _log_points(self, entity: str, labelled: Sequence[tuple[str, ArrayLike]]) -> None:
        positions = np.array([np.asarray(p, float)[:3] for _, p in labelled]).reshape(-1, 3)
        self._stream.log(entity, self._rr.Points3D(positions, labels=[k for k, _ in labelled]))

    def joints(self, t_s: float, q_rad: ArrayLike) -> None:
        """The arm's joint angles (one scalar series per joint) and its skeleton by FK."""
        self._at(t_s)
        q = np.asarray(q_rad, float)
        for spec, value in zip(self._robot.joints, q, strict=True):
            self._stream.log(f"arm/joints/{spec.name}", self._rr.Scalars(float(value)))
        self._stream.log("world/arm", self._rr.LineStrips3D([joint_origins(self._chain, q)]))

    def path(self, t_s: float, kind: str, points_robot_m: ArrayLike) -> None:
        """A planned or executed tip path (robot frame, metres)."""
        self._at(t_s)
        self._stream.log(f"world/paths/{kind}", self._rr.LineStrips3D(
            [np.asarray(points_robot_m, float).reshape(-1, 3)]))

    def event(self, t_s: float, kind: str, text: str) -> None:
        self._at(t_s)
        self._stream.log("events", self._rr.TextLog(f"{kind}: {text}"))

    def close(self) -> None:
        self._stream.flush()
        self._stream.disconnect()
