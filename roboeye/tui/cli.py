"""`roboeye tui`: the operator console, a client of a running daemon (`roboeye run`) over its
socket, or of cells over Zenoh (docs/ZENOH.md)."""

from __future__ import annotations

import argparse

from roboeye.daemon.cli import _endpoints, _zenoh_auth
from roboeye.daemon.client import DEFAULT_SOCKET, SOCKET_ENV, socket_path
from roboeye.tui.graphics import CHOICES


def register(subparsers: argparse._SubParsersAction) -> None:
    tui = subparsers.add_parser(
        "tui", help="operator console for a running daemon (state, objects, profiles, tasks, jog)",
        description="The operator console. It talks to a running `roboeye run` over its socket; "
                    "start one first (`roboeye run --sim` prints its socket). With --zenoh it "
                    "talks to cells over Zenoh instead: --cell NAME opens that cell's panes, "
                    "and F7 lists every cell seen (without --cell the console starts there; "
                    "Enter opens the highlighted cell, ctrl+e stops the open one).")
    door = tui.add_mutually_exclusive_group()
    door.add_argument("--socket", default=None,
                      help=f"the daemon's API socket (default: ${SOCKET_ENV} or {DEFAULT_SOCKET})")
    door.add_argument("--zenoh", metavar="ENDPOINT", type=_endpoints,
                      help="instead of the socket: cells over Zenoh, reached at ENDPOINT "
                           "(tcp/HOST:PORT, tls/HOST:PORT; comma-separated for several; "
                           "docs/ZENOH.md; needs roboeye[zenoh])")
    tui.add_argument("--cell", help="--zenoh: the cell whose panes open first (default: the "
                                    "list of every cell seen)")
    _zenoh_auth(tui)
    tui.add_argument("--graphics", choices=CHOICES, default="auto",
                     help="how the Camera pane draws the frame: auto (Kitty graphics or Sixel "
                          "where the terminal answers their query, else half blocks; default), "
                          "or one of them")
    tui.set_defaults(handler=run_console)


def run_console(args: argparse.Namespace) -> int:
    from roboeye.daemon.cli import api_client
    from roboeye.tui.app import ConsoleApp
    from roboeye.tui.client import ConsoleLink
    from roboeye.tui.graphics import detect

    if args.zenoh is None:
        api_client(args)  # --cell without --zenoh: one line
        link, fleet = ConsoleLink.socket(socket_path(args.socket)), None
    else:
        link, fleet = _zenoh_console(args)
    graphics = detect(args.graphics)  # before the app: the terminal answers on stdin
    ConsoleApp(link, graphics=graphics, fleet=fleet).run()
    return 0


def _zenoh_console(args: argparse.Namespace):
    """The first cell's link (None: the cell list first) and the fleet; the extra missing, a
    bad --cell or credentials file: one line now, before the console starts."""
    from roboeye.daemon.cli import _fleet_session, api_client
    from roboeye.daemon.zenoh_config import import_zenoh, load_zenoh_file
    from roboeye.tui.fleet_feed import ZenohFleet

    import_zenoh()
    if args.zenoh_auth is not None:
        load_zenoh_file(args.zenoh_auth)

    def client_of(cell: str):
        return api_client(argparse.Namespace(**{**vars(args), "cell": cell}))

    if args.cell is not None:
        client_of(args.cell)
    fleet = ZenohFleet(args.zenoh, client_of, lambda: _fleet_session(args))
    return (None if args.cell is None else fleet.link(args.cell)), fleet
