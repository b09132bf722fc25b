"""The actor's adder: collects transitions into batches and streams them to replay.

Acme's adder role: the actor calls :meth:`ReplayAdder.add` once per step and never learns how
replay is reached. A full batch goes out through the replay client's
:class:`~seasnake.services.replay.client.TransitionStream` (fire and forget; while no replay
server subscribes, whole batches wait in a bounded buffer and the oldest are dropped, and
counted, first: learning never waits for replay). A batch holds the fields of the transition
schema (:data:`~seasnake.common.messages.transition.TRANSITION`), each stored as the schema
declares it.
"""

from __future__ import annotations

import logging
from typing import Any

import numpy as np
import zenoh

from seasnake.common.keys import Keys
from seasnake.common.messages.transition import TRANSITION, TransitionSchema
from seasnake.common.roles import Adder
from seasnake.services.actors.runtime import sequence_start
from seasnake.services.actors.settings import BusClientSettings
from seasnake.services.replay.client import ReplayClient

log = logging.getLogger("seasnake.actors.replay")


class ReplayAdder(Adder):
    """Batches transitions (preallocated arrays) and streams them to the replay server."""

    def __init__(
        self,
        session: zenoh.Session,
        keys: Keys,
        actor_id: str,
        actor_kind: str,
        env_id: str = "",
        settings: BusClientSettings | None = None,
        schema: TransitionSchema = TRANSITION,
    ) -> None:
        settings = settings or BusClientSettings()
        self.schema = schema
        # the fields whose shape is an environment's (the others are one number per step)
        self._of_spaces = [i for i, f in enumerate(schema.fields) if f.space is not None]
        self.actor_id = actor_id
        self.actor_kind = actor_kind
        self.env_id = env_id
        self.stream = ReplayClient(session, keys).transition_stream(
            actor_id, actor_kind, env_id,
            first_seq=sequence_start(), max_pending=settings.max_pending_batches,
        )  # fmt: skip
        self._batch_size = settings.transition_batch
        self._buffers: list[np.ndarray] = []  # one batch, schema order, made at its first add
        self._count = 0

    @property
    def seq(self) -> int:
        """The sequence number the next batch will carry."""
        return self.stream.seq

    @property
    def sent_batches(self) -> int:
        return self.stream.sent_batches

    @property
    def sent_transitions(self) -> int:
        return self.stream.sent_transitions

    @property
    def dropped_batches(self) -> int:
        return self.stream.dropped_batches

    def add(
        self,
        obs: np.ndarray,
        action: np.ndarray | int | float,
        reward: float,
        next_obs: np.ndarray,
        terminated: bool,
        truncated: bool,
    ) -> None:
        self.append(obs, action, reward, next_obs, terminated, truncated)

    def append(self, *values: Any) -> None:
        """Record one transition given as the schema's fields, in the schema's order."""
        buffers = self._buffers
        if buffers and any(_shape(values[i]) != buffers[i].shape[1:] for i in self._of_spaces):
            self._seal()  # the shapes changed (a new environment): start a new batch
            buffers.clear()
        if not buffers:
            size = self._batch_size
            for field, value in zip(self.schema.fields, values, strict=True):
                value = np.asarray(value)
                buffers.append(np.empty((size, *value.shape), field.pack_dtype(value)))
        i = self._count
        for buffer, value in zip(buffers, values, strict=True):
            buffer[i] = value
        self._count += 1
        if self._count >= self._batch_size:
            self.flush()

    def flush(self) -> None:
        """Send the collected transitions as one batch (buffered while replay is away)."""
        count = self._count
        if not count:
            self.stream.flush()
            return
        arrays = {
            name: buffer[:count]
            for name, buffer in zip(self.schema.names, self._buffers, strict=True)
        }
        self._count = 0
        self.stream.send(arrays)  # encoding copies: the buffers are reused

    def _seal(self) -> None:
        self.flush()

    def replay_present(self) -> bool:
        """Whether a replay server subscribes to the stream right now."""
        return self.stream.subscribed()

    def close(self) -> None:
        """Send what is left (if replay listens) and undeclare."""
        self.flush()
        self.stream.close()


def _shape(value: Any) -> tuple[int, ...]:
    """``np.shape`` without its dispatch for the common case, an array (once per step)."""
    return value.shape if isinstance(value, np.ndarray) else np.shape(value)
