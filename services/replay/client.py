"""The replay client: THE way any process reaches the replay server (Acme's adder and dataset
sides, over Zenoh). Actors, learners, the CLI and the benchmarks use it; nothing else builds
replay frames or names replay keys.

::

    replay = ReplayClient(session, Keys(bus.namespace))
    ack = replay.insert(arrays, actor_id="a1", seq=0, env_id="Pendulum-v1")  # durable when stored
    stream = replay.transition_stream("a1", "env", "Pendulum-v1", first_seq=seq0)
    stream.send(arrays)                         # fire and forget; buffered while replay is away
    header, arrays = replay.sample_transitions(count=256, env_id="Pendulum-v1", wait_s=30)
    header, arrays = replay.sample_episodes(EpisodeRequest(count=32, window=2))
    ack = replay.upload_trials([trial], actor_id="rec", seq=7)

Sample replies carry ``error`` in the header when they cannot be served (``rate_limited: ...``
while a table's rate limiter holds the sample back, ``bad_sample: ...`` for a request no table
can serve); :class:`ReplayUnavailable` means no server answered at all. Transition tables are
named by the environment id their batches carry; see ``docs/protocol.md`` for the wire and
:mod:`seasnake.services.replay.tables` for what a table does.
"""

from __future__ import annotations

import json
import time
from collections import deque
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeVar

import numpy as np
import zenoh

from seasnake.common.buffered_publisher import BufferedPublisher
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

if TYPE_CHECKING:
    from seasnake.common.trial_db import Trial

RATE_LIMITED = "rate_limited"
#: The header of a sample reply (both carry ``error``).
Batch = TypeVar("Batch", EpisodeBatch, TransitionBatch)


def _wait(condition: Any, timeout: float, interval: float = 0.01) -> bool:
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() >= deadline:
            return False
        time.sleep(interval)
    return True


def batch_size(arrays: Mapping[str, np.ndarray]) -> int:
    """The transitions in a batch (every field has them first)."""
    return int(np.asarray(next(iter(arrays.values()))).shape[0])


class ReplayUnavailable(RuntimeError):
    """No replay server answered in time (is one running in this namespace?)."""


class TransitionStream:
    """One actor's fire-and-forget transition batches (``replay/stream``), numbered by ``seq``.

    Frames go out through the shared :class:`~seasnake.common.buffered_publisher.BufferedPublisher`:
    while no replay server subscribes, up to ``max_pending`` batches wait and the oldest are
    dropped (and counted) first, so an actor never waits for replay. ``(actor_id, seq)`` makes
    each batch idempotent on the server."""

    def __init__(
        self,
        session: zenoh.Session,
        keys: Keys,
        actor_id: str,
        actor_kind: str = "env",
        env_id: str = "",
        *,
        first_seq: int = 0,
        max_pending: int = 64,
    ) -> None:
        self.actor_id = actor_id
        self.actor_kind = actor_kind
        self.env_id = env_id
        self.seq = first_seq
        self.publisher = BufferedPublisher(session, keys.replay_stream_from(actor_id), max_pending)

    def send(self, arrays: Mapping[str, np.ndarray]) -> bool:
        """Number and send one batch (``True``: it went out now, ``False``: buffered)."""
        header = TransitionBatch(
            actor_id=self.actor_id, actor_kind=self.actor_kind, env_id=self.env_id, seq=self.seq
        )
        self.seq += 1
        items = batch_size(arrays)
        return self.publisher.put(encode(header, arrays), items=items)

    def flush(self) -> int:
        """Send the buffered batches if a replay server listens; return how many went out."""
        return self.publisher.flush()

    def subscribed(self) -> bool:
        """Whether a replay server subscribes to the stream right now."""
        return self.publisher.subscribed()

    def wait_subscribed(self, timeout: float) -> bool:
        """Wait until a replay server subscribes (a fresh publisher learns of subscribers
        asynchronously); ``False`` after ``timeout`` s. Batches sent before are buffered and go
        out with the next send or flush."""
        return _wait(self.publisher.subscribed, timeout)

    @property
    def sent_batches(self) -> int:
        return self.publisher.sent

    @property
    def sent_transitions(self) -> int:
        return self.publisher.sent_items

    @property
    def dropped_batches(self) -> int:
        return self.publisher.dropped

    @property
    def dropped_transitions(self) -> int:
        return self.publisher.dropped_items

    def close(self) -> None:
        """Send what is buffered (if replay listens) and undeclare."""
        self.flush()
        self.publisher.close()


class ReplayClient:
    """Requests to one namespace's replay server over an open Zenoh session."""

    def __init__(self, session: zenoh.Session, keys: Keys, timeout: float = 10.0) -> None:
        self.session = session
        self.keys = keys
        self.timeout = timeout
        self._streams: dict[str, BufferedPublisher] = {}  # by actor id: its key

    def _ask(self, key: str, payload: bytes, timeout: float | None = None) -> bytes:
        replies = query_bytes(self.session, key, payload, timeout=timeout or self.timeout)
        if not replies:
            raise ReplayUnavailable(f"no replay server answered on {key}")
        return replies[0]

    # ------------------------------------------------------------------ inserts
    def _insert_key(self, frame: bytes, actor_id: str | None = None) -> str:
        """The key of an insert: it ends in the frame's ``actor_id`` (docs/security.md)."""
        if actor_id is None:
            try:
                actor_id = decode(frame, TransitionBatch)[0].actor_id
            except FrameError:  # sent anyway: the server counts the reason
                actor_id = "unknown"
        return self.keys.replay_insert_from(actor_id)

    def insert_frame(self, frame: bytes, actor_id: str | None = None) -> InsertAck:
        """Send a ready ``TransitionBatch`` frame (on the key of its ``actor_id``, read from the
        frame when not given); the ack comes once it is durable."""
        ack, _ = decode(self._ask(self._insert_key(frame, actor_id), frame), InsertAck)
        return ack

    def insert_many(
        self, frames: Iterable[bytes], in_flight: int = 8, timeout: float | None = None
    ) -> list[InsertAck]:
        """Acknowledged inserts of ready frames with up to ``in_flight`` requests outstanding
        (the server group-commits what is queued, so pipelining multiplies the acked rate);
        the acks in order. ``ReplayUnavailable`` if one goes unanswered."""
        pending: deque[Any] = deque()
        acks: list[InsertAck] = []

        def settle() -> None:
            replies = [r.ok.payload.to_bytes() for r in pending.popleft() if r.ok is not None]
            if not replies:
                raise ReplayUnavailable(f"no replay server answered on {self.keys.replay_insert}")
            acks.append(decode(replies[0], InsertAck)[0])

        for frame in frames:
            if len(pending) >= max(1, in_flight):
                settle()
            get = self.session.get(
                self._insert_key(frame), payload=frame, timeout=timeout or self.timeout
            )
            pending.append(get)
        while pending:
            settle()
        return acks

    def insert(self, arrays: Mapping[str, np.ndarray], **header: Any) -> InsertAck:
        """Acknowledged insert of one batch (``header``: actor_id, seq, env_id, actor_kind).
        Retrying with the same ``(actor_id, seq)`` is safe: it is stored once."""
        batch = TransitionBatch(**header)
        return self.insert_frame(encode(batch, arrays), batch.actor_id)

    def stream(self, arrays: Mapping[str, np.ndarray], **header: Any) -> bool:
        """Fire-and-forget insert of one batch with an explicit header (``seq`` included): no
        reply, buffered (drop oldest, 64 batches) while no server listens, may be lost (see
        docs/protocol.md). An actor uses :meth:`transition_stream`, which numbers its batches."""
        batch = TransitionBatch(**header)
        items = batch_size(arrays)
        return self._stream_of(batch.actor_id).put(encode(batch, arrays), items=items)

    def _stream_of(self, actor_id: str) -> BufferedPublisher:
        if actor_id not in self._streams:
            key = self.keys.replay_stream_from(actor_id)
            self._streams[actor_id] = BufferedPublisher(self.session, key, 64)
        return self._streams[actor_id]

    def stream_ready(self, timeout: float, actor_id: str) -> bool:
        """Wait until :meth:`stream`'s publisher for ``actor_id`` sees a replay server
        (``False`` after ``timeout`` s); call it before streaming batches that nothing else
        will flush."""
        return _wait(self._stream_of(actor_id).subscribed, timeout)

    def transition_stream(
        self,
        actor_id: str,
        actor_kind: str = "env",
        env_id: str = "",
        *,
        first_seq: int = 0,
        max_pending: int = 64,
    ) -> TransitionStream:
        """A numbered fire-and-forget stream of one actor's batches (the actor closes it)."""
        return TransitionStream(
            self.session, self.keys, actor_id, actor_kind, env_id,
            first_seq=first_seq, max_pending=max_pending,
        )  # fmt: skip

    def upload_trials(
        self,
        trials: Iterable[Trial] | bytes,
        actor_id: str,
        seq: int,
        timeout: float = 120.0,
    ) -> InsertAck:
        """Acknowledged insert of whole trials (``Trial`` objects, or the bytes of a trial
        database); retrying with the same ``(actor_id, seq)`` stores them once."""
        if isinstance(trials, bytes | bytearray):
            database = bytes(trials)
        else:
            from seasnake.common.trial_db import trials_to_bytes

            database = trials_to_bytes(trials)
        frame = encode(
            TrialUpload(actor_id=actor_id, seq=seq),
            {"mcap": np.frombuffer(database, dtype=np.uint8)},
        )
        key = self.keys.replay_trials_from(actor_id)
        ack, _ = decode(self._ask(key, frame, timeout=timeout), InsertAck)
        return ack

    def ingest(self, paths: list[Path], allow_unverified: bool = False) -> dict[str, Any]:
        """Ask the server to ingest files on *its* filesystem; returns its JSON report."""
        payload = json.dumps(
            {"paths": [str(Path(p).resolve()) for p in paths], "allow_unverified": allow_unverified}
        ).encode()
        return json.loads(self._ask(self.keys.replay_ingest, payload, timeout=600.0))

    # ------------------------------------------------------------------ sampling
    def sample_episodes(
        self,
        request: EpisodeRequest | None = None,
        *,
        wait_s: float = 0.0,
        timeout: float | None = None,
        **fields: Any,
    ) -> tuple[EpisodeBatch, dict[str, np.ndarray]]:
        """Trial episodes from the episode table (``request``, or its fields as keywords;
        ``error`` set in the header when the request could not be served). With ``wait_s`` > 0,
        ``rate_limited`` replies (a table still empty: replay ingests its databases after it
        starts serving) are retried until that many seconds have passed."""
        request = request if request is not None else EpisodeRequest(**fields)
        key = self.keys.replay_sample_episodes
        return self._sample(key, encode(request), EpisodeBatch, wait_s, timeout, pause_s=0.25)

    def sample_transitions(
        self,
        request: TransitionRequest | None = None,
        *,
        wait_s: float = 0.0,
        timeout: float | None = None,
        **fields: Any,
    ) -> tuple[TransitionBatch, dict[str, np.ndarray]]:
        """Uniform transitions from the table of ``env_id`` (``request``, or its fields as
        keywords: ``count``, ``env_id``, ``actor_kind``, ``seed``), subject to the table's rate
        limiter. With ``wait_s`` > 0, ``rate_limited`` replies are retried until that many
        seconds have passed (the server itself holds each request up to its
        ``sample_timeout_s``); the last reply is returned, ``error`` set if it still failed."""
        request = request if request is not None else TransitionRequest(**fields)
        key = self.keys.replay_sample_transitions
        return self._sample(key, encode(request), TransitionBatch, wait_s, timeout, pause_s=0.05)

    def _sample(
        self,
        key: str,
        frame: bytes,
        header_type: type[Batch],
        wait_s: float,
        timeout: float | None,
        pause_s: float,
    ) -> tuple[Batch, dict[str, np.ndarray]]:
        """Ask ``key`` until the reply is not ``rate_limited`` or ``wait_s`` has passed
        (``pause_s`` between asks); the last reply."""
        deadline = time.monotonic() + wait_s
        while True:
            header, arrays = decode(self._ask(key, frame, timeout), header_type)
            if not header.error.startswith(RATE_LIMITED) or time.monotonic() >= deadline:
                return header, arrays
            time.sleep(min(pause_s, max(0.0, deadline - time.monotonic())))

    # ------------------------------------------------------------------ status
    def status(self) -> dict[str, Any] | None:
        """The server's JSON status (``None`` when nothing answers in time)."""
        return query_json(self.session, self.keys.replay_status, timeout=self.timeout)

    def close(self) -> None:
        """Send what :meth:`stream` buffered (if replay listens) and undeclare."""
        for stream in self._streams.values():
            stream.flush()
            stream.close()
        self._streams.clear()
