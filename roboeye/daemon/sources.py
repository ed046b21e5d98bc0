"""Camera sources of the daemon (roboeye.vision.sources.CameraSource): a V4L2 device through
OpenCV and a replay of recorded frames; the simulated camera comes from roboeye.sim.

Blocking work goes through `offload`: a worker thread on a real clock; inline on the
simulator's virtual-time loop, where holding the loop is exactly what holds virtual time
(a 0.5 s render must not let a 2 s timeout expire).
"""

from __future__ import annotations

import asyncio
import json
import threading
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, TypeVar

import numpy as np

from roboeye.camera_model import CameraModel
from roboeye.daemon.config import CameraConfig, ConfigError
from roboeye.errors import SourceLost
from roboeye.vision.sources import CameraSource, Frame

if TYPE_CHECKING:
    from roboeye.daemon.zenoh_config import ZenohConfig

T = TypeVar("T")
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp")
#: Optional file beside replayed images: {"t_s": [capture time of each image, seconds]}.
TIMESTAMPS_FILE = "timestamps.json"


def on_virtual_time() -> bool:
    from roboeye.sim.virtual_time import VirtualTimeLoop

    return isinstance(asyncio.get_running_loop(), VirtualTimeLoop)


async def offload(fn: Callable[..., T], *args: object) -> T:
    """Run CPU-bound or blocking `fn` off the event loop (inline on virtual time)."""
    if on_virtual_time():
        return fn(*args)
    return await asyncio.to_thread(fn, *args)


class V4L2Source:
    """A webcam through cv2.VideoCapture(CAP_V4L2): a reader thread grabs frames as they come
    and stamps them at capture; `read()` hands over the newest one (older ones are dropped)."""

    def __init__(self, config: CameraConfig, camera: CameraModel) -> None:
        self.config = config
        self.camera = camera
        self._capture = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._latest: tuple[np.ndarray, float, int] | None = None
        self._failed: str | None = None
        self._new = asyncio.Event()
        self._loop: asyncio.AbstractEventLoop | None = None
        self.dropped = 0

    async def open(self) -> None:
        import cv2

        self._loop = asyncio.get_running_loop()
        device = self.config.device
        index = int(device) if device.isdigit() else device

        def _open():
            cap = cv2.VideoCapture(index, cv2.CAP_V4L2)
            if not cap.isOpened():
                raise SourceLost(f"camera {device}: cannot open")
            cap.set(cv2.CAP_PROP_FOURCC, cv2.VideoWriter_fourcc(*self.config.fourcc))
            cap.set(cv2.CAP_PROP_FRAME_WIDTH, self.config.width)
            cap.set(cv2.CAP_PROP_FRAME_HEIGHT, self.config.height)
            cap.set(cv2.CAP_PROP_FPS, self.config.fps)
            cap.set(cv2.CAP_PROP_BUFFERSIZE, 1)
            if self.config.exposure is not None:
                cap.set(cv2.CAP_PROP_AUTO_EXPOSURE, 1)  # V4L2 "manual"
                cap.set(cv2.CAP_PROP_EXPOSURE, self.config.exposure)
            return cap

        self._capture = await asyncio.to_thread(_open)
        self._stop.clear()
        self._failed = None
        self._thread = threading.Thread(target=self._grab_loop, name="v4l2-capture", daemon=True)
        self._thread.start()

    def _grab_loop(self) -> None:
        index = 0
        loop = self._loop
        assert loop is not None and self._capture is not None
        while not self._stop.is_set():
            ok, image = self._capture.read()
            t_capture = loop.time()  # the loop's clock is monotonic and readable from here
            if not ok or image is None:
                self._failed = f"camera {self.config.device}: read failed (unplugged?)"
                loop.call_soon_threadsafe(self._new.set)
                return
            if self._latest is not None:
                self.dropped += 1
            self._latest = (image, t_capture, index)
            index += 1
            loop.call_soon_threadsafe(self._new.set)

    async def read(self) -> Frame:
        while True:
            latest, self._latest = self._latest, None
            if latest is not None:
                image, t_capture, index = latest
                return Frame(image, t_capture, index)
            if self._failed:
                raise SourceLost(self._failed)
            self._new.clear()
            await self._new.wait()

    async def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            await asyncio.to_thread(self._thread.join, 2.0)
        if self._capture is not None:
            self._capture.release()
        self._capture = self._thread = None


class ReplaySource:
    """Recorded frames of a folder (sorted image files, optional timestamps.json) or of a
    video file, delivered at their recorded pace. At the end: SourceLost, or loop again.

    Pacing is a fixed schedule: frame k is due at t0 + (its recorded offset), so a late
    wake-up is not added to the next period (the rate stays the asked one). A frame is stamped
    with its due time (its capture time on the daemon's clock; a late delivery counts in the
    daemon's latency, as a real camera's frame waiting in its buffer would). When delivery
    falls more than a period behind (the reader was busy), the schedule restarts from now and
    `resyncs` counts it. A looped replay continues the schedule."""

    def __init__(self, path: Path, camera: CameraModel, fps: float = 30.0,
                 loop: bool = False, preload: bool = True) -> None:
        self.path = Path(path)
        self.camera = camera
        self.fps = fps
        self.loop = loop
        self.preload = preload
        self._images: list[np.ndarray] = []
        self._files: list[Path] = []
        self._periods_s: list[float] = []
        self._video = None
        self._index = 0
        self._due_t: float | None = None  # when the next frame is due (loop.time())
        self.resyncs = 0

    async def open(self) -> None:
        import cv2

        if self.path.is_dir():
            self._files = sorted(p for p in self.path.iterdir()
                                 if p.suffix.lower() in IMAGE_SUFFIXES)
            if not self._files:
                raise ConfigError(f"{self.path}: no image files to replay")
            times = self._timestamps(len(self._files))
            self._periods_s = [*np.diff(times).tolist(), 1.0 / self.fps]
            if self.preload and not self._images:
                self._images = await offload(lambda: [cv2.imread(str(p)) for p in self._files])
        else:
            self._video = cv2.VideoCapture(str(self.path))
            if not self._video.isOpened():
                raise SourceLost(f"{self.path}: cannot open the video")
            video_fps = self._video.get(cv2.CAP_PROP_FPS)
            self.fps = video_fps if video_fps and video_fps > 0 else self.fps
        self._index = 0
        self._due_t = None

    def _timestamps(self, n: int) -> np.ndarray:
        file = self.path / TIMESTAMPS_FILE
        if not file.exists():
            return np.arange(n) / self.fps
        try:
            times = np.asarray(json.loads(file.read_text())["t_s"], dtype=float)
        except (ValueError, KeyError, TypeError) as error:
            raise ConfigError(f"{file}: expected {{\"t_s\": [seconds, ...]}} ({error})") from None
        if times.shape != (n,) or np.any(np.diff(times) < 0):
            raise ConfigError(f"{file}: expected {n} non-decreasing times, one per image")
        return times

    def _load(self, i: int) -> np.ndarray | None:
        import cv2

        if self._video is not None:
            ok, image = self._video.read()
            return image if ok else None
        if i >= len(self._files):
            return None
        return self._images[i] if self._images else cv2.imread(str(self._files[i]))

    async def _image(self, i: int) -> np.ndarray | None:
        """Frame i: straight from memory when preloaded (no thread hop), else decoded off
        the loop."""
        if self._images:
            return self._images[i] if i < len(self._images) else None
        return await offload(self._load, i)

    def _period_s(self, i: int) -> float:
        return self._periods_s[i] if i < len(self._periods_s) else 1.0 / self.fps

    async def read(self) -> Frame:
        loop = asyncio.get_running_loop()
        if self._due_t is not None:
            await asyncio.sleep(max(0.0, self._due_t - loop.time()))
        image = await self._image(self._index)
        if image is None and self.loop and self._index > 0:
            due_t = self._due_t
            if self._video is not None:
                await self.close()
                await self.open()
            self._index, self._due_t = 0, due_t
            image = await self._image(0)
        if image is None:
            raise SourceLost(f"{self.path}: end of the replay after {self._index} frames")
        now = loop.time()
        period = self._period_s(self._index)
        if self._due_t is None or now - self._due_t > period:
            if self._due_t is not None:
                self.resyncs += 1
            self._due_t = now
        frame = Frame(image, min(self._due_t, now), self._index)
        self._due_t += period
        self._index += 1
        return frame

    async def close(self) -> None:
        if self._video is not None:
            self._video.release()
            self._video = None


def open_source(config: CameraConfig, camera: CameraModel,
                injected: CameraSource | None = None,
                zenoh: ZenohConfig | None = None) -> CameraSource:
    """The configured source (not opened yet); `injected` is the simulator's camera, `zenoh`
    the [zenoh] table whose credentials a Zenoh camera's session uses."""
    if config.source == "sim":
        if injected is None:
            raise ConfigError("camera.source = \"sim\" only works under `roboeye run --sim`")
        return injected
    if config.source == "realsense":
        from roboeye.daemon.source_realsense import RealSenseSource
        return RealSenseSource(config, camera)
    if config.source == "replay":
        assert config.path is not None
        return ReplaySource(config.path, camera, config.fps, config.loop)
    if config.source == "zenoh":
        from roboeye.daemon.source_zenoh import ZenohSource
        return ZenohSource(config, camera, zenoh)
    return V4L2Source(config, camera)
