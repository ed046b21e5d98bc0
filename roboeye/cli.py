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


class _Parser(argparse.ArgumentParser):
    """argparse with a one-line error and exit status 2, like every other roboeye error."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(EXIT_USAGE, f"roboeye: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="roboeye", description=__doc__.splitlines()[0])
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    subparsers.required = True
    for module_name in COMMAND_MODULES:
        importlib.import_module(module_name).register(subparsers)
    return parser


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
