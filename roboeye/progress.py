"""Progress of long work (rendering, benchmarks, fuzzing): count, rate and time left.

On a terminal it is one bar redrawn in place on stderr (at most 10 times a second); when
stderr is piped or a log file it is a plain line at every tenth of the work, so logs stay
short and readable. stdout is left alone for the command's own output. `write` prints a line
of output without tearing the bar.

    for scene in progress(range(n), "roboeye render-scenes"):
        ...

`python -m roboeye.progress --total N --label L [--count-regex RE]` reads lines on stdin (a
tool's log, e.g. libFuzzer's "#1234 ..."), takes the count from the regex's first group and
draws the same bar; the lines themselves go to stdout only with --echo.
"""

from __future__ import annotations

import argparse
import re
import sys
import time
from collections.abc import Callable, Iterable, Iterator
from typing import IO, TypeVar

T = TypeVar("T")

BAR_WIDTH = 24
REDRAW_S = 0.1
PLAIN_STEPS = 10


def _duration(seconds: float) -> str:
    seconds = max(0, round(seconds))
    if seconds < 60:
        return f"{seconds} s"
    minutes, seconds = divmod(seconds, 60)
    if minutes < 60:
        return f"{minutes} min {seconds:02d} s"
    hours, minutes = divmod(minutes, 60)
    return f"{hours} h {minutes:02d} min"


def _rate(per_s: float) -> str:
    if per_s >= 100:
        return f"{per_s:.0f}/s"
    if per_s >= 1:
        return f"{per_s:.3g}/s"
    return f"{per_s * 60:.3g}/min"


class Progress:
    """The state of one piece of work of `total` steps, drawn on `stream`."""

    def __init__(self, total: int, label: str, stream: IO[str] | None = None,
                 clock: Callable[[], float] = time.monotonic,
                 terminal: bool | None = None, piped_lines: bool = True) -> None:
        self.total = max(0, int(total))
        self.label = label
        self.stream = stream if stream is not None else sys.stderr
        self.clock = clock
        self.terminal = self.stream.isatty() if terminal is None else terminal
        #: False: nothing at all when not on a terminal (a command whose stderr is its
        #: one-line error message when piped).
        self.piped_lines = piped_lines
        self.done = 0
        self._start = clock()
        self._drawn_at = -float("inf")
        self._plain_step = 0
        self._bar_shown = False

    def status(self) -> str:
        """'label 3/10 30% 1.5/s 5 s left' (what the bar and the plain lines say)."""
        elapsed = self.clock() - self._start
        rate = self.done / elapsed if elapsed > 0 else 0.0
        parts = [self.label, f"{self.done}/{self.total}" if self.total else f"{self.done}"]
        if self.total:
            parts.append(f"{100 * self.done / self.total:.0f}%")
        parts.append(_rate(rate))
        if self.total and self.done >= self.total:
            parts.append(f"in {_duration(elapsed)}")
        elif self.total and rate > 0:
            parts.append(f"{_duration((self.total - self.done) / rate)} left")
        return " ".join(parts)

    def update(self, done: int) -> None:
        """Set the count (steps done so far) and redraw if due."""
        self.done = min(int(done), self.total) if self.total else int(done)
        finished = bool(self.total) and self.done >= self.total
        if self.terminal:
            now = self.clock()
            if finished or now - self._drawn_at >= REDRAW_S:
                self._drawn_at = now
                self._draw_bar()
        elif self.total and self.piped_lines:
            step = PLAIN_STEPS * self.done // self.total
            if step > self._plain_step:
                self._plain_step = step
                self.stream.write(self.status() + "\n")
                self.stream.flush()

    def advance(self, steps: int = 1) -> None:
        self.update(self.done + steps)

    def write(self, line: str, stream: IO[str] | None = None) -> None:
        """Print a line of output (stdout by default) above the bar."""
        if self._bar_shown:
            self.stream.write("\r\033[K")
            self.stream.flush()
        out = stream if stream is not None else sys.stdout
        out.write(line + "\n")
        out.flush()
        if self._bar_shown:
            self._draw_bar()

    def close(self) -> None:
        """End the bar's line (the last drawing stays on screen)."""
        if self._bar_shown:
            self._draw_bar()
            self.stream.write("\n")
            self.stream.flush()
            self._bar_shown = False

    def _draw_bar(self) -> None:
        filled = BAR_WIDTH * self.done // self.total if self.total else 0
        bar = "#" * filled + "." * (BAR_WIDTH - filled)
        self.stream.write(f"\r\033[K[{bar}] {self.status()}")
        self.stream.flush()
        self._bar_shown = True

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()


def progress(items: Iterable[T], label: str, total: int | None = None,
             stream: IO[str] | None = None, piped_lines: bool = True) -> Iterator[T]:
    """Iterate over `items`, counting each one as a step done once the loop body is through."""
    if total is None:
        total = len(items)  # type: ignore[arg-type]
    with Progress(total, label, stream, piped_lines=piped_lines) as bar:
        for index, item in enumerate(items):
            yield item
            bar.update(index + 1)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m roboeye.progress",
                                     description="A progress bar over a tool's log lines.")
    parser.add_argument("--total", type=int, required=True, help="the count at the end")
    parser.add_argument("--label", default="progress", help="what is counted")
    parser.add_argument("--count-regex", default=r"#(\d+)",
                        help="regex whose first group is the count so far (default: #N)")
    parser.add_argument("--echo", action="store_true", help="copy the lines to stdout")
    args = parser.parse_args(argv)
    pattern = re.compile(args.count_regex)
    with Progress(args.total, args.label) as bar:
        for line in sys.stdin:
            if args.echo:
                bar.write(line.rstrip("\n"))
            match = pattern.search(line)
            if match:
                bar.update(max(bar.done, int(match.group(1))))
    return 0


if __name__ == "__main__":
    sys.exit(main())
