"""Counters for the status reply; its rates (inserts/s, samples/s) are
:class:`seasnake.common.rate_meter.RateMeter`."""

from __future__ import annotations

import threading
from collections import Counter


class Rejections:
    """Rejected requests by reason label (thread-safe)."""

    def __init__(self) -> None:
        self._counts: Counter[str] = Counter()
        self._lock = threading.Lock()

    def add(self, reason: str) -> None:
        with self._lock:
            self._counts[reason] += 1

    def snapshot(self) -> dict[str, int]:
        with self._lock:
            return dict(self._counts)
