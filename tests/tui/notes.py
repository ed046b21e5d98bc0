"""What the console told the operator, for the Pilot tests."""

from __future__ import annotations


def notes_of(app) -> list[str]:
    """Every notification the app shows from now on (the tests run them hidden)."""
    shown: list[str] = []
    notify = app.notify

    def record(message: str, *args, **kwargs) -> None:
        shown.append(str(message))
        notify(message, *args, **kwargs)

    app.notify = record
    return shown
