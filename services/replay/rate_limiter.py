"""Reverb-style rate limiting of sampling: a minimum size, and an optional samples-per-insert.

A sample of ``n`` items is allowed when the table holds at least ``min_size`` items and, with a
samples-per-insert ratio ``spi``, when ``sampled + n <= spi * (inserted - min_size) +
error_buffer`` (Reverb's ``SampleToInsertRatio`` seen from the sampler's side). A sampler that
is not allowed waits on a condition, woken by inserts, for at most ``timeout`` seconds and then
gets ``False`` (the server replies with an error; nothing ever waits forever).

Inserts are never blocked: actors must not stall and every insert is made durable at once.
"""

from __future__ import annotations

import threading
import time


class RateLimiter:
    """Decides when a sample may proceed; counts inserted and sampled items."""

    def __init__(
        self, min_size: int = 1, samples_per_insert: float | None = None, error_buffer: float = 0
    ) -> None:
        self.min_size = min_size
        self.samples_per_insert = samples_per_insert
        self.error_buffer = error_buffer
        self.size = 0
        self.inserted = 0
        self.sampled = 0
        self.limited = 0
        self._condition = threading.Condition()

    def _allowed(self, count: int) -> bool:
        if self.size < self.min_size:
            return False
        if self.samples_per_insert is None:
            return True
        budget = self.samples_per_insert * (self.inserted - self.min_size) + self.error_buffer
        return self.sampled + count <= budget

    def inserted_items(self, count: int, size: int) -> None:
        """Record ``count`` new items; ``size`` is the table's size now."""
        with self._condition:
            self.inserted += count
            self.size = size
            self._condition.notify_all()

    def try_acquire(self, count: int) -> bool:
        """Count ``count`` sampled items if allowed right now (never waits, never counted as
        limited: the caller falls back to :meth:`acquire`)."""
        with self._condition:
            if not self._allowed(count):
                return False
            self.sampled += count
            return True

    def acquire(self, count: int, timeout: float) -> bool:
        """Wait until ``count`` items may be sampled (then count them), or ``timeout`` passes."""
        deadline = time.monotonic() + timeout
        with self._condition:
            while not self._allowed(count):
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    self.limited += 1
                    return False
                self._condition.wait(remaining)
            self.sampled += count
            return True

    def reason(self, count: int) -> str:
        """Why a sample of ``count`` is not allowed now (for the error reply)."""
        with self._condition:
            if self.size < self.min_size:
                return f"rate_limited: {self.size} items, sampling needs {self.min_size}"
            return (
                f"rate_limited: samples per insert {self.samples_per_insert} reached"
                f" ({self.sampled} sampled, {self.inserted} inserted)"
            )
