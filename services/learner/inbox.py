"""The learner's bounded inbox: frames handed from Zenoh's threads to the learner thread.

Zenoh's callbacks only copy a frame in (a full inbox drops the frame and counts it as
``queue_full``), so frames are handled one at a time, in arrival order, by one thread, and a
flood costs a counter, not memory. The bound is both a frame count and a byte budget. Each frame
travels with its *sender*: the identity chunk of the key it came on (docs/security.md), ``None``
for frames handed in by the process itself.
"""

from __future__ import annotations

import queue
import threading
from collections.abc import Callable

#: ``reject(reason, detail)``: how the inbox reports a frame it refused (the learner's counters).
Reject = Callable[[str, str], None]


class Inbox:
    """A bounded FIFO of frames (by count and by bytes), safe between threads."""

    def __init__(self, max_frames: int, max_bytes: int, max_frame_bytes: int) -> None:
        self.max_frames = max_frames
        self.max_bytes = max_bytes
        self.max_frame_bytes = max_frame_bytes
        self._queue: queue.Queue[tuple[bytes, str | None]] = queue.Queue(maxsize=max_frames)
        self._lock = threading.Lock()
        self._bytes = 0

    def submit(self, frame: bytes, reject: Reject, sender: str | None = None) -> bool:
        """Queue one frame; ``False`` (and ``reject`` called) when it is over the frame limit or
        the inbox is full, by count or by bytes."""
        size = len(frame)
        if size > self.max_frame_bytes:
            reject("too_large", f"{size} bytes")
            return False
        with self._lock:
            if self._bytes + size > self.max_bytes:
                reject("queue_full", "the learner's queue is over its byte budget")
                return False
            self._bytes += size
        try:
            self._queue.put_nowait((frame, sender))
        except queue.Full:
            with self._lock:
                self._bytes -= size
            reject("queue_full", "the learner's queue is full")
            return False
        return True

    def take(self, timeout: float | None) -> tuple[bytes, str | None] | None:
        """The next (frame, sender) (``None`` when none came within ``timeout``; 0 = no wait)."""
        try:
            item = self._queue.get(timeout=timeout) if timeout else self._queue.get_nowait()
        except queue.Empty:
            return None
        with self._lock:
            self._bytes -= len(item[0])
        return item

    def empty(self) -> bool:
        return self._queue.empty()

    def __len__(self) -> int:
        return self._queue.qsize()

    @property
    def queued_bytes(self) -> int:
        with self._lock:
            return self._bytes
