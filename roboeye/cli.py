"""The `roboeye` command: a thin dispatcher over each package's subcommands.

Every package that offers commands has a `cli` module with `register(subparsers)`, which adds
its parsers and sets `handler` (a function taking the parsed namespace and returning an exit
status). Heavy imports (OpenCV, SciPy) stay inside the handlers so `roboeye --help` is quick.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import os
import signal
import sys
import threading
from collections.abc import Sequence

from roboeye import __version__
from roboeye.errors import UserError

#: Modules with a `register(subparsers)` function, in the order their commands are listed.
COMMAND_MODULES: tuple[str, ...] = (
    "roboeye.calibration.cli",
    "roboeye.kinematics.cli",
    "roboeye.demo",
    "roboeye.tracking.cli",
    "roboeye.vision.blocks_cli",
    "roboeye.vision.cli",
    "roboeye.sim.firmware.cli",
    "roboeye.sim.bus.cli",
    "roboeye.sim.world.render_cli",
    "roboeye.control.cli",
    "roboeye.daemon.cli",
    "roboeye.daemon.realsense_cli",
    "roboeye.daemon.camera_cli",
    "roboeye.tui.cli",
)

EXIT_USAGE = 2
EXIT_SIGINT = 130

DESCRIPTION = (
    "Hand-eye coordination for low-cost robot arms (Braccio, Visarm, RX200): a webcam, "
    "ArUco/AprilTag markers or colour blocks, calibration, kinematics, and the firmware link."
)


class _Parser(argparse.ArgumentParser):
    """argparse with a one-line error and exit status 2, like every other roboeye error."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(EXIT_USAGE, f"roboeye: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="roboeye", description=DESCRIPTION,
        epilog="Start with `roboeye demo` (simulated, no hardware); `roboeye COMMAND --help` "
               "for each command. README.md walks through calibration, detection and control.",
    )
    parser.add_argument("--version", action="version", version=f"roboeye {__version__}")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    subparsers.required = True
    for module_name in COMMAND_MODULES:
        importlib.import_module(module_name).register(subparsers)
    _describe(parser)
    return parser


def _describe(parser: argparse.ArgumentParser) -> None:
    """Give every subcommand without a description its one-line help as one, so that
    `roboeye X --help` says what X does, not only its usage."""
    for action in parser._actions:
        if not isinstance(action, argparse._SubParsersAction):
            continue
        helps = {choice.dest: choice.help for choice in action._choices_actions}
        for name, sub in action.choices.items():
            text = helps.get(name)
            if not sub.description and text:
                sub.description = f"{text[0].upper()}{text[1:]}."
            _describe(sub)


class Terminated(BaseException):
    """SIGTERM (or SIGHUP) during a command: unwinds like Ctrl-C, so outputs stay whole."""

    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


def _terminate(signum: int, _frame: object) -> None:
    raise Terminated(signum)


def _silence_stdout() -> None:
    """Point stdout at /dev/null so the interpreter's final flush of what could not be
    written (a closed pipe, a full disk) stays silent."""
    with contextlib.suppress(OSError, ValueError):  # not a file: captured in tests
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())


def _stdout_closed() -> bool:
    """Whether the command was started with stdout closed (`>&-`): Python then has no
    sys.stdout, and the first file the command opens would take descriptor 1 and receive
    what it prints."""
    if sys.stdout is None:
        return True
    try:
        fd = sys.stdout.fileno()
    except (OSError, ValueError):  # not a file: captured in tests
        return False
    try:
        os.fstat(fd)
    except OSError:
        return True
    return False


def _run(args: argparse.Namespace) -> int:
    status = int(args.handler(args) or 0)
    sys.stdout.flush()  # a full disk on stdout fails here, inside the error handling
    return status


def main(argv: Sequence[str] | None = None) -> int:
    if _stdout_closed():
        print("roboeye: stdout is closed (>&-): nowhere to write the output; redirect it "
              "(>/dev/null to discard it)", file=sys.stderr)
        return EXIT_USAGE
    try:
        args = build_parser().parse_args(argv)
    except SystemExit as stop:  # --help, or argparse's one-line usage error (status 2)
        return stop.code if isinstance(stop.code, int) else EXIT_USAGE
    except KeyboardInterrupt:  # while the command modules load
        print("roboeye: interrupted (SIGINT)", file=sys.stderr)
        return EXIT_SIGINT
    subcommand = getattr(args, f"{args.command}_command", None)  # calibrate intrinsics...
    where = " ".join(filter(None, ("roboeye", args.command, subcommand)))
    in_main_thread = threading.current_thread() is threading.main_thread()
    previous = {}
    if in_main_thread:
        for signum in (signal.SIGTERM, signal.SIGHUP):
            previous[signum] = signal.signal(signum, _terminate)
    try:
        return _run(args)
    except UserError as error:
        print(f"{where}: {error}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print(f"{where}: interrupted (SIGINT)", file=sys.stderr)
        return EXIT_SIGINT
    except Terminated as stop:
        print(f"{where}: interrupted ({stop})", file=sys.stderr)
        return 128 + stop.signum
    except BrokenPipeError:
        # The reader has gone (`roboeye detect ... | head`): stop quietly, as the Python docs
        # advise.
        _silence_stdout()
        return 1
    except OSError as error:
        # A path the command did not check itself (an unreadable input, a full disk on
        # stdout): one line naming it, as for every other bad input.
        name = error.filename if error.filename is not None else "stdout"
        print(f"{where}: {name}: {error.strerror or error}", file=sys.stderr)
        if error.filename is None:
            _silence_stdout()
        return EXIT_USAGE
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)


if __name__ == "__main__":
    sys.exit(main())
