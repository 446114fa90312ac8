"""Topics between modules: the latest message per topic, counts, and listeners that see every message.

Like PX4's uORB: a publisher never knows who reads; a logger is just one more listener.
"""

from __future__ import annotations

from collections import Counter
from typing import Any, Callable

Listener = Callable[[str, Any], None]


class Bus:
    def __init__(self) -> None:
        self._latest: dict[str, Any] = {}
        self._seq: Counter[str] = Counter()
        self._listeners: list[Listener] = []

    def subscribe(self, listener: Listener) -> None:
        """Call ``listener(topic, msg)`` for every message published from now on."""
        self._listeners.append(listener)

    def publish(self, topic: str, msg: Any) -> None:
        self._latest[topic] = msg
        self._seq[topic] += 1
        for listener in self._listeners:
            listener(topic, msg)

    def latest(self, topic: str, default: Any = None) -> Any:
        return self._latest.get(topic, default)

    def seq(self, topic: str) -> int:
        """How many messages were published on ``topic`` (lets a reader tell a new message from an old one)."""
        return self._seq[topic]

    @property
    def counts(self) -> dict[str, int]:
        return dict(self._seq)
