"""Reverb-style rate limiting of sampling: :class:`MinSize` and :class:`SampleToInsertRatio`.

A sample of ``n`` items (transitions, or episodes) is allowed when the table holds at least
``min_size_to_sample`` items and, for :class:`SampleToInsertRatio`, when ``sampled + n <=
samples_per_insert * (inserted - min_size_to_sample) + error_buffer`` (Reverb's ratio seen from
the sampler's side). A sampler that is not allowed waits on a condition, woken by inserts, for at
most ``timeout`` seconds and then gets ``False`` (the server replies with a ``rate_limited``
error; nothing ever waits forever). Both validate their arguments at construction, as Reverb's
do, so a configuration that could never sample fails at start with the reason.

Unlike Reverb, inserts are never blocked: actors must not stall, and every insert is made
durable at once. A learner that samples faster than ``samples_per_insert`` allows waits instead.
"""

from __future__ import annotations

import threading
import time
from typing import Any


class RateLimiter:
    """Decides when a sample may proceed; counts inserted and sampled items (thread-safe)."""

    def __init__(
        self, min_size_to_sample: int, samples_per_insert: float | None, error_buffer: float
    ) -> None:
        if min_size_to_sample < 1:
            raise ValueError(f"min_size_to_sample ({min_size_to_sample}) must be at least 1")
        self.min_size = int(min_size_to_sample)
        self.samples_per_insert = samples_per_insert
        self.error_buffer = float(error_buffer)
        self.size = 0
        self.inserted = 0
        self.sampled = 0
        self.limited = 0
        self.waiting = 0  # samplers blocked in acquire() right now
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
            self.waiting += 1
            try:
                while not self._allowed(count):
                    remaining = deadline - time.monotonic()
                    if remaining <= 0:
                        self.limited += 1
                        return False
                    self._condition.wait(remaining)
                self.sampled += count
                return True
            finally:
                self.waiting -= 1

    def reason(self, count: int) -> str:
        """Why a sample of ``count`` is not allowed now (for the error reply)."""
        with self._condition:
            if self.size < self.min_size:
                return f"rate_limited: {self.size} items, sampling needs {self.min_size}"
            return (
                f"rate_limited: samples per insert {self.samples_per_insert} reached"
                f" ({self.sampled} sampled, {self.inserted} inserted, {count} asked)"
            )

    def describe(self) -> dict[str, Any]:
        with self._condition:
            return {
                "kind": type(self).__name__,
                "min_size_to_sample": self.min_size,
                "samples_per_insert": self.samples_per_insert,
                "error_buffer": self.error_buffer,
                "inserted": self.inserted,
                "sampled": self.sampled,
                "limited": self.limited,
                "waiting": self.waiting,
            }


class MinSize(RateLimiter):
    """Sampling waits until the table holds ``min_size_to_sample`` items; then it is free."""

    def __init__(self, min_size_to_sample: int = 1) -> None:
        super().__init__(min_size_to_sample, None, 0.0)


class SampleToInsertRatio(RateLimiter):
    """At most ``samples_per_insert`` sampled items per inserted one (after the first
    ``min_size_to_sample``), with ``error_buffer`` items of slack.

    Raises ``ValueError`` unless ``samples_per_insert > 0`` and ``error_buffer >= max(1,
    samples_per_insert)``: a smaller buffer would let a single insert release less than one
    sample, and sampling could stall for good (Reverb refuses the same)."""

    def __init__(
        self, samples_per_insert: float, min_size_to_sample: int = 1, error_buffer: float = 1024.0
    ) -> None:
        if not samples_per_insert > 0:
            raise ValueError(f"samples_per_insert ({samples_per_insert}) must be positive")
        if error_buffer < max(1.0, samples_per_insert):
            raise ValueError(
                f"error_buffer ({error_buffer}) must be >= max(1, samples_per_insert ="
                f" {samples_per_insert}): a smaller buffer can block sampling for good"
            )
        super().__init__(min_size_to_sample, float(samples_per_insert), error_buffer)


def make_rate_limiter(
    min_size_to_sample: int, samples_per_insert: float | None = None, error_buffer: float = 1024.0
) -> RateLimiter:
    """:class:`SampleToInsertRatio` when a ratio is given, else :class:`MinSize`."""
    if samples_per_insert is None:
        return MinSize(min_size_to_sample)
    return SampleToInsertRatio(samples_per_insert, min_size_to_sample, error_buffer)
