"""A Zenoh publisher that buffers while nobody listens and drops the oldest frames first.

Actors publish to services that restart or start later (the learner's ``learner/gradients``,
replay's ``replay/stream``). Learning must never wait for them, and Zenoh delivers nothing to a key
without subscribers, so frames put while no subscriber matches wait in a bounded queue; when it is
full the oldest go first (counted), because old gradients go stale and old transitions are the
least valuable. Whether a subscriber matches is kept up to date by a matching listener: asking
Zenoh's ``matching_status`` costs ~30 us of CPU under traffic.

Each frame may stand for several items (a replay batch holds many transitions), so the counters
are kept in frames and in items.
"""

from __future__ import annotations

import threading
from collections import deque

import zenoh


class BufferedPublisher:
    """Publisher of one key with a bounded drop-oldest buffer for the time nobody subscribes."""

    def __init__(self, session: zenoh.Session, key: str, max_pending: int) -> None:
        if max_pending < 1:
            raise ValueError(f"max_pending must be at least 1, got {max_pending}")
        self.key = key
        self.max_pending = max_pending
        # BLOCK, not Zenoh's default DROP: back-to-back puts were silently lost with DROP
        # (8 of 12 gradients in one run), and a receiver cannot count what never reaches it.
        self._publisher = session.declare_publisher(
            key, congestion_control=zenoh.CongestionControl.BLOCK
        )
        self._lock = threading.Lock()
        self._matching: bool | None = None  # None until the listener has reported once
        self._listener = self._publisher.declare_matching_listener(self._on_matching)
        current = bool(self._publisher.matching_status.matching)
        with self._lock:
            if self._matching is None:  # the listener's report, if any, is the newer one
                self._matching = current
        self._pending: deque[tuple[bytes, int]] = deque()
        self.sent = 0  # frames
        self.sent_items = 0
        self.dropped = 0  # frames
        self.dropped_items = 0

    def _on_matching(self, status: zenoh.MatchingStatus) -> None:
        with self._lock:
            self._matching = bool(status.matching)

    def subscribed(self) -> bool:
        """Whether at least one subscriber matches the key right now."""
        return bool(self._matching)

    def put(self, frame: bytes, items: int = 1) -> bool:
        """Send ``frame`` (after anything buffered) if someone listens, else buffer it;
        ``True`` if it went out now."""
        if self.subscribed():
            self.flush()
            self._send(frame, items)
            return True
        self._pending.append((frame, items))
        while len(self._pending) > self.max_pending:
            _, lost = self._pending.popleft()
            self.dropped += 1
            self.dropped_items += lost
        return False

    def flush(self) -> int:
        """Send the buffered frames if someone listens; return how many went out."""
        if not self._pending or not self.subscribed():
            return 0
        count = 0
        while self._pending:
            frame, items = self._pending.popleft()
            self._send(frame, items)
            count += 1
        return count

    def _send(self, frame: bytes, items: int) -> None:
        self._publisher.put(frame)
        self.sent += 1
        self.sent_items += items

    @property
    def pending(self) -> int:
        """Frames waiting for a subscriber."""
        return len(self._pending)

    def close(self) -> None:
        """Undeclare (buffered frames are dropped: call :meth:`flush` first to send them)."""
        self._listener.undeclare()
        self._publisher.undeclare()
