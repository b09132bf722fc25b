"""The replay server: Zenoh queryables in front of durable storage, indexes and samplers.

Threads, each fed by a queue that the Zenoh callbacks fill (callbacks never block):

- *writer*: acknowledged inserts (``replay/insert``) and fire-and-forget batches
  (``replay/stream``); validates, deduplicates by ``(actor_id, seq)``, writes a group, flushes
  and fsyncs once, then acks the group (see :mod:`seasnake.services.replay.storage`);
- *ingest*: trial uploads (``replay/trials``) and paths to ingest (``replay/ingest``);
- *episodes* / *transitions*: sample requests, each gated by its rate limiter.

The status (``replay/status``) is answered in the callback from counters.
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import queue
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import zenoh

from seasnake.common.access_policy import sender_of
from seasnake.common.bus import open_session
from seasnake.common.bus_settings import BusSettings
from seasnake.common.codec import FrameError, decode, encode, require
from seasnake.common.keys import Keys
from seasnake.common.messages.replay import (
    EpisodeBatch,
    EpisodeRequest,
    InsertAck,
    TransitionBatch,
    TransitionRequest,
    TrialUpload,
)
from seasnake.services.replay.index import SampleError, TransitionIndex, TrialIndex
from seasnake.services.replay.ingest import load_paths
from seasnake.services.replay.metrics import RateMeter, Rejections
from seasnake.services.replay.rate_limiter import RateLimiter
from seasnake.services.replay.records import TransitionBlock
from seasnake.services.replay.recovery import RecoveryReport, recover
from seasnake.services.replay.samplers import UniformEpisodeSampler, UniformTransitionSampler
from seasnake.services.replay.seen_keys import SeenKeys
from seasnake.services.replay.settings import ReplaySettings
from seasnake.services.replay.storage import SEGMENT_DIR, TRIAL_DIR, SegmentWriter, TrialFiles
from seasnake.services.replay.validation import validate_batch

if TYPE_CHECKING:
    from seasnake.common.trial_db import Trial

log = logging.getLogger("seasnake.replay")

REQUEST_MAX_BYTES = 1024 * 1024
QUEUE_LIMIT = 4096
INLINE_ITEMS = 256  # episodes or transitions a request may have to be answered in the callback


@dataclass
class _Item:
    """One unit of queued work: a query to answer, or a stream payload (no reply)."""

    payload: bytes
    query: zenoh.Query | None = None
    request: EpisodeRequest | TransitionRequest | None = None
    sender: str | None = None  # identity chunk of the key it came on (None: from the process)


@dataclass
class StoreResult:
    stored: list[str]
    duplicates: list[str]
    errors: list[str]


class ReplayServer:
    """Owns the data directory, the indexes and the bus declarations of one replay service."""

    def __init__(self, settings: ReplaySettings, bus: BusSettings | None = None) -> None:
        self.settings = settings
        self.bus = bus or BusSettings()
        self.keys = Keys(self.bus.namespace)
        self.data_dir = settings.data_dir.resolve()
        self.transitions = TransitionIndex(settings.capacity)
        self.trials = TrialIndex()
        self.transition_limiter = RateLimiter(
            settings.min_transitions, settings.samples_per_insert, settings.spi_error_buffer
        )
        self.episode_limiter = RateLimiter(settings.min_trials)
        self.episode_sampler = UniformEpisodeSampler(settings.max_sample_bytes)
        self.transition_sampler = UniformTransitionSampler(settings.max_sample_bytes)
        self.rejected = Rejections()
        self.insert_meter = RateMeter()
        self.episode_meter = RateMeter()
        self.transition_sample_meter = RateMeter()
        self.duplicates = 0
        self.stored_transitions = 0
        self.unsynced_batches = 0  # fire-and-forget batches flushed to the OS, not yet fsynced
        self.stream_fsyncs = 0  # fsyncs of the stream_fsync_s timer (no ack asked for them)
        self.recovery = RecoveryReport()
        self.ingest_errors: list[str] = []
        self._seen = SeenKeys()
        self._env_specs: dict[str, tuple[Any, ...]] = {}
        self._lock = threading.Lock()
        self._rng = np.random.default_rng()
        self._queues = {
            name: queue.Queue(maxsize=QUEUE_LIMIT)
            for name in ("insert", "ingest", "episodes", "transitions")
        }
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self._declarations: list[Any] = []
        self._session: zenoh.Session | None = None
        self._segments: SegmentWriter | None = None
        self._trial_files: TrialFiles | None = None
        self._started = time.monotonic()

    # ------------------------------------------------------------------ lifecycle
    def start(self, ingest_paths: list[Path] | None = None, allow_unverified: bool = False) -> None:
        """Recover the data directory, then serve on the bus."""
        self.data_dir.mkdir(parents=True, exist_ok=True)
        self.recovery = recover(self.data_dir)
        self._load_recovered(self.recovery)
        log.info("recovered %s", json.dumps(self.recovery.summary()))
        self._segments = SegmentWriter(self.data_dir / SEGMENT_DIR, self.settings.segment_bytes)
        self._trial_files = TrialFiles(self.data_dir / TRIAL_DIR)
        workers = {
            "insert": self._writer_loop,
            "ingest": self._ingest_loop,
            "episodes": lambda: self._sample_loop("episodes"),
            "transitions": lambda: self._sample_loop("transitions"),
        }
        for name, target in workers.items():
            thread = threading.Thread(target=target, name=f"replay-{name}", daemon=True)
            thread.start()
            self._threads.append(thread)
        if ingest_paths:  # the same request `seasnake replay ingest` sends, without a reply
            request = {
                "paths": [str(p) for p in ingest_paths],
                "allow_unverified": allow_unverified,
            }
            self._queues["ingest"].put(_Item(json.dumps(request).encode()))
        self._session = open_session(self.bus)
        session, keys = self._session, self.keys
        routes = {
            keys.replay_insert: self._enqueuer("insert"),
            keys.replay_trials: self._enqueuer("ingest"),
            keys.replay_ingest: self._enqueuer("ingest"),
            keys.replay_sample_episodes: self._sampler(EpisodeRequest, "episodes"),
            keys.replay_sample_transitions: self._sampler(TransitionRequest, "transitions"),
        }
        for key, callback in routes.items():
            self._declarations.append(session.declare_queryable(key, callback, complete=True))
        self._declarations.append(
            session.declare_queryable(keys.replay_status, self._answer_status, complete=True)
        )
        self._declarations.append(session.declare_subscriber(keys.replay_stream, self._on_stream))
        log.info("replay serving on %s/replay (data %s)", keys.prefix, self.data_dir)

    def stop(self) -> None:
        """Stop taking requests, finish queued work, close the segment and the session."""
        for declaration in self._declarations:
            declaration.undeclare()
        self._declarations.clear()
        self._stop.set()
        for thread in self._threads:
            thread.join(timeout=self.settings.sample_timeout_s + 30)
        self._threads.clear()
        if self._segments is not None:
            self._segments.close()
        if self._session is not None:
            self._session.close()
            self._session = None
        log.info("replay stopped")

    def _load_recovered(self, report: RecoveryReport) -> None:
        for block in report.blocks:
            if block.key in self._seen:
                continue
            if self._env_specs.setdefault(block.env_id, _spec(block)) != _spec(block):
                log.warning("recovered batch %s does not match its env's shapes; not indexed",
                            block.key)  # fmt: skip
                self.rejected.add("recovered_bad_shape")
                continue
            self._seen.add(block.key)
            self.transitions.add(block)
            self.stored_transitions += block.count
        # recovered data counts as inserted, so a samples-per-insert budget carries over
        self.transition_limiter.inserted_items(self.transitions.size, self.transitions.size)
        self._index_trials(report.trials)
        report.blocks = []

    # ------------------------------------------------------------------ bus callbacks
    def _enqueuer(self, name: str):
        work = self._queues[name]

        def enqueue(query: zenoh.Query) -> None:
            payload = query.payload.to_bytes() if query.payload is not None else b""
            try:
                work.put_nowait(_Item(payload, query, sender=sender_of(query.key_expr)))
            except queue.Full:
                self.rejected.add("overloaded")
                detail = "the replay server's queue is full; retry later"
                if name == "insert":
                    ack = InsertAck(status="rejected", reason="overloaded", detail=detail)
                    self._reply(_Item(payload, query), str(query.key_expr), encode(ack))
                else:
                    query.reply_err(f"overloaded: {detail}".encode())
                    query.drop()

        return enqueue

    def _sampler(self, message: type[EpisodeRequest] | type[TransitionRequest], name: str):
        """Small sample requests that may proceed at once are answered in the callback (no
        thread hand-off on the latency path); large or rate-limited ones go to their thread."""
        work = self._queues[name]
        serve = self._serve_episodes if name == "episodes" else self._serve_transitions
        limiter = self.episode_limiter if name == "episodes" else self.transition_limiter
        key = (
            self.keys.replay_sample_episodes
            if name == "episodes"
            else (self.keys.replay_sample_transitions)
        )

        def on_query(query: zenoh.Query) -> None:
            item = _Item(query.payload.to_bytes() if query.payload is not None else b"", query)
            try:
                item.request, _ = decode(item.payload, message, max_bytes=REQUEST_MAX_BYTES)
            except FrameError as exc:
                self.rejected.add(exc.reason)
                self._reply(item, key, self._error_reply(name, f"{exc.reason}: {exc.detail}"))
                return
            if _inline_size(item.request) <= INLINE_ITEMS and limiter.try_acquire(
                item.request.count
            ):
                self._reply(item, key, serve(item.request))
                return
            try:
                work.put_nowait(item)
            except queue.Full:
                self.rejected.add("overloaded")
                self._reply(item, key, self._error_reply(name, "overloaded: queue full"))

        return on_query

    @staticmethod
    def _error_reply(name: str, error: str) -> bytes:
        if name == "episodes":
            return encode(EpisodeBatch(error=error))
        return encode(TransitionBatch(actor_id="replay", seq=0, error=error))

    def _on_stream(self, sample: zenoh.Sample) -> None:
        try:
            item = _Item(sample.payload.to_bytes(), sender=sender_of(sample.key_expr))
            self._queues["insert"].put_nowait(item)
        except queue.Full:
            self.rejected.add("overloaded")

    def _answer_status(self, query: zenoh.Query) -> None:
        try:
            query.reply(self.keys.replay_status, json.dumps(self.status()).encode())
        finally:
            query.drop()

    @staticmethod
    def _reply(item: _Item, key: str, payload: bytes) -> None:
        if item.query is None:
            return
        try:
            item.query.reply(key, payload)
        except zenoh.ZError as exc:
            log.warning("reply on %s failed: %s", key, exc)
        finally:
            item.query.drop()

    # ------------------------------------------------------------------ inserts
    def _writer_loop(self) -> None:
        work = self._queues["insert"]
        last_sync = time.monotonic()
        dirty = False  # fire-and-forget data flushed to the OS but not yet fsynced
        while not (self._stop.is_set() and work.empty()):
            group: list[_Item] = []
            with contextlib.suppress(queue.Empty):
                group.append(work.get(timeout=0.05))
            while group and len(group) < self.settings.group_commit_max:
                try:
                    group.append(work.get_nowait())
                except queue.Empty:
                    break
            if group:
                written, synced = self._write_group(group)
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
        assert self._segments is not None
        try:
            self._segments.commit(fsync=fsync)
        except OSError as exc:
            log.error("fsync of the transition segment failed: %s", exc)
            return False
        return True

    def _admit(self, payload: bytes, sender: str | None = None) -> TransitionBlock:
        block = validate_batch(
            payload,
            max_bytes=self.settings.max_frame_bytes,
            max_batch=self.settings.max_batch,
            max_obs_elements=self.settings.max_obs_elements,
        )
        if sender is not None and block.actor_id != sender:  # docs/security.md: binding
            raise FrameError("identity_mismatch", f"actor_id {block.actor_id!r} sent as {sender!r}")
        spec = _spec(block)
        known = self._env_specs.setdefault(block.env_id, spec)
        if known != spec:
            raise FrameError(
                "bad_shape",
                f"env {block.env_id!r} has (obs, action dtype, action) shapes {known}, got {spec}",
            )
        return block

    def _write_group(self, group: list[_Item]) -> tuple[bool, bool]:
        """Write one group; returns (anything written, fsynced). Replies after the commit."""
        assert self._segments is not None
        accepted: list[TransitionBlock] = []
        acks: list[tuple[_Item, InsertAck, TransitionBlock | None]] = []
        for item in group:
            try:
                block = self._admit(item.payload, item.sender)
            except FrameError as exc:
                self.rejected.add(exc.reason)
                ack = InsertAck(status="rejected", reason=exc.reason, detail=exc.detail[:500])
                acks.append((item, ack, None))
                continue
            except Exception:  # a bug on one batch must not stop the writer (and every insert)
                log.exception("internal error while validating a transition batch")
                self.rejected.add("internal_error")
                ack = InsertAck(
                    status="rejected", reason="internal_error", detail="see the replay's log"
                )
                acks.append((item, ack, None))
                continue
            if block.key in self._seen:
                self.duplicates += 1
                ack = InsertAck(status="duplicate", actor_id=block.actor_id, seq=block.seq, count=0)
                acks.append((item, ack, None))
                continue
            self._seen.add(block.key)
            accepted.append(block)
            ack = InsertAck(
                status="stored", actor_id=block.actor_id, seq=block.seq, count=block.count
            )
            acks.append((item, ack, block))
        synced = False
        if accepted:
            must_sync = any(item.query is not None for item, _, block in acks if block)
            try:
                self._segments.write(accepted)
                self._segments.commit(fsync=must_sync)
                synced = must_sync
                self.unsynced_batches = 0 if synced else self.unsynced_batches + len(accepted)
            except OSError as exc:
                log.error("writing %d batches failed: %s", len(accepted), exc)
                for block in accepted:
                    self._seen.discard(block.key)
                self.rejected.add("storage_error")
                failed = InsertAck(status="rejected", reason="storage_error", detail=str(exc))
                acks = [(item, failed if block else ack, None) for item, ack, block in acks]
                accepted = []
            with self._lock:
                for block in accepted:
                    self.transitions.add(block)
            count = sum(block.count for block in accepted)
            self.stored_transitions += count
            self.insert_meter.add(count)
            self.transition_limiter.inserted_items(count, self.transitions.size)
        for item, ack, _ in acks:
            key = str(item.query.key_expr) if item.query is not None else self.keys.replay_insert
            self._reply(item, key, encode(ack))
        return bool(accepted), synced

    # ------------------------------------------------------------------ trials
    def _ingest_loop(self) -> None:
        work = self._queues["ingest"]
        while not (self._stop.is_set() and work.empty()):
            try:
                item = work.get(timeout=0.1)
            except queue.Empty:
                continue
            key = str(item.query.key_expr) if item.query is not None else self.keys.replay_ingest
            if key.startswith(self.keys.replay_trials.removesuffix("*")):
                self._reply(item, key, self._handle_upload(item.payload, item.sender))
            else:
                self._reply(item, key, json.dumps(self._handle_ingest(item.payload)).encode())

    def _handle_upload(self, payload: bytes, sender: str | None = None) -> bytes:
        from seasnake.common.trial_db import TrialDBError, read_trials

        try:
            header, arrays = decode(payload, TrialUpload, max_bytes=self.settings.max_frame_bytes)
            if sender is not None and header.actor_id != sender:  # docs/security.md: binding
                raise FrameError(
                    "identity_mismatch", f"actor_id {header.actor_id!r} sent as {sender!r}"
                )
            data = require(arrays, "mcap", dtype="|u1", shape=(None,))
            trials = list(read_trials(data.tobytes()))
        except FrameError as exc:
            self.rejected.add(exc.reason)
            return encode(InsertAck(status="rejected", reason=exc.reason, detail=exc.detail))
        except TrialDBError as exc:
            self.rejected.add("bad_trials")
            return encode(InsertAck(status="rejected", reason="bad_trials", detail=str(exc)))
        result = self.store_trials(trials)
        if result.errors:
            self.rejected.add("bad_trials")
            return encode(
                InsertAck(
                    status="rejected",
                    actor_id=header.actor_id,
                    seq=header.seq,
                    count=len(result.stored),
                    reason="bad_trials",
                    detail="; ".join(result.errors)[:2000],
                )
            )
        status = "stored" if result.stored or not result.duplicates else "duplicate"
        return encode(
            InsertAck(
                status=status, actor_id=header.actor_id, seq=header.seq, count=len(result.stored)
            )
        )

    def _handle_ingest(self, payload: bytes) -> dict[str, Any]:
        try:
            request = json.loads(payload)
            paths = [Path(p) for p in request["paths"]]
            allow_unverified = bool(request.get("allow_unverified", False))
        except (ValueError, KeyError, TypeError) as exc:
            self.rejected.add("bad_request")
            return {"error": f"bad_request: expected {{'paths': [...]}} ({exc})"}
        loaded = load_paths(paths, allow_unverified=allow_unverified)
        result = self.store_trials(loaded.trials)
        errors = loaded.errors + result.errors
        for error in errors:
            log.warning("ingest: %s", error)
        self.ingest_errors = (self.ingest_errors + errors)[-20:]
        log.info(
            "ingested %d files: %d trials stored, %d duplicates, %d errors",
            loaded.files,
            len(result.stored),
            len(result.duplicates),
            len(errors),
        )
        return {
            "files": loaded.files,
            "stored": result.stored,
            "duplicates": result.duplicates,
            "errors": errors,
        }

    def store_trials(self, trials: list[Trial]) -> StoreResult:
        """Store the trials not seen before (by content) in one new file, then index them."""
        result = StoreResult([], [], [])
        fresh: list[tuple[Trial, str]] = []
        names: set[str] = set()
        for trial in trials:
            digest = trial.content_digest()
            if self.trials.has_digest(digest) or any(d == digest for _, d in fresh):
                result.duplicates.append(trial.name)
            elif self.trials.has_name(trial.name) or trial.name in names:
                result.errors.append(
                    f"trial {trial.name!r}: a different trial with this name is stored"
                )
            else:
                fresh.append((trial, digest))
                names.add(trial.name)
        if fresh:
            assert self._trial_files is not None
            try:
                self._trial_files.write([trial for trial, _ in fresh])
            except (OSError, ValueError) as exc:
                result.errors.append(f"storing {len(fresh)} trials failed: {exc}")
                return result
            self._index_trials([trial for trial, _ in fresh])
            result.stored = [trial.name for trial, _ in fresh]
        return result

    def _index_trials(self, trials: list[Trial]) -> None:
        with self._lock:
            for trial in trials:
                digest = trial.content_digest()
                if not self.trials.has_digest(digest) and not self.trials.has_name(trial.name):
                    self.trials.add(trial, digest)
            size = len(self.trials)
        self.episode_limiter.inserted_items(len(trials), size)

    # ------------------------------------------------------------------ sampling
    def _rng_for(self, seed: int | None) -> np.random.Generator:
        return np.random.default_rng(seed) if seed is not None else self._rng

    def _sample_loop(self, name: str) -> None:
        """Requests that must wait for their rate limiter (or are large): served in order."""
        work = self._queues[name]
        if name == "episodes":
            key, limiter, serve = (
                self.keys.replay_sample_episodes,
                self.episode_limiter,
                self._serve_episodes,
            )
        else:
            key, limiter, serve = (
                self.keys.replay_sample_transitions,
                self.transition_limiter,
                self._serve_transitions,
            )
        while not (self._stop.is_set() and work.empty()):
            try:
                item = work.get(timeout=0.1)
            except queue.Empty:
                continue
            assert item.request is not None
            if limiter.acquire(item.request.count, self.settings.sample_timeout_s):
                self._reply(item, key, serve(item.request))
            else:
                self._reply(item, key, self._error_reply(name, limiter.reason(item.request.count)))

    def _serve_episodes(self, request: EpisodeRequest) -> bytes:
        """An EpisodeBatch frame for an admitted request (``error`` set when it cannot be)."""
        try:
            with self._lock:
                keys = self.episode_sampler.choose(
                    self.trials, request, self._rng_for(request.seed)
                )
                trials = {key.trial: self.trials.get(key.trial) for key in keys}
            sample = self.episode_sampler.cut(trials, keys, request.length)
        except SampleError as exc:
            self.rejected.add("bad_sample")
            return encode(EpisodeBatch(error=f"bad_sample: {exc}"))
        self.episode_meter.add(len(keys))
        header = EpisodeBatch(
            trials=[key.trial for key in keys],
            windows=[key.window for key in keys],
            starts=[key.start for key in keys],
        )
        return encode(header, sample.arrays(request.length))

    def _serve_transitions(self, request: TransitionRequest) -> bytes:
        """A TransitionBatch frame for an admitted request (``error`` set when it cannot be)."""
        header = TransitionBatch(
            actor_id="replay",
            actor_kind=request.actor_kind or "",
            env_id=request.env_id or "",
            seq=self.transition_sample_meter.total,
        )
        try:
            with self._lock:
                arrays = self.transition_sampler.sample(
                    self.transitions, request, self._rng_for(request.seed)
                )
        except SampleError as exc:
            self.rejected.add("bad_sample")
            header.error = f"bad_sample: {exc}"
            return encode(header)
        self.transition_sample_meter.add(request.count)
        return encode(header, arrays)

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
        """The JSON status: sizes, files, rates, rejections, recovery."""
        files, size = self._files()
        episode_rate = self.episode_meter.rate()
        transition_rate = self.transition_sample_meter.rate()
        return {
            "service": "replay",
            "namespace": self.keys.namespace,
            "data_dir": str(self.data_dir),
            "pid": os.getpid(),
            "uptime_s": round(time.monotonic() - self._started, 3),
            "trials": len(self.trials),
            "steps": self.trials.steps,
            "transitions": self.transitions.size,
            "transitions_stored": self.stored_transitions,
            "capacity": self.transitions.capacity,
            "evicted": self.transitions.evicted,
            "files": files,
            "bytes": size,
            "inserts_per_s": round(self.insert_meter.rate(), 3),
            "samples_per_s": round(episode_rate + transition_rate, 3),
            "episode_samples_per_s": round(episode_rate, 3),
            "transition_samples_per_s": round(transition_rate, 3),
            "transitions_inserted": self.insert_meter.total,
            "episodes_sampled": self.episode_meter.total,
            "transitions_sampled": self.transition_sample_meter.total,
            "duplicates": self.duplicates,
            "rejected": self.rejected.snapshot(),
            "rate_limited": self.transition_limiter.limited + self.episode_limiter.limited,
            "ingest_pending": self._queues["ingest"].qsize(),
            "ingest_errors": list(self.ingest_errors),
            "recovery": self.recovery.summary(),
            "durability": {
                "fsyncs": self._segments.fsyncs if self._segments is not None else 0,
                "stream_fsyncs": self.stream_fsyncs,
                "unsynced_batches": self.unsynced_batches,
                "stream_fsync_s": self.settings.stream_fsync_s,
            },
        }


def _spec(block: TransitionBlock) -> tuple[Any, ...]:
    """What must agree across one env's batches: obs shape, action dtype and shape."""
    action = block.arrays["action"]
    return tuple(block.arrays["obs"].shape[1:]), action.dtype.str, tuple(action.shape[1:])


def _inline_size(request: EpisodeRequest | TransitionRequest) -> int:
    """Items a request asks for (an all-windows episode request: count * 6 episodes)."""
    if isinstance(request, EpisodeRequest) and request.window is None:
        return request.count * 6
    return request.count
