"""A remote camera over Zenoh on this machine (issue 23, docs/ZENOH.md "A remote camera").

`roboeye camera serve` (a subprocess) replays 1280x720 frames (tests/data's rendered sample,
resized) at --fps on a loopback endpoint; the daemon's own source (ZenohSource, decoding
included) reads them in this process for --seconds. Reported: frames per second read against
the rate served, the capture -> read latency (p50/p95, ms; the same clock on one machine), the
JPEG size, and the CPU of the server (utime + stime from /proc) and of the reader (this
process), in cores.

Usage: benchmarks/remote_camera.py [--seconds S] [--fps F] [--width W --height H]
(last line: JSON).
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import resource
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

PROJECT_DIR = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(PROJECT_DIR))


def free_endpoint() -> str:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{probe.getsockname()[1]}"


def cpu_s(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def own_cpu_s() -> float:
    usage = resource.getrusage(resource.RUSAGE_SELF)
    return usage.ru_utime + usage.ru_stime


async def read_for(endpoint: str, width: int, height: int, seconds: float) -> dict:
    from roboeye.camera_model import CameraModel
    from roboeye.daemon.config import CameraConfig
    from roboeye.daemon.source_zenoh import ZenohSource

    source = ZenohSource(CameraConfig("zenoh", width=width, height=height, endpoint=endpoint,
                                      name="bench"), CameraModel(width, height, np.eye(3)))
    await source.open()
    loop = asyncio.get_running_loop()
    try:
        await source.read()  # the first frame: the stream is up
        latencies, t0, cpu0 = [], loop.time(), own_cpu_s()
        while loop.time() - t0 < seconds:
            frame = await source.read()
            latencies.append(1000 * (loop.time() - frame.t_capture_s))
        elapsed = loop.time() - t0
        return {"fps_read": round(len(latencies) / elapsed, 2),
                "latency_ms_p50": round(statistics.median(latencies), 1),
                "latency_ms_p95": round(float(np.percentile(latencies, 95)), 1),
                "reader_cores": round((own_cpu_s() - cpu0) / elapsed, 3),
                "dropped": source.dropped}
    finally:
        await source.close()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=10.0)
    parser.add_argument("--fps", type=float, default=30.0)
    parser.add_argument("--width", type=int, default=1280)
    parser.add_argument("--height", type=int, default=720)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        frames = Path(tmp)
        sizes = []
        for i, file in enumerate(sorted((PROJECT_DIR / "tests/data/rendered-sample")
                                        .glob("*.jpg"))):
            image = cv2.resize(cv2.imread(str(file)), (args.width, args.height),
                               interpolation=cv2.INTER_AREA)
            cv2.imwrite(str(frames / f"{i:02d}.png"), image)
            sizes.append(len(cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, 90])[1]))
        endpoint = free_endpoint()
        env = {**os.environ, "PYTHONPATH": str(PROJECT_DIR)}
        server = subprocess.Popen(
            [sys.executable, "-m", "roboeye.cli", "camera", "serve", "--zenoh", endpoint,
             "--device", str(frames), "--loop", "--fps", str(args.fps), "--name", "bench"],
            stdout=subprocess.PIPE, text=True, env=env, cwd=PROJECT_DIR)
        try:
            assert server.stdout is not None
            print(server.stdout.readline().strip())
            cpu0, t0 = cpu_s(server.pid), time.monotonic()
            result = asyncio.run(read_for(endpoint, args.width, args.height, args.seconds))
            result["server_cores"] = round((cpu_s(server.pid) - cpu0) /
                                           (time.monotonic() - t0), 3)
        finally:
            server.terminate()
            server.wait(30)
    result = {"stream": f"{args.width}x{args.height}", "fps_served": args.fps,
              "jpeg_kib": round(statistics.mean(sizes) / 1024, 1), **result}
    for key, value in result.items():
        print(f"{key}: {value}")
    print(json.dumps(result))


if __name__ == "__main__":
    main()
