"""Sends an actor's A3C gradients to the learner (``learner/gradients``), never blocking on it.

Each gradient goes out as a :class:`GradientPacket` frame stamped with the weights version it was
computed on and a per-actor sequence number (the learner rejects stale and duplicate packets).
While no learner subscribes (it restarts, or is not up yet) packets wait in a small bounded
buffer; the oldest are dropped (and counted) first, because old gradients go stale anyway.
Whether a learner subscribes is kept up to date by a matching listener: asking Zenoh's
``matching_status`` costs ~30 us of CPU under traffic, and an actor asks twice per rollout.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import deque
from collections.abc import Sequence

import numpy as np
import zenoh

from seasnake.common.codec import encode
from seasnake.common.keys import Keys
from seasnake.common.messages.learner import GradientPacket
from seasnake.services.actors.a3c import LossStats
from seasnake.services.actors.runtime import sequence_start
from seasnake.services.actors.settings import BusClientSettings

log = logging.getLogger("seasnake.actors.gradients")


class GradientPusher:
    """Publisher of one actor's gradients."""

    def __init__(
        self,
        session: zenoh.Session,
        keys: Keys,
        actor_id: str,
        actor_kind: str,
        settings: BusClientSettings | None = None,
    ) -> None:
        settings = settings or BusClientSettings()
        self.actor_id = actor_id
        self.actor_kind = actor_kind
        # BLOCK, not Zenoh's default DROP: back-to-back gradient puts were silently lost with DROP
        # (8 of 12 in one run), and the learner cannot count what never reaches it.
        self._publisher = session.declare_publisher(
            keys.learner_gradients_from(actor_id), congestion_control=zenoh.CongestionControl.BLOCK
        )
        self._matching_lock = threading.Lock()
        self._matching: bool | None = None  # None until the listener has reported once
        self._listener = self._publisher.declare_matching_listener(self._on_matching)
        current = bool(self._publisher.matching_status.matching)
        with self._matching_lock:
            if self._matching is None:  # the listener's report, if any, is the newer one
                self._matching = current
        self._pending: deque[bytes] = deque()
        self._max_pending = settings.max_pending_gradients
        self.seq = sequence_start()
        self.sent = 0
        self.dropped = 0

    def _on_matching(self, status: zenoh.MatchingStatus) -> None:
        with self._matching_lock:
            self._matching = bool(status.matching)

    def learner_present(self) -> bool:
        """Whether a learner subscribes to the gradients right now."""
        return bool(self._matching)

    def push(
        self,
        grad: np.ndarray,
        weights_version: int,
        *,
        env_steps: int,
        episode_returns: Sequence[float] = (),
        stats: LossStats | None = None,
    ) -> None:
        """Queue one gradient and send what the learner can take now."""
        packet = GradientPacket(
            actor_id=self.actor_id,
            actor_kind=self.actor_kind,
            seq=self.seq,
            weights_version=weights_version,
            env_steps=env_steps,
            episodes=len(episode_returns),
            episode_returns=[float(r) for r in episode_returns],
            policy_loss=stats.policy_loss if stats else 0.0,
            value_loss=stats.value_loss if stats else 0.0,
            entropy=stats.entropy if stats else 0.0,
            sent_at=time.time(),
        )
        self.seq += 1
        self._pending.append(encode(packet, {"grad": np.asarray(grad, dtype=np.float32)}))
        while len(self._pending) > self._max_pending:
            self._pending.popleft()
            self.dropped += 1
        self.flush()

    def flush(self) -> int:
        """Send the buffered packets if a learner listens; return how many went out."""
        if not self._pending or not self.learner_present():
            return 0
        count = 0
        while self._pending:
            self._publisher.put(self._pending.popleft())
            count += 1
        self.sent += count
        return count

    @property
    def pending(self) -> int:
        return len(self._pending)

    def close(self) -> None:
        self._listener.undeclare()
        self._publisher.undeclare()
