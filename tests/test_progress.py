"""roboeye.progress: a redrawn bar on a terminal, ten plain lines when piped, a log reader."""

from __future__ import annotations

import io
import subprocess
import sys

from roboeye.progress import Progress, progress


class _Clock:
    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


def test_terminal_bar_shows_count_rate_and_time_left() -> None:
    stream, clock = io.StringIO(), _Clock()
    with Progress(40, "render", stream, clock, terminal=True) as bar:
        for _ in range(10):
            clock.now += 0.5  # 2 steps per second
            bar.advance()
        shown = stream.getvalue().split("\r\033[K")[-1]
        assert "[######" in shown and "render 10/40 25% 2/s 15 s left" in shown
        out = io.StringIO()
        bar.write("scene_0009.jpg: 8 markers", out)
        assert out.getvalue() == "scene_0009.jpg: 8 markers\n"
        # The bar was cleared before the line and drawn again after it.
        assert stream.getvalue().endswith("render 10/40 25% 2/s 15 s left")
        for _ in range(30):
            clock.now += 0.5
            bar.advance()
    assert stream.getvalue().endswith("render 40/40 100% 2/s in 20 s\n")


def test_redraws_at_most_ten_times_a_second() -> None:
    stream, clock = io.StringIO(), _Clock()
    bar = Progress(1000, "fuzz", stream, clock, terminal=True)
    for _ in range(999):
        clock.now += 0.001
        bar.advance()
    assert 9 <= stream.getvalue().count("\r") <= 11


def test_piped_output_is_ten_plain_lines() -> None:
    stream, clock = io.StringIO(), _Clock()
    for _ in progress(range(37), "bench", stream=stream):
        clock.now += 1.0
    lines = stream.getvalue().splitlines()
    assert len(lines) == 10 and "\r" not in stream.getvalue()
    assert lines[0].startswith("bench 4/37 11%") and lines[-1].startswith("bench 37/37 100%")


def test_long_durations_read_in_minutes_and_hours() -> None:
    stream, clock = io.StringIO(), _Clock()
    bar = Progress(10_000, "fuzz", stream, clock, terminal=False)
    clock.now += 60.0
    bar.update(10)  # 1 run in 6 s: 9990 runs left = 16.65 hours
    assert bar.status() == "fuzz 10/10000 0% 10/min 16 h 39 min left"
    bar.update(5000)
    assert bar.status().endswith("1 min 00 s left")


def test_log_reader_counts_libfuzzer_lines() -> None:
    log = "INFO: Seed: 1\n#2\tINITED cov: 10\n#512\tpulse cov: 40\n#1000\tDONE cov: 41\n"
    run = subprocess.run([sys.executable, "-m", "roboeye.progress", "--total", "1000",
                          "--label", "fuzz-run", "--echo"], input=log, capture_output=True,
                         text=True, timeout=60)
    assert run.returncode == 0 and run.stdout == log
    lines = run.stderr.splitlines()
    assert len(lines) == 2  # a line per tenth passed: at #512 and at #1000
    assert lines[0].startswith("fuzz-run 512/1000 51% ") and lines[0].endswith(" left")
    assert lines[1].startswith("fuzz-run 1000/1000 100% ") and "e+" not in lines[1]


def test_a_bar_for_terminals_only_prints_nothing_when_piped() -> None:
    stream = io.StringIO()
    assert list(progress(range(5), "views", stream=stream, piped_lines=False)) == list(range(5))
    assert stream.getvalue() == ""
    bar = Progress(5, "views", stream, terminal=True, piped_lines=False)
    bar.update(5)
    assert "views 5/5 100%" in stream.getvalue()
