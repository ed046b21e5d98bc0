"""A remote camera's parts, without another process: the [camera] keys of a Zenoh source (each
refusal one line naming its key), the frame message, the mapping of a capture time to the
daemon's clock, the devices `camera serve` takes, its session settings, and the daemon's
ZenohSource against a real Zenoh publisher of this process on a loopback endpoint (the newest
frame wins, capture times mapped, junk, stale and future frames, a wrong size, the server
gone, silence, a users file that lets in only the daemon's credentials)."""

from __future__ import annotations

import asyncio
import json
import math
import os
import socket
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from roboeye.daemon.camera_serve import ServeOptions, open_device, server_settings
from roboeye.daemon.config import CameraConfig, ConfigError, check_config, load_config
from roboeye.daemon.sources import ReplaySource, V4L2Source, open_source
from roboeye.daemon.zenoh_camera import FrameMeta, alive_key, daemon_time, frame_key
from roboeye.daemon.zenoh_config import INSTALL_HINT, ZenohConfig
from roboeye.errors import SourceLost, UserError

from ..daemon.conftest import v4l2_setup_config
from .ports import free_endpoint

ZENOH_CAMERA = '[camera]\nsource = "zenoh"\nendpoint = "tcp/127.0.0.1:7448"\nname = "pi-cam"\n'


@pytest.fixture(scope="module")
def v4l2_config(tmp_path_factory) -> Path:
    """A simulated setup's config with a V4L2 camera of the calibrated 960x540."""
    return v4l2_setup_config(tmp_path_factory.mktemp("setup"))


def with_camera(v4l2_config: Path, tmp_path: Path, camera: str, zenoh: str = "") -> Path:
    text = v4l2_config.read_text()
    start = text.index("[camera]\n")
    end = text.index("[", start + 1)
    file = tmp_path / "config.toml"
    file.write_text(text[:start] + camera + text[end:] + zenoh)
    return file


def test_a_zenoh_camera_config_is_read_and_opens_a_zenoh_source(v4l2_config, tmp_path) -> None:
    (tmp_path / "me.pw").write_text("secret\n")
    config = load_config(with_camera(
        v4l2_config, tmp_path, ZENOH_CAMERA + "width = 960\nheight = 540\nlost_after_s = 0.5\n",
        '[zenoh]\nuser = "laptop"\npassword_file = "me.pw"\n'))
    camera = config.camera
    assert (camera.source, camera.endpoint, camera.name, camera.lost_after_s) == (
        "zenoh", "tcp/127.0.0.1:7448", "pi-cam", 0.5)
    checked = check_config(config)
    source = open_source(camera, checked.calibration.camera, zenoh=config.zenoh)
    from roboeye.daemon.source_zenoh import ZenohSource

    assert isinstance(source, ZenohSource)
    assert source.credentials is not None and source.credentials.user == "laptop"


@pytest.mark.parametrize(("camera", "key", "why"), [
    ('[camera]\nsource = "zenoh"\nwidth = 960\nheight = 540\n', "camera.endpoint",
     "is missing"),
    (ZENOH_CAMERA.replace("tcp/127.0.0.1:7448", "http://pi:80") + "width = 960\n",
     "camera.endpoint", "'http://pi:80'"),
    (ZENOH_CAMERA.replace("pi-cam", "pi/cam") + "width = 960\n", "camera.name", "'pi/cam'"),
    (ZENOH_CAMERA.replace("pi-cam", "") + "width = 960\n", "camera.name", "camera name"),
    (ZENOH_CAMERA + "lost_after_s = 0\n", "camera.lost_after_s", "0.1..600"),
    (ZENOH_CAMERA + "lost_after_s = true\n", "camera.lost_after_s", "a number"),
    (ZENOH_CAMERA + "width = 1280\nheight = 720\n", "camera.width",
     "expected the calibrated 960x540"),
])
def test_a_bad_zenoh_camera_key_is_one_line_naming_it(v4l2_config, tmp_path, camera, key,
                                                      why) -> None:
    with pytest.raises(ConfigError) as error:
        check_config(load_config(with_camera(v4l2_config, tmp_path, camera)))
    message = str(error.value)
    assert f"'{key}'" in message and why in message and "\n" not in message, message


def test_a_zenoh_camera_without_the_extra_says_how_to_install_it(v4l2_config, tmp_path,
                                                                 monkeypatch) -> None:
    config = load_config(with_camera(v4l2_config, tmp_path,
                                     ZENOH_CAMERA + "width = 960\nheight = 540\n"))
    monkeypatch.setitem(sys.modules, "zenoh", None)  # `import zenoh` fails as if not installed
    with pytest.raises(ConfigError) as error:
        check_config(config)
    assert str(error.value) == (f"{config.path}: key 'camera.source' = 'zenoh': "
                                f"{INSTALL_HINT}")


def test_camera_serve_without_the_extra_is_one_line_and_exit_2(monkeypatch, capsys) -> None:
    from roboeye.cli import main

    monkeypatch.setitem(sys.modules, "zenoh", None)
    assert main(["camera", "serve", "--zenoh", "tcp/127.0.0.1:7448", "--device", "0"]) == 2
    assert capsys.readouterr().err.splitlines() == [
        f"roboeye camera serve: --zenoh {INSTALL_HINT}"]


# ------------------------------------------------------------------ the message and the clocks
METAS = st.builds(FrameMeta, st.integers(0, 2 ** 53), st.integers(0, 7680),
                  st.integers(0, 4320), st.floats(0, 4e9), st.floats(0, 4e9))


@given(METAS)
def test_a_frames_attachment_reads_back_as_written(meta: FrameMeta) -> None:
    assert FrameMeta.parse(meta.to_bytes()) == meta


GOOD = {"index": 3, "width": 640, "height": 480, "t_capture_wall_s": 1.7e9,
        "t_sent_wall_s": 1.7e9}


@pytest.mark.parametrize("junk", [
    b"", b"\xff\xfe", b"[]", b"null", b'{"index": 3}',
    json.dumps({**GOOD, "index": -1}).encode(), json.dumps({**GOOD, "index": True}).encode(),
    json.dumps({**GOOD, "width": 1.5}).encode(),
    json.dumps({**GOOD, "t_capture_wall_s": "now"}).encode(),
    json.dumps({**GOOD, "t_capture_wall_s": math.nan}).encode(),
    b'{"index": 3, "width": 640, "height": 480, "t_capture_wall_s": 1e999, '
    b'"t_sent_wall_s": 0}',
])
def test_an_attachment_that_is_not_a_frames_is_none(junk: bytes) -> None:
    assert FrameMeta.parse(junk) is None


def test_an_attachment_with_more_keys_than_known_is_read() -> None:
    assert FrameMeta.parse(json.dumps({**GOOD, "exposure_us": 8000}).encode()) == \
        FrameMeta(**GOOD)


@given(st.floats(1e9, 2e9), st.floats(-10, 10), st.floats(0, 1e6))
def test_a_capture_time_keeps_its_age_on_the_daemons_clock(wall_now, age, clock_now) -> None:
    """The daemon's clock and the wall clock run at one rate (NTP slews, never jumps, in
    normal running): a frame captured `age` seconds ago on the wall clock was captured `age`
    seconds ago on the daemon's clock too, whatever the offset between the two clocks."""
    t = daemon_time(wall_now - age, wall_now, clock_now)
    assert math.isclose(clock_now - t, age, abs_tol=1e-6)


# ------------------------------------------------------------------ camera serve's parts
def test_camera_serve_opens_a_v4l2_device_a_folder_or_a_video_and_refuses_the_rest(
        tmp_path) -> None:
    def device(name: str):
        return open_device(ServeOptions(("tcp/127.0.0.1:7448",), name))

    assert isinstance(device("0"), V4L2Source)
    assert isinstance(device("/dev/null"), V4L2Source)  # a character device: V4L2's to judge
    assert isinstance(device(str(tmp_path)), ReplaySource)
    (tmp_path / "clip.mp4").write_bytes(b"")
    assert isinstance(device(str(tmp_path / "clip.mp4")), ReplaySource)
    os.mkfifo(tmp_path / "fifo")
    sock = socket.socket(socket.AF_UNIX)
    sock.bind(str(tmp_path / "sock"))
    for bad, why in ((tmp_path / "fifo", "not a device, folder or file"),
                     (tmp_path / "sock", "not a device, folder or file"),
                     (tmp_path / "missing", "No such file or directory"),
                     (tmp_path / "clip.mp4" / "x", "Not a directory"), ("1234", "No such")):
        with pytest.raises(UserError) as error:
            device(str(bad))
        assert why in str(error.value) and "\n" not in str(error.value), error.value
    sock.close()


def test_camera_serve_listens_only_where_told_and_takes_only_what_an_acceptor_uses(
        tmp_path) -> None:
    (tmp_path / "users.txt").write_text("laptop:pw\n")
    (tmp_path / "me.pw").write_text("secret\n")
    auth = ZenohConfig(user="pi", password_file=tmp_path / "me.pw",
                       users_file=tmp_path / "users.txt", liveliness_timeout_s=3.0)
    settings = server_settings(ServeOptions(("tcp/0.0.0.0:7448",), "0", auth=auth))
    assert settings["mode"] == "peer"
    assert settings["listen/endpoints"] == ["tcp/0.0.0.0:7448"]
    assert settings["connect/endpoints"] == []
    assert not settings["scouting/multicast/enabled"] and not settings["scouting/gossip/enabled"]
    assert settings["transport/auth/usrpwd/dictionary_file"] == str(tmp_path / "users.txt")
    # a user of its own would make the listening session refuse every connection
    assert "transport/auth/usrpwd/user" not in settings
    assert settings["transport/link/tx/lease"] == 3000


# ------------------------------------------------------------------ the daemon's source
@pytest.fixture
def endpoint() -> str:
    pytest.importorskip("zenoh")
    return free_endpoint()


class Publisher:
    """A camera server's session stand-in: puts what a test asks for, token included."""

    def __init__(self, endpoint: str, name: str = "cam", auth: ZenohConfig | None = None) -> None:
        from roboeye.daemon.zenoh_config import open_session

        self.session = open_session(server_settings(ServeOptions((endpoint,), "0", auth=auth)))
        self.name = name
        self.token = self.session.liveliness().declare_token(alive_key(name))

    def put(self, image: np.ndarray | None, t_wall: float, attachment: bytes | None = None,
            index: int = 0) -> None:
        import cv2

        jpeg = cv2.imencode(".jpg", image)[1].tobytes() if image is not None else b"junk"
        h, w = (image.shape[:2] if image is not None else (0, 0))
        meta = FrameMeta(index, w, h, t_wall, time.time())
        self.session.put(frame_key(self.name), jpeg,
                         attachment=meta.to_bytes() if attachment is None else attachment)

    def close(self) -> None:
        self.session.close()


def _source(endpoint: str, lost_after_s: float = 2.0, credentials: ZenohConfig | None = None):
    from roboeye.camera_model import CameraModel
    from roboeye.daemon.source_zenoh import ZenohSource

    config = CameraConfig("zenoh", width=64, height=48, endpoint=endpoint, name="cam",
                          lost_after_s=lost_after_s)
    return ZenohSource(config, CameraModel(64, 48, np.eye(3)), credentials)


IMAGE = np.full((48, 64, 3), 120, np.uint8)


def test_the_zenoh_source_stamps_frames_at_their_capture_and_skips_what_is_not_one(
        endpoint) -> None:
    publisher = Publisher(endpoint)

    async def scenario() -> None:
        loop = asyncio.get_running_loop()
        source = _source(endpoint)
        await source.open()
        try:
            await asyncio.sleep(0.3)  # the subscription reaches the publisher
            t_wall = time.time() - 0.25  # captured 250 ms ago, on the sender's wall clock
            expected = t_wall - (time.time() - loop.time())
            publisher.put(IMAGE, t_wall)
            frame = await asyncio.wait_for(source.read(), 5)
            assert abs(frame.t_capture_s - expected) < 1e-3  # not its arrival, 250 ms later
            assert frame.t_device_s == t_wall and frame.image_bgr.shape == (48, 64, 3)
            assert np.abs(frame.image_bgr.astype(int) - 120).max() <= 2

            reading = asyncio.create_task(source.read())
            publisher.put(IMAGE, t_wall, attachment=b"not json")  # junk: skipped
            publisher.put(None, time.time())  # not a JPEG: skipped
            await asyncio.sleep(0.2)
            publisher.put(IMAGE, t_wall - 1.0)  # older than the last: skipped
            await asyncio.sleep(0.2)
            publisher.put(IMAGE, time.time() + 5.0)  # the sender's clock 5 s ahead
            frame = await asyncio.wait_for(reading, 5)
            assert frame.index == 1 and frame.t_capture_s <= loop.time()
            assert (source.junk, source.stale, source.clock_ahead) == (2, 1, 1)

            publisher.put(np.zeros((24, 32, 3), np.uint8), time.time() + 6.0)
            with pytest.raises(SourceLost, match="frames of 32x24, expected the calibrated "
                                                 "64x48"):
                await asyncio.wait_for(source.read(), 5)
        finally:
            await source.close()

    try:
        asyncio.run(scenario())
    finally:
        publisher.close()


def test_the_zenoh_source_is_lost_when_the_server_goes_is_silent_or_is_not_there(
        endpoint) -> None:
    async def scenario() -> None:
        loop = asyncio.get_running_loop()
        with pytest.raises(SourceLost, match=r"camera 'cam' \(zenoh tcp/127\.0\.0\.1:\d+\): "):
            await _source(endpoint).open()  # nobody listens there
        publisher = Publisher(endpoint)
        source = _source(endpoint, lost_after_s=0.4)
        try:
            await source.open()
            start = loop.time()
            with pytest.raises(SourceLost, match=r"no frame for 0\.4 s"):
                await source.read()
            assert 0.35 < loop.time() - start < 2.0
            publisher.token.undeclare()  # the server stops (its token goes with it)
            start = loop.time()
            with pytest.raises(SourceLost, match="the camera server is gone"):
                await source.read()
            assert loop.time() - start < 0.4  # at once, not after lost_after_s
        finally:
            await source.close()
            publisher.close()

    asyncio.run(scenario())


def test_a_camera_behind_a_users_file_serves_only_a_daemon_with_its_credentials(
        endpoint, tmp_path) -> None:
    (tmp_path / "users.txt").write_text("laptop:pw-1\n")
    (tmp_path / "laptop.pw").write_text("pw-1\n")
    (tmp_path / "wrong.pw").write_text("pw-2\n")
    publisher = Publisher(endpoint, auth=ZenohConfig(users_file=tmp_path / "users.txt"))

    async def scenario() -> None:
        for credentials in (None, ZenohConfig(user="laptop",
                                              password_file=tmp_path / "wrong.pw")):
            with pytest.raises(SourceLost, match="camera 'cam'"):
                await _source(endpoint, credentials=credentials).open()
        source = _source(endpoint, credentials=ZenohConfig(
            user="laptop", password_file=tmp_path / "laptop.pw"))
        await source.open()
        try:
            await asyncio.sleep(0.3)
            publisher.put(IMAGE, time.time())
            frame = await asyncio.wait_for(source.read(), 5)
            assert frame.image_bgr.shape == (48, 64, 3)
        finally:
            await source.close()

    try:
        asyncio.run(scenario())
    finally:
        publisher.close()
