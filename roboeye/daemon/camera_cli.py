"""`roboeye camera serve`: a camera's frames on Zenoh for a daemon on another machine
(docs/ZENOH.md "A remote camera"; the server: roboeye.daemon.camera_serve)."""

from __future__ import annotations

import argparse
import asyncio
from pathlib import Path

from roboeye.validation.arguments import float_in, int_in


def _name(text: str) -> str:
    from roboeye.daemon.zenoh_camera import CAMERA_NAME

    if not CAMERA_NAME.fullmatch(text):
        raise argparse.ArgumentTypeError(f"{text!r}: expected a camera name: 1-64 letters, "
                                         "digits, _ or -")
    return text


def _ranged(key: str):
    """The argument type of the [camera] key `key`: the config's range (docs/CONFIG.md)."""
    from roboeye.daemon.config import RANGES

    r = RANGES[key]
    return int_in(int(r.minimum), int(r.maximum)) if r.integer else float_in(r.minimum,
                                                                             r.maximum)


def register(subparsers: argparse._SubParsersAction) -> None:
    from roboeye.daemon.cli import _endpoints
    from roboeye.daemon.zenoh_camera import DEFAULT_NAME

    camera = subparsers.add_parser("camera", help="a camera for a daemon on another machine")
    commands = camera.add_subparsers(dest="camera_command", metavar="COMMAND")
    commands.required = True
    serve = commands.add_parser(
        "serve", help="publish a camera's timestamped frames on Zenoh (docs/ZENOH.md; needs "
        "roboeye[zenoh])",
        description="Publish a camera's frames (JPEG, with their capture time) on Zenoh, key "
                    "roboeye/camera/NAME/frame, for a daemon whose [camera] source = \"zenoh\" "
                    "(docs/ZENOH.md \"A remote camera\"). Serves until stopped (Ctrl-C).")
    serve.add_argument("--zenoh", metavar="ENDPOINT", type=_endpoints, required=True,
                       help="where to listen (tcp/0.0.0.0:7448, tls/0.0.0.0:7448; "
                            "comma-separated for several): the daemon's camera.endpoint")
    serve.add_argument("--device", required=True,
                       help="a V4L2 camera (/dev/videoN, or its index N), or, without a "
                            "camera, a folder of images or a video file replayed at its pace")
    serve.add_argument("--name", type=_name, default=DEFAULT_NAME,
                       help=f"the camera's name, the daemon's camera.name (default "
                            f"{DEFAULT_NAME})")
    serve.add_argument("--width", type=_ranged("camera.width"), default=1280,
                       help="V4L2: frame width asked of the camera (default 1280)")
    serve.add_argument("--height", type=_ranged("camera.height"), default=720,
                       help="V4L2: frame height (default 720)")
    serve.add_argument("--fps", type=_ranged("camera.fps"), default=30.0,
                       help="V4L2: frames per second asked of the camera; a folder without "
                            "timestamps.json: its pace (default 30)")
    serve.add_argument("--jpeg-quality", type=int_in(1, 100), default=90, metavar="Q",
                       help="JPEG quality 1-100 (default 90)")
    serve.add_argument("--loop", action="store_true",
                       help="a folder or video: start again at the end (default: stop)")
    serve.add_argument("--delay-ms", type=float_in(0, 10000), default=0.0, metavar="MS",
                       help="hold each frame this long after its capture before sending it "
                            "(to check a receiver's latency figures; default 0)")
    serve.add_argument("--zenoh-auth", type=Path, metavar="FILE",
                       help="a TOML file whose [zenoh] table has the users_file this server "
                            "accepts, or its tls_root_ca, tls_cert, tls_key (mutual TLS)")
    serve.set_defaults(handler=_serve)


def _serve(args: argparse.Namespace) -> int:
    from roboeye.daemon.camera_serve import ServeOptions, serve
    from roboeye.daemon.zenoh_config import import_zenoh, load_zenoh_file

    import_zenoh()
    auth = load_zenoh_file(args.zenoh_auth) if args.zenoh_auth else None
    options = ServeOptions(
        endpoints=tuple(args.zenoh), device=args.device, name=args.name, width=args.width,
        height=args.height, fps=args.fps, jpeg_quality=args.jpeg_quality, loop=args.loop,
        delay_s=args.delay_ms / 1000.0, auth=auth)
    return asyncio.run(serve(options))
