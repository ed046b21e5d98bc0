"""The daemon's event bus: fsm, detections, task, fault and e-stop events to every API
subscriber.

Each subscriber has a bounded queue; a subscriber that lags loses its oldest events (and is
told how many in the next event's `dropped`), so a slow client never stalls the daemon.
"""

from __future__ import annotations

import asyncio
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

KINDS = ("fsm", "detections", "task", "fault", "estop")


@dataclass(eq=False)  # identity: kept in a set
class EventSubscriber:
    kinds: frozenset[str]
    queue: asyncio.Queue[dict[str, Any]] = field(default_factory=lambda: asyncio.Queue(512))
    dropped: int = 0

    def offer(self, event: dict[str, Any]) -> None:
        if event["event"] not in self.kinds:
            return
        if self.queue.full():
            self.queue.get_nowait()
            self.dropped += 1
        if self.dropped:
            event = {**event, "dropped": self.dropped}
        self.queue.put_nowait(event)


class EventBus:
    def __init__(self) -> None:
        self._subscribers: set[EventSubscriber] = set()
        self.recent: list[dict[str, Any]] = []  # the last few, for status and tests

    def subscribe(self, kinds: Iterable[str] | None = None) -> EventSubscriber:
        subscriber = EventSubscriber(frozenset(kinds or KINDS))
        self._subscribers.add(subscriber)
        return subscriber

    def unsubscribe(self, subscriber: EventSubscriber) -> None:
        self._subscribers.discard(subscriber)

    def publish(self, kind: str, data: dict[str, Any]) -> None:
        event = {"event": kind, "t_s": round(asyncio.get_running_loop().time(), 4), "data": data}
        if kind != "detections":
            self.recent = [*self.recent[-49:], event]
        for subscriber in list(self._subscribers):
            subscriber.offer(event)
