"""`roboeye camera serve`: a camera's timestamped frames on Zenoh, for a daemon on another
machine (docs/ZENOH.md "A remote camera"; the message and the clocks:
roboeye.daemon.zenoh_camera).

The camera is opened as the daemon opens its own: a V4L2 device through the daemon's
V4L2Source (a reader thread stamps each frame at capture and keeps only the newest), or, for
users and tests without a camera, a folder of images or a video replayed at its recorded pace
(the daemon's ReplaySource). While someone subscribes, each frame is encoded to JPEG off the
loop and put with Zenoh's drop congestion control, express: a slow network loses frames (the
newest wins) and never holds up the capture. The session is a peer that listens on the
endpoints given; a daemon dials it (`camera.endpoint`). A liveliness token says the server is
up.
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import stat
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from roboeye.camera_model import CameraModel
from roboeye.daemon.config import CameraConfig
from roboeye.daemon.sources import ReplaySource, V4L2Source
from roboeye.daemon.zenoh_camera import DEFAULT_NAME, FrameMeta, alive_key, frame_key
from roboeye.daemon.zenoh_config import ZenohConfig, open_session, session_settings
from roboeye.errors import SourceLost, UserError
from roboeye.vision.sources import CameraSource

#: A V4L2 device given by its index (/dev/videoN), as the daemon's camera.device takes it.
V4L2_INDEX_DIGITS = 3
#: The camera's reopening backoff after it is lost (s), as the daemon's.
BACKOFF_S = (0.2, 5.0)


@dataclass(frozen=True)
class ServeOptions:
    endpoints: tuple[str, ...]
    device: str
    name: str = DEFAULT_NAME
    width: int = 1280  # V4L2: the mode asked of the device
    height: int = 720
    fps: float = 30.0  # V4L2: asked of the device; replay: a folder without timestamps.json
    jpeg_quality: int = 90
    loop: bool = False  # replay: start again at the end
    delay_s: float = 0.0  # each frame held this long after its capture before it is sent
    auth: ZenohConfig | None = None  # --zenoh-auth: the users it accepts, its TLS files


def open_device(options: ServeOptions) -> CameraSource:
    """The camera DEVICE names (not opened yet): a V4L2 index or character device, an image
    folder or a video file; anything else (missing, a FIFO, a socket) is one line."""
    device = options.device
    # Not calibrated here: the sources only pass it on; the daemon has the calibration.
    camera = CameraModel(options.width, options.height, np.eye(3))
    v4l2 = CameraConfig("v4l2", device=device, width=options.width, height=options.height,
                        fps=options.fps)
    if device.isascii() and device.isdigit() and len(device) <= V4L2_INDEX_DIGITS:
        return V4L2Source(v4l2, camera)
    expected = ("expected a V4L2 device (/dev/videoN, or its index N), a folder of images or "
                "a video file")
    try:
        mode = Path(device).stat().st_mode
    except (OSError, ValueError) as error:
        why = error.strerror if isinstance(error, OSError) and error.strerror else error
        raise UserError(f"--device {device!r}: {why} ({expected})") from None
    if stat.S_ISCHR(mode):
        return V4L2Source(v4l2, camera)
    if stat.S_ISDIR(mode) or stat.S_ISREG(mode):
        return ReplaySource(Path(device), camera, options.fps, options.loop)
    raise UserError(f"--device {device!r}: not a device, folder or file ({expected})")


def server_settings(options: ServeOptions) -> dict[str, Any]:
    """A peer session listening on the endpoints given, nowhere else, scouting off; of
    --zenoh-auth only what the accepting side uses (its users file, its TLS files, the
    transport lease): a session with a user of its own and no users file refuses everyone."""
    auth = options.auth
    zc = ZenohConfig(**{k: getattr(auth, k) for k in (
        "users_file", "tls_root_ca", "tls_cert", "tls_key", "liveliness_timeout_s")}) \
        if auth is not None else ZenohConfig()
    return session_settings(zc, mode="peer", listen=options.endpoints, connect=())


def encode_jpeg(image_bgr: np.ndarray, quality: int) -> bytes:
    import cv2

    ok, data = cv2.imencode(".jpg", image_bgr, [cv2.IMWRITE_JPEG_QUALITY, quality])
    if not ok:
        raise SourceLost("the frame could not be encoded as JPEG")
    return data.tobytes()


async def _open(source: CameraSource) -> None:
    """The source opened, OpenCV's own warnings kept off stderr (a device that is not one)."""
    import cv2

    from roboeye.validation.images import _quiet_opencv

    with _quiet_opencv(cv2):
        await source.open()


class CameraServer:
    """Publishes the frames of an opened source on a session (roboeye/camera/<name>/frame)."""

    def __init__(self, session: Any, options: ServeOptions,
                 say: Callable[[str], None]) -> None:
        import zenoh

        self.options = options
        self.say = say
        self.published = 0
        self._publisher = session.declare_publisher(
            frame_key(options.name), encoding="image/jpeg",
            congestion_control=zenoh.CongestionControl.DROP, express=True)
        self._token = session.liveliness().declare_token(alive_key(options.name))

    def close(self) -> None:
        for entity in (self._token, self._publisher):
            with contextlib.suppress(Exception):
                entity.undeclare()

    async def run(self, source: CameraSource) -> None:
        """Frames until a replay without --loop ends; a lost V4L2 camera is reopened with
        backoff, as the daemon does."""
        loop = asyncio.get_running_loop()
        backoff = BACKOFF_S[0]
        while True:
            try:
                frame = await source.read()
            except SourceLost as error:
                if isinstance(source, ReplaySource) and not self.options.loop:
                    self.say(f"{error}: {self.published} frames published")
                    return
                backoff = await self._reopen(source, error, backoff)
                continue
            backoff = BACKOFF_S[0]
            if not self._publisher.matching_status:
                continue  # nobody subscribes: no JPEG to make (the capture goes on)
            jpeg = await asyncio.to_thread(encode_jpeg, frame.image_bgr,
                                           self.options.jpeg_quality)
            height, width = frame.image_bgr.shape[:2]
            # The capture stamp is on this loop's monotonic clock: on the wall clock through
            # the offset between the two now (docs/ZENOH.md "Clocks").
            t_wall = frame.t_capture_s + (time.time() - loop.time())
            meta = FrameMeta(frame.index, width, height, t_wall, 0.0)
            hold_s = frame.t_capture_s + self.options.delay_s - loop.time()
            if hold_s > 0:
                loop.call_later(hold_s, self._put, jpeg, meta)
            else:
                self._put(jpeg, meta)

    async def _reopen(self, source: CameraSource, error: SourceLost, backoff: float) -> float:
        """Close and reopen the source until it opens; the backoff for its next loss."""
        while True:
            print(f"roboeye camera serve: {error}; reopening in {backoff:g} s",
                  file=sys.stderr, flush=True)
            with contextlib.suppress(Exception):
                await source.close()
            await asyncio.sleep(backoff)
            backoff = min(2 * backoff, BACKOFF_S[1])
            try:
                await _open(source)
                return backoff
            except SourceLost as again:
                error = again

    def _put(self, jpeg: bytes, meta: FrameMeta) -> None:
        """Zenoh's put with drop congestion control returns at once, sent or dropped."""
        sent = dataclasses.replace(meta, t_sent_wall_s=time.time())
        try:
            self._publisher.put(jpeg, attachment=sent.to_bytes())
            self.published += 1
        except Exception as error:  # the session closed under us: the loop stops next
            print(f"roboeye camera serve: frame {meta.index} not sent ({error})",
                  file=sys.stderr, flush=True)


async def serve(options: ServeOptions, say: Callable[[str], None] = print) -> int:
    """Open the camera (a bad device is one line before anything listens), then the session,
    and publish until the replay ends or the command is stopped."""
    source = open_device(options)
    try:
        await _open(source)
    except SourceLost as error:
        raise UserError(str(error)) from None
    session = None
    server = None
    try:
        session = await asyncio.to_thread(open_session, server_settings(options))
        server = CameraServer(session, options, say)
        say(f"roboeye camera serve: camera {options.name!r} ({options.device}) on "
            f"{frame_key(options.name)}, listening on {', '.join(options.endpoints)}")
        sys.stdout.flush()
        await server.run(source)
    finally:
        with contextlib.suppress(Exception):
            await source.close()
        if server is not None:
            server.close()
        if session is not None:
            with contextlib.suppress(Exception):
                session.close()
    return 0
