"""Publishing the learner's weights (``learner/weights``): a put after updates, a get any time.

Actors only use the newest weights, so while more input is already waiting the learner defers a
put until the inbox drains, ``COALESCE_MAX`` updates or ``COALESCE_MAX_S`` pass (``coalesce``);
the newest version always goes out once the learner is idle. The get (queryable) answers the
current version: from the last published frame when it is current, else encoded on the spot.

Weights are put with Zenoh's default congestion control (DROP): only the newest matters, and the
queryable serves it to anyone who missed a put.
"""

from __future__ import annotations

import threading
import time

import numpy as np
import zenoh

from seasnake.common.codec import encode
from seasnake.common.messages.learner import WeightsMessage
from seasnake.common.model import ModelSpec

COALESCE_MAX = 32  # with a backlog, publish at least every this many updates
# ... or this often: a backlog that never drains (a flooding sender held to its fair share)
# must not hold the other actors' weights back by 32 slow updates (issue 25)
COALESCE_MAX_S = 0.02


class WeightsPublisher:
    """The frames of one learner run's weights, and when to put them."""

    def __init__(
        self, key: str, spec: ModelSpec, learner_id: str, publish_every: int, coalesce: bool
    ) -> None:
        self.key = key
        self.spec = spec
        self.learner_id = learner_id
        self.publish_every = publish_every
        self.coalesce = coalesce
        self.published = 0  # puts
        self.published_version = -1
        self._published_at = 0.0
        self._publisher: zenoh.Publisher | None = None
        self._lock = threading.Lock()
        self._cache: tuple[int, bytes] | None = None  # the last frame put

    def frame(self, version: int, params: np.ndarray) -> bytes:
        message = WeightsMessage(version=version, model=self.spec, learner_id=self.learner_id)
        return encode(message, {"params": params})

    # the put -------------------------------------------------------------------------------
    def attach(self, session: zenoh.Session) -> zenoh.Publisher:
        """Declare the publisher (returned, for the service to undeclare)."""
        self._publisher = session.declare_publisher(self.key)
        return self._publisher

    def detach(self) -> None:
        self._publisher = None

    def due(self, version: int, backlog: bool) -> bool:
        """Whether ``version`` should be put now (``backlog``: more input is waiting)."""
        behind = version - self.published_version
        if behind < self.publish_every:
            return False
        if not (self.coalesce and backlog and behind < COALESCE_MAX):
            return True
        return time.monotonic() - self._published_at >= COALESCE_MAX_S

    def publish(self, version: int, params: np.ndarray) -> None:
        """Put ``version`` (learner thread only: it is the only writer)."""
        if self._publisher is None:
            return
        frame = self.frame(version, params)
        self._publisher.put(frame)
        self.published_version = version
        self._published_at = time.monotonic()
        with self._lock:
            self._cache = (version, frame)
            self.published += 1

    # the get -------------------------------------------------------------------------------
    def cached_frame(self, version: int) -> bytes | None:
        """The last published frame if it is of ``version`` (the queryable's fast path)."""
        with self._lock:
            cached = self._cache
        return cached[1] if cached is not None and cached[0] == version else None
