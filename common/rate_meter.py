"""Events per second over a sliding window, for the status replies (samples/s, updates/s).

The rate is the count added in the last ``window_s`` seconds divided by the time it was counted
over: ``window_s``, or the meter's age while it is younger, so a fresh meter is not read low and a
stalled one falls to 0 once the window has passed (a rate from the first and last marks would
stay at its last value forever).
"""

from __future__ import annotations

import threading
import time
from collections import deque


class RateMeter:
    """Items per second over the last ``window_s`` seconds (thread-safe)."""

    def __init__(self, window_s: float = 5.0) -> None:
        self.window_s = window_s
        self.total = 0
        self._started = time.monotonic()
        self._events: deque[tuple[float, int]] = deque()
        self._lock = threading.Lock()

    def add(self, count: int) -> None:
        now = time.monotonic()
        with self._lock:
            self.total += count
            self._events.append((now, count))
            self._trim(now)

    def _trim(self, now: float) -> None:
        while self._events and self._events[0][0] < now - self.window_s:
            self._events.popleft()

    def rate(self) -> float:
        now = time.monotonic()
        with self._lock:
            self._trim(now)
            span = min(self.window_s, now - self._started)
            return sum(count for _, count in self._events) / span if span > 0 else 0.0
