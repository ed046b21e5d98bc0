"""A remote camera over Zenoh (docs/ZENOH.md "A remote camera"): its key expressions, the frame
message, its [camera] keys, and how a capture time on the camera's machine becomes one on the
daemon's clock.

`roboeye camera serve` (roboeye.daemon.camera_serve) publishes each frame on
`roboeye/camera/<name>/frame`: the JPEG as the payload, and an attachment (JSON) with the
frame's index, size and capture time on the server's wall clock; the liveliness token
`roboeye/camera/<name>/alive` is there while the server is up. A daemon whose `[camera]
source = "zenoh"` subscribes to both (roboeye.daemon.source_zenoh).

Clocks: two machines share no monotonic clock, but NTP (chrony, systemd-timesyncd) keeps
their wall clocks within a few milliseconds of each other on a LAN. The server sends the
capture time on its wall clock (its monotonic capture stamp plus its own wall - monotonic
offset, read as it sends); the daemon subtracts its own wall - monotonic offset, read as the
frame arrives. A frame then carries its capture time on the daemon's monotonic clock, so the
latency from capture to tracking includes the server's encoding and the network, and the
Kalman filter's time steps are the capture intervals, not the arrival jitter. What is left is
the two wall clocks' disagreement; a frame that would be stamped after its own arrival (the
server's clock ahead) is stamped at its arrival instead (and counted).
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING, Any

from roboeye.daemon.zenoh_config import CELL_NAME, ENDPOINT

if TYPE_CHECKING:
    from roboeye.daemon.config import _Section

#: The camera's name when none is given (`--name`, `camera.name`).
DEFAULT_NAME = "main"
#: A camera's name: one chunk of a key expression, as a cell's.
CAMERA_NAME = CELL_NAME
#: The [camera] keys of a Zenoh source (their CameraConfig fields).
ZENOH_CAMERA_KEYS = ("endpoint", "name", "lost_after_s")


def frame_key(name: str) -> str:
    return f"roboeye/camera/{name}/frame"


def alive_key(name: str) -> str:
    return f"roboeye/camera/{name}/alive"


@dataclass(frozen=True)
class FrameMeta:
    """The attachment of one frame: its index since the server's camera opened, its size, when
    it was captured and sent (Unix time on the server's wall clock, seconds)."""

    index: int
    width: int
    height: int
    t_capture_wall_s: float
    t_sent_wall_s: float

    def to_bytes(self) -> bytes:
        return json.dumps(asdict(self)).encode()

    @classmethod
    def parse(cls, data: bytes) -> FrameMeta | None:
        """The attachment's fields, or None when it is not one (another publisher's junk on
        the key must not stop the camera); keys it does not know are left for later
        versions."""
        try:
            fields = json.loads(data)
        except (ValueError, UnicodeDecodeError):
            return None
        if not isinstance(fields, dict) or not set(cls.__dataclass_fields__) <= set(fields):
            return None
        ints = [fields[k] for k in ("index", "width", "height")]
        times = [fields[k] for k in ("t_capture_wall_s", "t_sent_wall_s")]
        if not all(isinstance(v, int) and not isinstance(v, bool) and v >= 0 for v in ints):
            return None
        if not all(isinstance(v, (int, float)) and not isinstance(v, bool)
                   and math.isfinite(v) for v in times):
            return None
        return cls(*ints, *(float(t) for t in times))


def daemon_time(t_capture_wall_s: float, wall_now_s: float, clock_now_s: float) -> float:
    """A capture time on the sender's wall clock as a time on the daemon's clock, through the
    daemon's own wall - clock offset now: its age on the daemon's clock is its age on the wall
    clocks (equal under NTP)."""
    return t_capture_wall_s - (wall_now_s - clock_now_s)


def parse_camera_zenoh(section: _Section) -> dict[str, Any]:
    """The Zenoh keys of [camera] as CameraConfig fields (defaults where absent)."""
    return {
        "endpoint": section.text("endpoint", "the camera server's Zenoh endpoint, e.g. "
                                 "\"tcp/192.168.1.20:7448\"", None, pattern=ENDPOINT),
        "name": section.text("name", "a camera name: 1-64 letters, digits, _ or -",
                             DEFAULT_NAME, pattern=CAMERA_NAME),
        "lost_after_s": section.number("lost_after_s", 2.0),
    }
