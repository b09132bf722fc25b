"""A small client of the replay server's keys (Acme's "adder" and dataset side, over Zenoh).

::

    with session_scope(bus) as session:
        replay = ReplayClient(session, Keys(bus.namespace))
        ack = replay.insert(batch_arrays, actor_id="a1", seq=0)      # durable when stored
        batch = replay.sample_episodes(EpisodeRequest(count=32, window=2))
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import zenoh

from seasnake.common.bus import query_bytes, query_json
from seasnake.common.codec import FrameError, decode, encode
from seasnake.common.keys import Keys
from seasnake.common.messages.replay import (
    EpisodeBatch,
    EpisodeRequest,
    InsertAck,
    TransitionBatch,
    TransitionRequest,
    TrialUpload,
)


class ReplayUnavailable(RuntimeError):
    """No replay server answered in time (is one running in this namespace?)."""


class ReplayClient:
    """Requests to one namespace's replay server over an open Zenoh session."""

    def __init__(self, session: zenoh.Session, keys: Keys, timeout: float = 10.0) -> None:
        self.session = session
        self.keys = keys
        self.timeout = timeout
        self._stream: zenoh.Publisher | None = None

    def _ask(self, key: str, payload: bytes, timeout: float | None = None) -> bytes:
        replies = query_bytes(self.session, key, payload, timeout=timeout or self.timeout)
        if not replies:
            raise ReplayUnavailable(f"no replay server answered on {key}")
        return replies[0]

    def insert_frame(self, frame: bytes, actor_id: str | None = None) -> InsertAck:
        """Send a ready ``TransitionBatch`` frame (on the key of its ``actor_id``, read from the
        frame when not given); the ack comes once it is durable."""
        if actor_id is None:
            try:
                actor_id = decode(frame, TransitionBatch)[0].actor_id
            except FrameError:  # sent anyway: the server counts the reason
                actor_id = "unknown"
        ack, _ = decode(self._ask(self.keys.replay_insert_from(actor_id), frame), InsertAck)
        return ack

    def insert(self, arrays: Mapping[str, np.ndarray], **header: Any) -> InsertAck:
        """Acknowledged insert of one batch (``header``: actor_id, seq, env_id, actor_kind)."""
        batch = TransitionBatch(**header)
        return self.insert_frame(encode(batch, arrays), batch.actor_id)

    def stream(self, arrays: Mapping[str, np.ndarray], **header: Any) -> None:
        """Fire-and-forget insert: no reply, may be lost (see docs/protocol.md)."""
        batch = TransitionBatch(**header)
        if self._stream is None or str(self._stream.key_expr) != self.keys.replay_stream_from(
            batch.actor_id
        ):
            if self._stream is not None:
                self._stream.undeclare()
            self._stream = self.session.declare_publisher(
                self.keys.replay_stream_from(batch.actor_id)
            )
        self._stream.put(encode(batch, arrays))

    def upload_trials(self, database: bytes, actor_id: str, seq: int) -> InsertAck:
        """Acknowledged insert of the trials in ``database`` (trial MCAP bytes)."""
        frame = encode(
            TrialUpload(actor_id=actor_id, seq=seq),
            {"mcap": np.frombuffer(database, dtype=np.uint8)},
        )
        key = self.keys.replay_trials_from(actor_id)
        ack, _ = decode(self._ask(key, frame, timeout=120.0), InsertAck)
        return ack

    def ingest(self, paths: list[Path], allow_unverified: bool = False) -> dict[str, Any]:
        """Ask the server to ingest files on *its* filesystem; returns its JSON report."""
        payload = json.dumps(
            {"paths": [str(Path(p).resolve()) for p in paths], "allow_unverified": allow_unverified}
        ).encode()
        return json.loads(self._ask(self.keys.replay_ingest, payload, timeout=600.0))

    def sample_episodes(
        self, request: EpisodeRequest
    ) -> tuple[EpisodeBatch, dict[str, np.ndarray]]:
        """Episodes (``error`` set in the header when the request could not be served)."""
        return decode(self._ask(self.keys.replay_sample_episodes, encode(request)), EpisodeBatch)

    def sample_transitions(
        self, request: TransitionRequest
    ) -> tuple[TransitionBatch, dict[str, np.ndarray]]:
        """Uniform online transitions (``error`` set in the header when not served)."""
        reply = self._ask(self.keys.replay_sample_transitions, encode(request))
        return decode(reply, TransitionBatch)

    def status(self) -> dict[str, Any] | None:
        return query_json(self.session, self.keys.replay_status, timeout=self.timeout)

    def close(self) -> None:
        if self._stream is not None:
            self._stream.undeclare()
            self._stream = None
