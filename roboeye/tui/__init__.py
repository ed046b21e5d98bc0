"""The operator console: a Textual app that is a client of the daemon's API (docs/API.md).

It never runs the daemon in process: it talks to `roboeye run` over its Unix socket, so an
operator can close, restart or run several consoles while the arm keeps working.
"""
