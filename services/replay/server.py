"""The replay server: routes the bus to the tables (:mod:`~seasnake.services.replay.tables`).

It owns the lifecycle (recover the data directory, declare the keys, stop cleanly) and the
routing; the work is done elsewhere:

- inserts (``replay/insert`` acknowledged, ``replay/stream`` fire and forget) go to the writer
  thread (:mod:`~seasnake.services.replay.writer`), which checks each batch against its table's
  signature and group-commits before acking;
- trials (``replay/trials`` uploads, ``replay/ingest`` paths) go to the trial thread, each
  with the handler its key names (:mod:`~seasnake.services.replay.trial_path`: one thread, so
  trial files are written one at a time), and into the episode table;
- sample requests (``replay/sample/episodes``, ``replay/sample/transitions``) go to the table
  their key and request name (the episode table; the transition table of the ``env_id``). A
  small request its rate limiter admits at once is answered in the Zenoh callback (no thread
  hand-off on the latency path); the rest wait, in order, on the table's own thread for at
  most ``sample_timeout_s``.

Zenoh callbacks never block: they only decode, route and enqueue. The status
(``replay/status``) is answered in the callback from counters.
"""

from __future__ import annotations

import json
import logging
import os
import queue
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import zenoh

from seasnake.common.access_policy import sender_of
from seasnake.common.bounded_queue import ByteBoundedQueue
from seasnake.common.bus import connect_with_backoff
from seasnake.common.bus_settings import BusSettings
from seasnake.common.codec import FrameError, Message, decode, encode
from seasnake.common.keys import Keys
from seasnake.common.messages.replay import (
    EpisodeBatch,
    EpisodeRequest,
    InsertAck,
    TransitionBatch,
    TransitionRequest,
)
from seasnake.common.worker_threads import RestartingThread
from seasnake.services.replay.index import SampleError
from seasnake.services.replay.ingest_request import ImportRoot
from seasnake.services.replay.metrics import Rejections
from seasnake.services.replay.rate_limiter import MinSize
from seasnake.services.replay.recovery import RecoveryReport, recover
from seasnake.services.replay.seen_keys import SeenKeys
from seasnake.services.replay.settings import ReplaySettings
from seasnake.services.replay.storage import SEGMENT_DIR, TRIAL_DIR, SegmentWriter, TrialFiles
from seasnake.services.replay.tables import NoTableYet, Table, TableConfig, Tables
from seasnake.services.replay.trial_path import TrialPath
from seasnake.services.replay.writer import InsertWriter, Work

log = logging.getLogger("seasnake.replay")

REQUEST_MAX_BYTES = 1024 * 1024
QUEUE_LIMIT = 4096
INLINE_ITEMS = 256  # episodes or transitions a request may have to be answered in the callback

#: The reply to a sample request that cannot be served, by request type.
ERROR_REPLIES: dict[type[Message], Any] = {
    EpisodeRequest: lambda error: EpisodeBatch(error=error),
    TransitionRequest: lambda error: TransitionBatch(actor_id="replay", seq=0, error=error),
}


def build_tables(settings: ReplaySettings) -> Tables:
    """The tables ``settings`` describe (``ValueError`` for an impossible configuration)."""
    episodes = Table.episodes(
        max_size=settings.trial_steps,
        max_bytes=settings.trial_bytes,
        rate_limiter=MinSize(settings.min_trials),
        max_sample_bytes=settings.max_sample_bytes,
    )
    defaults = TableConfig(
        name="",
        max_size=settings.capacity,
        max_bytes=settings.table_bytes,
        min_size_to_sample=settings.min_transitions,
        samples_per_insert=settings.samples_per_insert,
        error_buffer=settings.spi_error_buffer,
        signature="env" if settings.signature_from_env else "first_batch",
    )
    defaults.rate_limiter()  # validates the default limiter's arguments now, not at first insert
    return Tables(
        episodes,
        defaults,
        list(settings.tables),
        max_tables=settings.max_tables,
        tables_per_identity=settings.tables_per_identity,
        env_ids=settings.env_ids,
        signature_from_env=settings.signature_from_env,
        max_sample_bytes=settings.max_sample_bytes,
    )


def _payload_bytes(work: Work) -> int:
    return len(work.payload)


@dataclass(frozen=True)
class TrialRoute:
    """What the trial thread does with a request of one key, and its answer when that fails."""

    handle: Callable[[Work], bytes]
    internal_error: bytes


class ReplayServer:
    """Owns the data directory, the tables and the bus declarations of one replay service."""

    def __init__(self, settings: ReplaySettings, bus: BusSettings | None = None) -> None:
        self.settings = settings
        self.bus = bus or BusSettings()
        self.keys = Keys(self.bus.namespace)
        self.data_dir = settings.data_dir.resolve()
        self.tables = build_tables(settings)
        self.rejected = Rejections()
        self.recovery = RecoveryReport()
        self.waited_for_a_table = 0  # rate-limited replies to requests naming no table yet
        self._seen = SeenKeys()
        # bounded in bytes too: 4,096 queued frames of 16 MiB would be 64 GiB
        self._writes: queue.Queue[Work] = ByteBoundedQueue(
            QUEUE_LIMIT, settings.queue_max_bytes, _payload_bytes
        )
        self._trial_work: queue.Queue[Work] = ByteBoundedQueue(
            QUEUE_LIMIT, settings.queue_max_bytes, _payload_bytes
        )
        self._waiting: dict[str, queue.Queue[Work]] = {}  # per table: rate-limited or large
        self._waiting_lock = threading.Lock()
        self._rngs: dict[str, np.random.Generator] = {}
        self._stop = threading.Event()
        self._threads: list[RestartingThread] = []
        self.import_root = ImportRoot(settings.import_root)
        self._declarations: list[Any] = []
        self._session: zenoh.Session | None = None
        self.writer: InsertWriter | None = None
        self.trial_path: TrialPath | None = None
        self._started = time.monotonic()

    # ------------------------------------------------------------------ lifecycle
    def start(
        self,
        ingest_paths: list[Path] | None = None,
        allow_unverified: bool = False,
        stop: threading.Event | None = None,
    ) -> bool:
        """Recover the data directory, then serve on the bus (retrying the router for
        ``connect_timeout_s``: ``ConnectTimeout`` after it); ``False`` if ``stop`` was set
        while waiting for the router."""
        self.data_dir.mkdir(parents=True, exist_ok=True)
        self.recovery = recover(self.data_dir)
        segments = SegmentWriter(self.data_dir / SEGMENT_DIR, self.settings.segment_bytes)
        self.writer = InsertWriter(
            self.settings, self.tables, segments, self._seen, self.rejected, self._reply,
            self.keys.replay_insert,
        )  # fmt: skip
        self.trial_path = TrialPath(
            self.tables.episodes,
            TrialFiles(self.data_dir / TRIAL_DIR),
            self.rejected,
            self.settings.max_frame_bytes,
        )
        self._load_recovered(self.recovery)
        log.info("recovered %s", json.dumps(self.recovery.summary()))
        self._spawn("writer", lambda: self.writer.run(self._writes, self._stop))
        uploads = TrialRoute(
            self._upload,
            encode(InsertAck(status="rejected", reason="internal_error", detail="see log")),
        )
        ingests = TrialRoute(self._ingest, b'{"error": "internal_error: see the server log"}')
        self._spawn("ingest", self._trial_loop)
        if ingest_paths:  # the same request `seasnake replay ingest` sends, without a reply
            request = {
                "paths": [str(p) for p in ingest_paths],
                "allow_unverified": allow_unverified,
            }
            self._trial_work.put(Work(json.dumps(request).encode(), route=ingests))
        self._session = connect_with_backoff(
            self.bus, stop or threading.Event(), "replay", timeout_s=self.settings.connect_timeout_s
        )
        if self._session is None:
            return False
        session, keys = self._session, self.keys
        routes = {
            keys.replay_insert: self._enqueuer(self._writes, acked=True),
            keys.replay_trials: self._enqueuer(self._trial_work, route=uploads),
            keys.replay_ingest: self._enqueuer(self._trial_work, route=ingests),
            keys.replay_sample_episodes: self._sampler(
                EpisodeRequest, keys.replay_sample_episodes, lambda _: self.tables.episodes
            ),
            keys.replay_sample_transitions: self._sampler(
                TransitionRequest, keys.replay_sample_transitions, self.tables.for_sample
            ),
            keys.replay_status: self._answer_status,
        }
        # the status goes last: a client that got a status finds every other key served
        self._declarations.append(session.declare_subscriber(keys.replay_stream, self._on_stream))
        for key, callback in routes.items():
            self._declarations.append(session.declare_queryable(key, callback, complete=True))
        log.info("replay serving on %s/replay (data %s)", keys.prefix, self.data_dir)
        return True

    def _spawn(self, name: str, target: Any) -> None:
        """A worker thread that is restarted (and counted) if a bug kills it."""
        thread = RestartingThread(f"replay-{name}", target, self._stop)
        thread.start()
        self._threads.append(thread)

    def stop(self) -> None:
        """Stop taking requests, finish queued work, close the segment and the session."""
        for declaration in self._declarations:
            declaration.undeclare()
        self._declarations.clear()
        self._stop.set()
        for thread in self._threads:
            thread.join(timeout=self.settings.sample_timeout_s + 30)
        self._threads.clear()
        if self.writer is not None:
            self.writer.segments.close()
        if self._session is not None:
            self._session.close()
            self._session = None
        log.info("replay stopped")

    def _load_recovered(self, report: RecoveryReport) -> None:
        """Index what recovery read back; a batch its table's signature refuses stays on disk
        but is not sampled (counted ``recovered_<reason>``)."""
        assert self.writer is not None and self.trial_path is not None
        for block in report.blocks:
            if block.key in self._seen:
                continue
            try:
                table = self.tables.for_insert(block)
                table.check(block)
            except FrameError as exc:
                log.warning("recovered batch %s not indexed: %s", block.key, exc)
                self.rejected.add(f"recovered_{exc.reason}")
                continue
            self._seen.add(block.key)
            table.insert([block])
            self.writer.quota.add(block)
            self.writer.stored_transitions += block.count
        self.trial_path.index_recovered(report.trials)
        report.blocks = []

    # ------------------------------------------------------------------ bus callbacks
    def _enqueuer(
        self, work: queue.Queue[Work], acked: bool = False, route: TrialRoute | None = None
    ):
        def enqueue(query: zenoh.Query) -> None:
            payload = query.payload.to_bytes() if query.payload is not None else b""
            item = Work(payload, query, sender=sender_of(query.key_expr), route=route)
            try:
                work.put_nowait(item)
            except queue.Full:
                self.rejected.add("overloaded")
                detail = "the replay server's queue is full; retry later"
                if acked:
                    ack = InsertAck(status="rejected", reason="overloaded", detail=detail)
                    self._reply(item, str(query.key_expr), encode(ack))
                else:
                    query.reply_err(f"overloaded: {detail}".encode())
                    query.drop()

        return enqueue

    def _sampler(self, message: type[Message], key: str, table_for: Callable[[Any], Table]):
        """Decode a sample request of ``key`` and route it to its table (``table_for``)."""
        error_reply = ERROR_REPLIES[message]

        def on_query(query: zenoh.Query) -> None:
            item = Work(query.payload.to_bytes() if query.payload is not None else b"", query)
            try:
                route(item)
            except Exception:  # a bug on one request: logged, counted, answered
                log.exception("internal error on a %s request", key)
                self.rejected.add("internal_error")
                self._reply(item, key, encode(error_reply("internal_error: see the server log")))

        def route(item: Work) -> None:
            try:
                item.request, _ = decode(item.payload, message, max_bytes=REQUEST_MAX_BYTES)
                table = table_for(item.request)
            except FrameError as exc:
                self.rejected.add(exc.reason)
                self._reply(item, key, encode(error_reply(f"{exc.reason}: {exc.detail}")))
                return
            except NoTableYet as exc:
                self.waited_for_a_table += 1
                self._reply(item, key, encode(error_reply(str(exc))))
                return
            except SampleError as exc:
                self.rejected.add("bad_sample")
                self._reply(item, key, encode(error_reply(f"bad_sample: {exc}")))
                return
            count = table.items(item.request)
            if count <= INLINE_ITEMS and table.rate_limiter.try_acquire(count):
                self._reply(item, key, self._serve(table, item.request))
                return
            try:
                self._waiting_queue(table, key).put_nowait(item)
            except queue.Full:
                self.rejected.add("overloaded")
                self._reply(item, key, encode(error_reply("overloaded: queue full")))

        return on_query

    def _on_stream(self, sample: zenoh.Sample) -> None:
        try:
            item = Work(sample.payload.to_bytes(), sender=sender_of(sample.key_expr))
            self._writes.put_nowait(item)
        except queue.Full:
            self.rejected.add("overloaded")

    def _answer_status(self, query: zenoh.Query) -> None:
        try:
            query.reply(self.keys.replay_status, json.dumps(self.status()).encode())
        except Exception:  # a bug in the status must not go unnoticed, nor hang the asker
            log.exception("internal error while answering the status")
            self.rejected.add("internal_error")
        finally:
            query.drop()

    @staticmethod
    def _reply(item: Work, key: str, payload: bytes) -> None:
        if item.query is None:
            return
        try:
            item.query.reply(key, payload)
        except zenoh.ZError as exc:
            log.warning("reply on %s failed: %s", key, exc)
        finally:
            item.query.drop()

    # ------------------------------------------------------------------ trials
    def _trial_loop(self) -> None:
        """Trial requests in order, each to the handler its key chose (:class:`TrialRoute`)."""
        while not (self._stop.is_set() and self._trial_work.empty()):
            try:
                item = self._trial_work.get(timeout=0.1)
            except queue.Empty:
                continue
            key = str(item.query.key_expr) if item.query is not None else self.keys.replay_ingest
            route: TrialRoute = item.route  # type: ignore[assignment]
            try:
                self._reply(item, key, route.handle(item))
            except Exception:  # a bug on one request must not end the thread: counted
                log.exception("internal error on a %s request", key)
                self.rejected.add("internal_error")
                self._reply(item, key, route.internal_error)

    def _upload(self, item: Work) -> bytes:
        """The ack of a ``replay/trials/<actor_id>`` upload."""
        assert self.trial_path is not None
        return self.trial_path.handle_upload(item.payload, item.sender)

    def _ingest(self, item: Work) -> bytes:
        """The JSON report of a ``replay/ingest`` request: one from the bus stays below the
        import root; only the operator's ``--ingest`` paths at start (no query) are read where
        they are."""
        assert self.trial_path is not None
        root = self.import_root if item.query is not None else None
        return json.dumps(self.trial_path.handle_ingest(item.payload, root)).encode()

    # ------------------------------------------------------------------ sampling
    def _serve(self, table: Table, request: Any) -> bytes:
        """The reply frame of an admitted request."""
        seed = getattr(request, "seed", None)
        rng = np.random.default_rng(seed) if seed is not None else self._rng(table)
        header, arrays = table.sample(request, rng)
        if getattr(header, "error", ""):
            self.rejected.add("bad_sample")
        return encode(header, arrays)

    def _rng(self, table: Table) -> np.random.Generator:
        # one generator per table: its use is serialised by the table's lock
        return self._rngs.setdefault(table.name, np.random.default_rng())

    def _waiting_queue(self, table: Table, key: str) -> queue.Queue[Work]:
        """The queue of ``table``'s waiting requests (its thread starts with the first)."""
        with self._waiting_lock:
            work = self._waiting.get(table.name)
            if work is None:
                work = self._waiting[table.name] = queue.Queue(maxsize=QUEUE_LIMIT)
                self._spawn(f"sample-{table.kind}", lambda: self._sample_loop(table, key, work))
            return work

    def _sample_loop(self, table: Table, key: str, work: queue.Queue[Work]) -> None:
        """Requests that must wait for the table's rate limiter (or are large), in order."""
        while not (self._stop.is_set() and work.empty()):
            try:
                item = work.get(timeout=0.1)
            except queue.Empty:
                continue
            try:
                count = table.items(item.request)  # type: ignore[arg-type]
                if table.rate_limiter.acquire(count, self.settings.sample_timeout_s):
                    self._reply(item, key, self._serve(table, item.request))
                else:
                    error = table.error_reply(table.rate_limiter.reason(count))
                    self._reply(item, key, encode(error))
            except Exception:  # a bug on one request must not end the thread: counted
                log.exception("internal error on a %s request", key)
                self.rejected.add("internal_error")
                self._reply(item, key, encode(table.error_reply("internal_error: see the log")))

    # ------------------------------------------------------------------ status
    def _files(self) -> tuple[int, int]:
        count = size = 0
        for sub in (SEGMENT_DIR, TRIAL_DIR):
            directory = self.data_dir / sub
            if directory.is_dir():
                for path in directory.glob("*.mcap"):
                    count += 1
                    size += path.stat().st_size
        return count, size

    def status(self) -> dict[str, Any]:
        """The JSON status: totals over the tables, each table's own, files, recovery."""
        files, size = self._files()
        episodes = self.tables.episodes
        transition_tables = self.tables.transition_tables()
        writer = self.writer
        episode_rate = episodes.sample_meter.rate()
        transition_rate = sum(t.sample_meter.rate() for t in transition_tables)
        return {
            "service": "replay",
            "namespace": self.keys.namespace,
            "data_dir": str(self.data_dir),
            "pid": os.getpid(),
            "uptime_s": round(time.monotonic() - self._started, 3),
            "trials": episodes.size,
            "steps": episodes.store.index.steps,
            "transitions": sum(t.size for t in transition_tables),
            "transitions_stored": writer.stored_transitions if writer else 0,
            "capacity": sum(t.capacity for t in transition_tables),
            "evicted": sum(t.store.evicted for t in transition_tables),
            "files": files,
            "bytes": size,
            "inserts_per_s": round(sum(t.insert_meter.rate() for t in transition_tables), 3),
            "samples_per_s": round(episode_rate + transition_rate, 3),
            "episode_samples_per_s": round(episode_rate, 3),
            "transition_samples_per_s": round(transition_rate, 3),
            "transitions_inserted": sum(t.insert_meter.total for t in transition_tables),
            "episodes_sampled": episodes.sample_meter.total,
            "transitions_sampled": sum(t.sample_meter.total for t in transition_tables),
            "duplicates": writer.duplicates if writer else 0,
            "rejected": self.rejected.snapshot(),
            "rate_limited": sum(t.rate_limiter.limited for t in self.tables.all())
            + self.waited_for_a_table,
            "ingest_pending": self._trial_work.qsize(),
            "ingest_by_path": self.import_root.enabled,
            "threads": {t.name: t.status() for t in self._threads},
            "ingest_errors": list(self.trial_path.ingest_errors) if self.trial_path else [],
            "recovery": self.recovery.summary(),
            "durability": {
                "fsyncs": writer.segments.fsyncs if writer else 0,
                "stream_fsyncs": writer.stream_fsyncs if writer else 0,
                "unsynced_batches": writer.unsynced_batches if writer else 0,
                "stream_fsync_s": self.settings.stream_fsync_s,
            },
            "tables": {table.name: table.status() for table in self.tables.all()},
            "quotas": {
                "identity_bytes": writer.quota.status() if writer else None,
                "tables_created": dict(self.tables.created_by),
                "tables_per_identity": self.settings.tables_per_identity,
                "max_value_abs": self.settings.max_value_abs,
                "segment_bytes": self.settings.segment_bytes,
            },
        }
