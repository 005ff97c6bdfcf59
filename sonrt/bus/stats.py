"""How long a shared service's requests waited for a worker, per request key."""

from __future__ import annotations

import collections
import threading


class QueueStats:
    """Per request key (without its cell): how many came and how long each waited for its worker."""

    def __init__(self, kept: int = 10_000):
        self._lock = threading.Lock()
        self._waits: dict[str, collections.deque[float]] = collections.defaultdict(
            lambda: collections.deque(maxlen=kept)
        )

    def add(self, name: str, waited_s: float) -> None:
        with self._lock:
            self._waits[name].append(waited_s)

    def snapshot(self) -> dict[str, list[float]]:
        with self._lock:
            return {name: list(waits) for name, waits in self._waits.items()}
