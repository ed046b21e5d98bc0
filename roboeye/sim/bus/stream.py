"""Splitting a serial byte stream into packets, for the bus emulators: find the header,
skip what cannot start a packet, wait for the rest of a split one. The protocols differ
only in their header, how a packet's length is read and what a packet is."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Generic, TypeVar

P = TypeVar("P")


class StreamReader(Generic[P]):
    #: the bytes every packet starts with (searched for)
    HEADER = b""

    def __init__(self) -> None:
        self._buf = bytearray()

    def clear(self) -> None:
        self._buf.clear()

    def _length(self, buf: bytearray) -> int | None:
        """The whole packet's length from its first bytes (the header at 0); None: more
        bytes are needed to tell; 0: these bytes cannot start a packet."""
        raise NotImplementedError

    def _packet(self, frame: bytes) -> P:
        raise NotImplementedError

    def feed(self, data: bytes) -> Iterator[P]:
        self._buf += data
        while True:
            start = self._buf.find(self.HEADER)
            if start < 0:  # keep what may be the start of a split header
                del self._buf[: max(0, len(self._buf) - (len(self.HEADER) - 1))]
                return
            del self._buf[:start]
            total = self._length(self._buf)
            if total is None:
                return
            if total == 0:
                del self._buf[0]
                continue
            if len(self._buf) < total:
                return
            frame = bytes(self._buf[:total])
            del self._buf[:total]
            yield self._packet(frame)
