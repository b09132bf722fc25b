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
import time
from collections.abc import Sequence

import numpy as np
import zenoh

from seasnake.common.buffered_publisher import BufferedPublisher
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
        self._out = BufferedPublisher(
            session, keys.learner_gradients, settings.max_pending_gradients
        )
        self.seq = sequence_start()

    @property
    def sent(self) -> int:
        return self._out.sent

    @property
    def dropped(self) -> int:
        return self._out.dropped

    def learner_present(self) -> bool:
        """Whether a learner subscribes to the gradients right now."""
        return self._out.subscribed()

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
        self._out.put(encode(packet, {"grad": np.asarray(grad, dtype=np.float32)}))

    def flush(self) -> int:
        """Send the buffered packets if a learner listens; return how many went out."""
        return self._out.flush()

    @property
    def pending(self) -> int:
        return self._out.pending

    def close(self) -> None:
        self._out.close()
