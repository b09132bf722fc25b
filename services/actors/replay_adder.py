"""Streams an actor's transitions to the replay server (``replay/stream``), fire and forget.

Transitions are batched into :class:`TransitionBatch` frames (``(actor_id, seq)`` makes each
idempotent on the server). While no replay server subscribes, whole batches wait in a bounded
buffer and the oldest are dropped (and counted) first: learning never waits for replay.
"""

from __future__ import annotations

import logging
from collections import deque

import numpy as np
import zenoh

from seasnake.common.codec import encode
from seasnake.common.keys import Keys
from seasnake.common.messages.replay import TransitionBatch
from seasnake.common.roles import Adder
from seasnake.services.actors.runtime import sequence_start
from seasnake.services.actors.settings import BusClientSettings

log = logging.getLogger("seasnake.actors.replay")


class ReplayAdder(Adder):
    """Batches transitions and publishes them to the replay server."""

    def __init__(
        self,
        session: zenoh.Session,
        keys: Keys,
        actor_id: str,
        actor_kind: str,
        env_id: str = "",
        settings: BusClientSettings | None = None,
    ) -> None:
        settings = settings or BusClientSettings()
        self.actor_id = actor_id
        self.actor_kind = actor_kind
        self.env_id = env_id
        # BLOCK: with Zenoh's default DROP, back-to-back puts are lost without a trace.
        self._publisher = session.declare_publisher(
            keys.replay_stream_from(actor_id), congestion_control=zenoh.CongestionControl.BLOCK
        )
        self._batch_size = settings.transition_batch
        self._max_pending = settings.max_pending_batches
        self._buffers: dict[str, np.ndarray] = {}  # one batch, preallocated at its first add
        self._count = 0
        self._pending: deque[bytes] = deque()
        self._pending_counts: deque[int] = deque()
        self.seq = sequence_start()
        self.sent_batches = 0
        self.sent_transitions = 0
        self.dropped_batches = 0

    def add(
        self,
        obs: np.ndarray,
        action: np.ndarray | int | float,
        reward: float,
        next_obs: np.ndarray,
        terminated: bool,
        truncated: bool,
    ) -> None:
        obs = np.asarray(obs, dtype=np.float32)
        action = np.asarray(action)
        buffers = self._buffers
        if buffers and (
            buffers["obs"].shape[1:] != obs.shape or buffers["action"].shape[1:] != action.shape
        ):
            self._seal()  # the shapes changed (a new environment): start a new batch
            buffers.clear()
        if not buffers:
            size = self._batch_size
            kind = np.int64 if action.dtype.kind in "iub" else np.float32
            buffers.update(
                obs=np.empty((size, *obs.shape), np.float32),
                action=np.empty((size, *action.shape), kind),
                reward=np.empty(size, np.float32),
                next_obs=np.empty((size, *obs.shape), np.float32),
                terminated=np.empty(size, bool),
                truncated=np.empty(size, bool),
            )
        i = self._count
        buffers["obs"][i] = obs
        buffers["action"][i] = action
        buffers["reward"][i] = reward
        buffers["next_obs"][i] = next_obs
        buffers["terminated"][i] = terminated
        buffers["truncated"][i] = truncated
        self._count += 1
        if self._count >= self._batch_size:
            self.flush()

    def _seal(self) -> None:
        """Turn the collected transitions into one frame in the pending queue."""
        count = self._count
        if not count:
            return
        arrays = {name: buffer[:count] for name, buffer in self._buffers.items()}
        header = TransitionBatch(
            actor_id=self.actor_id, actor_kind=self.actor_kind, env_id=self.env_id, seq=self.seq
        )
        self.seq += 1
        self._pending.append(encode(header, arrays))  # encode copies: the buffers are reused
        self._pending_counts.append(count)
        self._count = 0
        while len(self._pending) > self._max_pending:
            self._pending.popleft()
            self._pending_counts.popleft()
            self.dropped_batches += 1

    def flush(self) -> None:
        """Seal the current batch and send every pending one if a replay server listens."""
        present = self.replay_present()
        if present:
            self._send_pending()  # make room before sealing, so nothing is dropped needlessly
        self._seal()
        if present:
            self._send_pending()

    def _send_pending(self) -> None:
        while self._pending:
            self._publisher.put(self._pending.popleft())
            self.sent_transitions += self._pending_counts.popleft()
            self.sent_batches += 1

    def replay_present(self) -> bool:
        return bool(self._publisher.matching_status.matching)

    def close(self) -> None:
        """Send what is left (if replay listens) and undeclare."""
        self.flush()
        self._publisher.undeclare()
