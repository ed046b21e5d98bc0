"""The common shape of the compatibility emulators: one script task per boot that reads the
host's input from a queue; a reset cancels it and boots again with the input lost."""

from __future__ import annotations

import abc
import asyncio
from collections.abc import Callable
from typing import Generic, TypeVar

Item = TypeVar("Item")


class ScriptedEmulator(abc.ABC, Generic[Item]):
    def __init__(self, send: Callable[[bytes], None]) -> None:
        self._send = send
        self._queue: asyncio.Queue[Item] = asyncio.Queue()
        self._task: asyncio.Task[None] | None = None

    @abc.abstractmethod
    async def _run(self) -> None:
        """The firmware from boot on."""

    def reset(self) -> None:
        """A reboot: the script starts over and input not yet read is lost."""
        self.close()
        self._queue = asyncio.Queue()
        self._task = asyncio.get_running_loop().create_task(self._run())

    def close(self) -> None:
        if self._task is not None:
            self._task.cancel()
            self._task = None
