"""The insert path: validate, route to a table, deduplicate, group-commit, then acknowledge.

One writer thread takes acknowledged inserts (``replay/insert``) and fire-and-forget batches
(``replay/stream``) from one queue. For each group (up to ``group_commit_max``) it checks every
batch (frame limits, then its table's signature), drops repeats by ``(actor_id, seq)``, writes
the rest to the segment, flushes and fsyncs once if any of them asked for an ack, indexes them
in their tables and only then replies. Fire-and-forget data alone is fsynced by a timer
(``stream_fsync_s``). See :mod:`seasnake.services.replay.storage` for the files.
"""

from __future__ import annotations

import contextlib
import logging
import queue
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import zenoh

from seasnake.common.codec import FrameError, encode
from seasnake.common.messages.replay import InsertAck
from seasnake.services.replay.metrics import Rejections
from seasnake.services.replay.quotas import IdentityBytes, check_magnitude
from seasnake.services.replay.records import TransitionBlock
from seasnake.services.replay.seen_keys import SeenKeys
from seasnake.services.replay.settings import ReplaySettings
from seasnake.services.replay.storage import SegmentWriter
from seasnake.services.replay.tables import Table, Tables
from seasnake.services.replay.validation import validate_batch

log = logging.getLogger("seasnake.replay")


@dataclass
class Work:
    """One unit of queued work: a query to answer, or a stream payload (no reply)."""

    payload: bytes
    query: zenoh.Query | None = None
    request: object | None = None
    #: the identity the bus vouches for (the key's last chunk, once keys carry the sender's id);
    #: ``None``: not known, nothing to check. An insert whose ``actor_id`` differs is refused.
    sender: str | None = None
    #: what the thread that takes it does with it (the trial path's handler of its key)
    route: object | None = None


Reply = Callable[[Work, str, bytes], None]


class InsertWriter:
    """The writer thread's state: the segment, the seen keys and the durability counters."""

    def __init__(
        self,
        settings: ReplaySettings,
        tables: Tables,
        segments: SegmentWriter,
        seen: SeenKeys,
        rejected: Rejections,
        reply: Reply,
        ack_key: str,
    ) -> None:
        self.settings = settings
        self.tables = tables
        self.segments = segments
        self.seen = seen
        self.rejected = rejected
        self.reply = reply
        self.ack_key = ack_key
        self.duplicates = 0
        self.quota = IdentityBytes(settings.identity_bytes)
        self.stored_transitions = 0
        self.unsynced_batches = 0  # fire-and-forget batches flushed to the OS, not yet fsynced
        self.stream_fsyncs = 0  # fsyncs of the stream_fsync_s timer (no ack asked for them)

    def run(self, work: queue.Queue[Work], stop: threading.Event) -> None:
        """Serve ``work`` until ``stop`` is set and the queue is empty."""
        last_sync = time.monotonic()
        dirty = False  # fire-and-forget data flushed to the OS but not yet fsynced
        while not (stop.is_set() and work.empty()):
            group: list[Work] = []
            with contextlib.suppress(queue.Empty):
                group.append(work.get(timeout=0.05))
            while group and len(group) < self.settings.group_commit_max:
                try:
                    group.append(work.get_nowait())
                except queue.Empty:
                    break
            if group:
                written, synced = self.write_group(group)
                dirty = (dirty or written) and not synced
                if synced:
                    last_sync = time.monotonic()
            if dirty and time.monotonic() - last_sync >= self.settings.stream_fsync_s:
                if self._commit(fsync=True):
                    self.unsynced_batches = 0
                    self.stream_fsyncs += 1
                    dirty = False
                last_sync = time.monotonic()  # a failed fsync is retried one interval later

    def _commit(self, fsync: bool) -> bool:
        try:
            self.segments.commit(fsync=fsync)
        except OSError as exc:
            log.error("fsync of the transition segment failed: %s", exc)
            return False
        return True

    def admit(self, payload: bytes, sender: str | None = None) -> tuple[TransitionBlock, Table]:
        """Decode and check one batch: frame limits, the sender's identity (when the bus gives
        one), then its table's signature."""
        block = validate_batch(
            payload,
            max_bytes=self.settings.max_frame_bytes,
            max_batch=self.settings.max_batch,
            max_obs_elements=self.settings.max_obs_elements,
        )
        if sender is not None and block.actor_id != sender:
            raise FrameError("identity_mismatch", f"actor_id {block.actor_id!r} sent as {sender!r}")
        check_magnitude(block, self.settings.max_value_abs)
        table = self.tables.for_insert(block, creator=block.actor_id)
        table.check(block)
        return block, table

    def write_group(self, group: list[Work]) -> tuple[bool, bool]:
        """Write one group; returns (anything written, fsynced). Replies after the commit."""
        accepted: list[tuple[TransitionBlock, Table]] = []
        acks: list[tuple[Work, InsertAck, bool]] = []  # (item, ack, accepted)
        for item in group:
            try:
                block, table = self.admit(item.payload, item.sender)
            except FrameError as exc:
                self.rejected.add(exc.reason)
                ack = InsertAck(status="rejected", reason=exc.reason, detail=exc.detail[:500])
                acks.append((item, ack, False))
                continue
            except Exception:  # a bug on one batch must not stop the writer (and every insert)
                log.exception("internal error while validating a transition batch")
                self.rejected.add("internal_error")
                ack = InsertAck(
                    status="rejected", reason="internal_error", detail="see the replay's log"
                )
                acks.append((item, ack, False))
                continue
            if block.key in self.seen:
                self.duplicates += 1
                ack = InsertAck(status="duplicate", actor_id=block.actor_id, seq=block.seq, count=0)
                acks.append((item, ack, False))
                continue
            try:
                self.quota.reserve(block)
            except FrameError as exc:
                self.rejected.add(exc.reason)
                ack = InsertAck(status="rejected", reason=exc.reason, detail=exc.detail[:500])
                acks.append((item, ack, False))
                continue
            self.seen.add(block.key)
            accepted.append((block, table))
            ack = InsertAck(
                status="stored", actor_id=block.actor_id, seq=block.seq, count=block.count
            )
            acks.append((item, ack, True))
        synced = False
        if accepted:
            must_sync = any(item.query is not None for item, _, stored in acks if stored)
            try:
                self.segments.write([block for block, _ in accepted])
                self.segments.commit(fsync=must_sync)
                synced = must_sync
                self.unsynced_batches = 0 if synced else self.unsynced_batches + len(accepted)
            except OSError as exc:
                log.error("writing %d batches failed: %s", len(accepted), exc)
                for block, _ in accepted:
                    self.seen.discard(block.key)
                    self.quota.release(block)
                self.rejected.add("storage_error")
                failed = InsertAck(status="rejected", reason="storage_error", detail=str(exc))
                acks = [(item, failed if stored else ack, False) for item, ack, stored in acks]
                accepted = []
            for block, table in accepted:
                table.insert([block])
                self.stored_transitions += block.count
        for item, ack, _ in acks:
            key = str(item.query.key_expr) if item.query is not None else self.ack_key
            self.reply(item, key, encode(ack))
        return bool(accepted), synced
