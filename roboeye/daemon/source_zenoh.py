"""`[camera] source = "zenoh"`: the frames of a `roboeye camera serve` on another machine
(docs/ZENOH.md "A remote camera"; the message and the clocks: roboeye.daemon.zenoh_camera).

The source is a Zenoh client session of `camera.endpoint` with the daemon's own credentials
(the [zenoh] table's user and password_file, or its TLS files, whether or not the daemon is
a cell itself). Frames arrive on Zenoh's thread and only the newest is kept (`dropped` counts
the others); `read()` decodes it off the loop and stamps it with its capture time mapped to
the daemon's clock. The camera is lost (SourceLost, which the daemon reports as a
`camera_lost` fault before it reopens the source with backoff) when the server cannot be
reached, when its liveliness token goes (it stopped, or Zenoh stopped hearing from it), after
`camera.lost_after_s` without a frame, and when its frames are not of the calibrated size.
"""

from __future__ import annotations

import asyncio
import contextlib
import threading
import time
from typing import Any

import numpy as np

from roboeye.camera_model import CameraModel
from roboeye.daemon.config import CameraConfig
from roboeye.daemon.sources import offload
from roboeye.daemon.zenoh_camera import FrameMeta, alive_key, daemon_time, frame_key
from roboeye.daemon.zenoh_config import ZenohConfig
from roboeye.errors import SourceLost, UserError
from roboeye.vision.sources import Frame


class ZenohSource:
    def __init__(self, config: CameraConfig, camera: CameraModel,
                 credentials: ZenohConfig | None = None) -> None:
        assert config.endpoint is not None
        self.config = config
        self.camera = camera
        self.credentials = credentials
        self.where = f"camera {config.name!r} (zenoh {config.endpoint})"
        self._session: Any = None
        self._entities: list[Any] = []
        self._loop: asyncio.AbstractEventLoop | None = None
        self._lock = threading.Lock()
        self._latest: tuple[bytes, float, FrameMeta] | None = None
        self._new = asyncio.Event()
        self._gone: str | None = None
        self._index = 0
        self._last_t: float | None = None
        # Counters since the daemon started (status and logs; a test reads them too).
        self.dropped = 0  # frames replaced by a newer one before the daemon took them
        self.junk = 0  # samples that were not a frame (no attachment, not a JPEG)
        self.stale = 0  # frames not newer than the one before (the server's clock stepped)
        self.clock_ahead = 0  # frames stamped after their arrival: stamped at arrival

    async def open(self) -> None:
        from roboeye.daemon.zenoh_client import client_session

        self._loop = asyncio.get_running_loop()
        self._latest, self._gone, self._index, self._last_t = None, None, 0, None
        try:
            self._session = await asyncio.to_thread(
                client_session, [self.config.endpoint], self.credentials)
        except UserError as error:
            raise SourceLost(f"{self.where}: {error}") from None
        s = self._session
        self._entities = [
            s.declare_subscriber(frame_key(self.config.name), self._on_frame),
            s.liveliness().declare_subscriber(alive_key(self.config.name), self._on_alive,
                                              history=True),
        ]

    # ------------------------------------------------------------------ Zenoh's threads
    def _on_frame(self, sample: Any) -> None:
        loop = self._loop
        assert loop is not None
        attachment = sample.attachment
        meta = FrameMeta.parse(attachment.to_bytes()) if attachment is not None else None
        if meta is None:
            self.junk += 1
            return
        clock_now = loop.time()  # the loop's clock is monotonic and readable from here
        t_capture = daemon_time(meta.t_capture_wall_s, time.time(), clock_now)
        if t_capture > clock_now:
            self.clock_ahead += 1
            t_capture = clock_now
        with self._lock:
            if self._latest is not None:
                self.dropped += 1
            self._latest = (sample.payload.to_bytes(), t_capture, meta)
        with contextlib.suppress(RuntimeError):  # the loop closed
            loop.call_soon_threadsafe(self._new.set)

    def _on_alive(self, sample: Any) -> None:
        import zenoh

        if sample.kind == zenoh.SampleKind.DELETE:
            self._gone = f"{self.where}: the camera server is gone (stopped, or unreachable)"
            loop = self._loop
            assert loop is not None
            with contextlib.suppress(RuntimeError):
                loop.call_soon_threadsafe(self._new.set)

    # ------------------------------------------------------------------ the daemon's loop
    def _take(self) -> tuple[bytes, float, FrameMeta] | None:
        with self._lock:
            latest, self._latest = self._latest, None
        return latest

    async def read(self) -> Frame:
        loop = asyncio.get_running_loop()
        deadline = loop.time() + self.config.lost_after_s
        while True:
            self._new.clear()
            if self._gone:
                raise SourceLost(self._gone)
            latest = self._take()
            if latest is not None:
                frame = await self._frame(*latest)
                if frame is not None:
                    return frame
                continue
            remaining = deadline - loop.time()
            if remaining <= 0:
                raise SourceLost(f"{self.where}: no frame for {self.config.lost_after_s:g} s")
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(self._new.wait(), remaining)

    async def _frame(self, jpeg: bytes, t_capture: float, meta: FrameMeta) -> Frame | None:
        """The decoded frame, or None when it is to be skipped (not an image, or not newer
        than the last one); frames of another size than the calibrated are a lost camera."""
        if self._last_t is not None and t_capture <= self._last_t:
            self.stale += 1
            return None
        image = await offload(_decode, jpeg)
        if image is None:
            self.junk += 1
            return None
        size, expected = image.shape[1::-1], (self.config.width, self.config.height)
        if tuple(size) != expected:
            raise SourceLost(f"{self.where}: frames of {size[0]}x{size[1]}, expected the "
                             f"calibrated {expected[0]}x{expected[1]} (camera.width/height)")
        self._last_t = t_capture
        frame = Frame(image, t_capture, self._index, t_device_s=meta.t_capture_wall_s)
        self._index += 1
        return frame

    async def close(self) -> None:
        entities, self._entities = self._entities, []
        session, self._session = self._session, None
        for entity in entities:
            with contextlib.suppress(Exception):
                entity.undeclare()
        if session is not None:
            with contextlib.suppress(Exception):
                await asyncio.to_thread(session.close)


def _decode(jpeg: bytes) -> np.ndarray | None:
    import cv2

    from roboeye.validation.images import _quiet_opencv

    with _quiet_opencv(cv2):
        return cv2.imdecode(np.frombuffer(jpeg, np.uint8), cv2.IMREAD_COLOR)
