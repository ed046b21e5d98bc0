"""`roboeye tui`: the operator console, a client of a running daemon (`roboeye run`)."""

from __future__ import annotations

import argparse

from roboeye.daemon.client import DEFAULT_SOCKET, SOCKET_ENV, socket_path


def register(subparsers: argparse._SubParsersAction) -> None:
    tui = subparsers.add_parser(
        "tui", help="operator console for a running daemon (state, objects, profiles, tasks, jog)",
        description="The operator console. It talks to a running `roboeye run` over its socket; "
                    "start one first (`roboeye run --sim` prints its socket).")
    tui.add_argument("--socket", default=None,
                     help=f"the daemon's API socket (default: ${SOCKET_ENV} or {DEFAULT_SOCKET})")
    tui.set_defaults(handler=run_console)


def run_console(args: argparse.Namespace) -> int:
    from roboeye.tui.app import ConsoleApp

    ConsoleApp(socket_path(args.socket)).run()
    return 0
