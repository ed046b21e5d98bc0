"""The `roboeye` command: a thin dispatcher over each package's subcommands.

Every package that offers commands has a `cli` module with `register(subparsers)`, which adds
its parsers and sets `handler` (a function taking the parsed namespace and returning an exit
status). Heavy imports (OpenCV, SciPy) stay inside the handlers so `roboeye --help` is quick.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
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
    "roboeye.sim.emulator_cli",
    "roboeye.sim.render_cli",
    "roboeye.control.cli",
    "roboeye.daemon.cli",
    "roboeye.tui.cli",
)

EXIT_USAGE = 2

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


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(args.handler(args) or 0)
    except UserError as error:
        print(f"roboeye {args.command}: {error}", file=sys.stderr)
        return EXIT_USAGE
    except BrokenPipeError:
        # The reader has gone (`roboeye detect ... | head`): stop quietly, as the Python docs
        # advise, with stdout pointed at /dev/null so the interpreter's final flush is silent.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 1


if __name__ == "__main__":
    sys.exit(main())
