"""A queue bounded by the bytes it holds as well as by its item count.

Receivers hand frames from Zenoh callbacks to worker threads through queues; a count bound
alone lets a flood of large frames (4,096 frames of 16 MiB) hold gigabytes. ``put_nowait``
raises ``queue.Full`` when the item would take the queue past ``max_bytes`` (an item larger
than the budget is still taken into an empty queue: the frame size limit bounds it).
"""

from __future__ import annotations

import queue
from collections.abc import Callable
from typing import Any


class ByteBoundedQueue(queue.Queue):
    def __init__(self, maxsize: int, max_bytes: int, size_of: Callable[[Any], int] = len):
        super().__init__(maxsize)
        self.max_bytes = max_bytes
        self.nbytes = 0
        self._size_of = size_of

    def _put(self, item: Any) -> None:  # called with self.mutex held
        self.nbytes += self._size_of(item)
        super()._put(item)

    def _get(self) -> Any:  # called with self.mutex held
        item = super()._get()
        self.nbytes -= self._size_of(item)
        return item

    def put_nowait(self, item: Any) -> None:
        with self.mutex:
            if self.nbytes and self.nbytes + self._size_of(item) > self.max_bytes:
                raise queue.Full
        super().put_nowait(item)
