"""The learner service: the A3C global network behind the bus.

Data flow (one process)::

    Zenoh threads                          learner thread (``run``)
    gradients sub --frame--> bounded queue --> decode, check, Adam step --> publish weights
    status / weights queryables <-- snapshot under a lock                --> checkpoints, TB
    liveliness sub (actors) --> registry

Zenoh's callbacks only copy a frame into the queue (a full queue drops and counts it as
``queue_full``), so packets are applied one at a time, in arrival order, by a single thread, and
a flood costs a counter, not memory. Everything a status query reads is guarded by one lock that
the learner thread holds only for the length of one Adam step.
"""

from __future__ import annotations

import json
import logging
import os
import queue
import signal
import sys
import threading
import time
import uuid
from pathlib import Path
from typing import Any

import torch
import zenoh

from seasnake.common.access_policy import sender_of
from seasnake.common.bus import open_session
from seasnake.common.bus_settings import BusSettings
from seasnake.common.checkpoints import (
    CheckpointError,
    checkpoint_name,
    list_checkpoints,
    load_checkpoint,
    prune_checkpoints,
    save_checkpoint,
)
from seasnake.common.codec import FrameError, decode, encode
from seasnake.common.keys import Keys
from seasnake.common.messages.learner import GradientPacket, WeightsMessage
from seasnake.common.roles import Learner, Saveable
from seasnake.services.learner.actor_registry import ActorRegistry
from seasnake.services.learner.apply import GradientApplier, ModelMismatchError, Rejected
from seasnake.services.learner.settings import LearnerSettings
from seasnake.services.learner.status import LearnerStats

log = logging.getLogger("seasnake.learner")

TICK_S = 0.5
COALESCE_MAX = 32  # with a backlog, publish at least every this many updates


class RouterUnreachableError(ConnectionError):
    """No Zenoh router answered at the configured endpoints within the connect timeout."""


class LearnerService(Learner, Saveable):
    """One learner: owns the weights, applies gradients from the bus, answers status.

    Usage::

        service = LearnerService(LearnerSettings(checkpoint_dir=Path("runs/ckpt")))
        service.resume()          # restore(checkpoint_dir): the newest checkpoint, if any
        service.run()             # step() until service.stop() (e.g. from a signal handler)
    """

    def __init__(self, settings: LearnerSettings, bus: BusSettings | None = None) -> None:
        self.settings = settings
        self.bus = bus or BusSettings()
        self.keys = Keys(self.bus.namespace)
        self.spec = settings.model_spec()
        self.applier = self._new_applier()
        self.stats = LearnerStats()
        self.actors = ActorRegistry()
        self.resumed_from: Path | None = None
        self.learner_id = uuid.uuid4().hex[:16]  # this run; actors see restarts through it
        self._lock = threading.Lock()
        # (frame, sender): sender is the identity chunk of the key it came on (None in-process)
        self._queue: queue.Queue[tuple[bytes, str | None]] = queue.Queue(
            maxsize=settings.queue_size
        )
        self._stop = threading.Event()
        self._weights_cache: tuple[int, bytes] | None = None
        self._published_version = -1
        self._last_checkpoint_version: int | None = None
        self._last_checkpoint_mono = time.monotonic()
        self._tensorboard: Any = None
        self._tensorboard_next = 0.0
        self._next_tick = 0.0
        self._publisher: zenoh.Publisher | None = None  # set while running
        self._queued_bytes = 0

    def _new_applier(self) -> GradientApplier:
        s = self.settings
        return GradientApplier(
            self.spec,
            lr=s.lr,
            eps=s.adam_eps,
            max_grad_norm=s.max_grad_norm,
            max_staleness=s.max_staleness,
            seed=s.seed,
        )

    # lifecycle -----------------------------------------------------------------------------
    def resume(self) -> Path | None:
        """Restore from ``checkpoint_dir`` (if set); return the checkpoint used."""
        if self.settings.checkpoint_dir is not None:
            self.restore(Path(self.settings.checkpoint_dir))
        return self.resumed_from

    def restore(self, directory: Path) -> bool:
        """Load the newest loadable checkpoint in ``directory``; ``False`` when there is none.

        Unloadable files are set aside as ``*.corrupt`` with a warning and the next older one is
        tried; a checkpoint of another network raises :class:`ModelMismatchError`.
        """
        for path in reversed(list_checkpoints(directory)):
            try:
                payload = load_checkpoint(path)
                applier = self._new_applier()
                applier.restore(payload)
            except ModelMismatchError as exc:
                raise ModelMismatchError(f"{path}: {exc}") from None
            except (CheckpointError, ValueError, RuntimeError, KeyError, TypeError) as exc:
                self._quarantine(path, str(exc).splitlines()[0])
                continue
            with self._lock:
                self.applier = applier
                self.stats.restore(payload["counters"])
                self.stats.checkpoint.update(
                    path=str(path),
                    time=float(payload.get("saved_at", 0.0)),
                    version=applier.version,
                )
            self._last_checkpoint_version = applier.version
            self.resumed_from = path
            log.info("resumed from %s at version %d", path, applier.version)
            return True
        return False

    def _quarantine(self, path: Path, reason: str) -> None:
        """Set an unloadable checkpoint aside (``*.corrupt``) so it is neither used nor kept in
        place of a good one."""
        target = path.with_name(path.name + ".corrupt")
        try:
            path.replace(target)
        except OSError as exc:
            log.warning(
                "unloadable checkpoint %s (%s); cannot move it aside: %s", path, reason, exc
            )
            return
        log.warning("unloadable checkpoint set aside as %s: %s", target, reason)

    def stop(self) -> None:
        """Ask :meth:`run` to finish (safe from signal handlers and other threads)."""
        self._stop.set()

    def run(self, num_steps: int | None = None) -> None:
        """Serve until :meth:`stop` (or ``num_steps`` steps); then write a final checkpoint and
        close the session."""
        session = self._connect()
        declared: list[Any] = []
        try:
            self._publisher = session.declare_publisher(self.keys.learner_weights)
            declared.append(self._publisher)
            declared.append(
                session.declare_subscriber(self.keys.learner_gradients, self._on_gradient)
            )
            declared.append(
                session.liveliness().declare_subscriber(
                    self.keys.actors_alive_all, self._on_liveliness, history=True
                )
            )
            declared.append(
                session.declare_queryable(self.keys.learner_weights, self._on_weights_query)
            )
            # Last: a status answer means the learner is ready (its subscriptions are routed).
            declared.append(session.declare_queryable(self.keys.learner_status, self._on_status))
            log.info(
                "learner up: namespace %s, %d parameters, version %d, connect %s",
                self.bus.namespace,
                self.applier.num_params,
                self.applier.version,
                ",".join(self.bus.zenoh_connect),
            )
            self._publish()
            steps = 0
            while not self._stop.is_set() and (num_steps is None or steps < num_steps):
                self.step()
                steps += 1
        finally:
            for entity in reversed(declared):
                entity.undeclare()
            self._publisher = None
            self._checkpoint(force=True)
            if self._tensorboard is not None:
                self._tensorboard.close()
            session.close()
            log.info("learner stopped at version %d", self.applier.version)

    def _connect(self) -> zenoh.Session:
        """Open the session, retrying while the router is not up yet (deployments start in any
        order); raise :class:`RouterUnreachableError` after ``connect_timeout_s``."""
        deadline = time.monotonic() + self.settings.connect_timeout_s
        while True:
            try:
                return open_session(self.bus)
            except zenoh.ZError as exc:
                if time.monotonic() >= deadline or self._stop.is_set():
                    raise RouterUnreachableError(
                        f"cannot reach the Zenoh router at {','.join(self.bus.zenoh_connect)} "
                        f"({str(exc).split(' at ')[0]}); start one (e.g. `seasnake up`) or set "
                        "SEASNAKE_ZENOH_CONNECT / --connect"
                    ) from None
                log.warning("router not reachable yet, retrying: %s", str(exc).split(" at ")[0])
                self._stop.wait(0.5)

    def step(self) -> None:
        """Apply the next queued gradient (waiting up to a tick for one), then do what is due:
        publish when idle, sample the update rate, checkpoint, log scalars."""
        item = self._take(timeout=TICK_S / 2)
        if item is not None:
            self._handle_safely(item)
        if self._queue.empty() and self.applier.version != self._published_version:
            self._publish()  # idle: the newest weights always go out
        now = time.monotonic()
        if now >= self._next_tick:
            self._next_tick = now + TICK_S
            self._tick(now)

    def _tick(self, now: float) -> None:
        with self._lock:
            self.stats.mark_rate(self.stats.applied)
        self._checkpoint()
        self._log_tensorboard(now)

    # gradients -----------------------------------------------------------------------------
    def _handle(self, frame: bytes, sender: str | None = None) -> None:
        """Decode, check and apply one frame; count every outcome."""
        try:
            packet, arrays = decode(frame, GradientPacket, max_bytes=self.settings.max_frame_bytes)
        except FrameError as exc:
            with self._lock:
                self.stats.reject(exc.reason, exc.detail)
            return
        if sender is not None and sender != packet.actor_id:  # docs/security.md: binding
            with self._lock:
                self.stats.reject(
                    "identity_mismatch", f"actor_id {packet.actor_id!r} sent as {sender!r}"
                )
            return
        with self._lock:
            try:
                applied = self.applier.apply(packet, arrays)
            except Rejected as exc:
                self.stats.reject(exc.reason, exc.detail)
                self.actors.packet(packet, applied=False)
                return
            now = time.time()
            self.stats.record_applied(packet, applied.lag, applied.grad_norm, applied.clipped, now)
            self.actors.packet(packet, applied=True, now=now)
        self._maybe_publish()
        every = self.settings.checkpoint_every_updates
        if every and applied.version - (self._last_checkpoint_version or 0) >= every:
            self._checkpoint()

    def _handle_safely(self, item: tuple[bytes, str | None]) -> None:
        try:
            self._handle(*item)
        except Exception:  # a bug on one packet must not stop training: logged and counted
            log.exception("internal error while handling a gradient frame")
            with self._lock:
                self.stats.reject("internal_error", "see the learner's log")

    def process_pending(self) -> int:
        """Apply every queued frame now (for in-process use and benchmarks); return the count."""
        count = 0
        while (item := self._take(timeout=0)) is not None:
            self._handle_safely(item)
            count += 1
        return count

    def submit(self, frame: bytes, sender: str | None = None) -> bool:
        """Queue one frame as the bus callback does; ``False`` (and counted) when the queue is
        full, by count (``queue_size``) or by bytes (``queue_max_bytes``)."""
        size = len(frame)
        with self._lock:
            self.stats.received += 1
            if self._queued_bytes + size > self.settings.queue_max_bytes:
                self.stats.reject("queue_full", "the learner's queue is over its byte budget")
                return False
            self._queued_bytes += size
        try:
            self._queue.put_nowait((frame, sender))
        except queue.Full:
            with self._lock:
                self._queued_bytes -= size
                self.stats.reject("queue_full", "the learner's queue is full")
            return False
        return True

    def _take(self, timeout: float | None) -> tuple[bytes, str | None] | None:
        """The next queued (frame, sender) (``None`` when none came within ``timeout``)."""
        try:
            item = self._queue.get(timeout=timeout) if timeout else self._queue.get_nowait()
        except queue.Empty:
            return None
        with self._lock:
            self._queued_bytes -= len(item[0])
        return item

    def _on_gradient(self, sample: zenoh.Sample) -> None:
        if len(sample.payload) > self.settings.max_frame_bytes:  # refuse before copying it
            with self._lock:
                self.stats.received += 1
                self.stats.reject("too_large", f"{len(sample.payload)} bytes")
            return
        self.submit(sample.payload.to_bytes(), sender=sender_of(sample.key_expr))

    # weights -------------------------------------------------------------------------------
    def _weights_frame(self, version: int, params: Any) -> bytes:
        message = WeightsMessage(version=version, model=self.spec, learner_id=self.learner_id)
        return encode(message, {"params": params})

    def _maybe_publish(self) -> None:
        """Publish after every ``publish_every`` updates, deferring while a backlog drains."""
        s = self.settings
        behind = self.applier.version - self._published_version
        if behind < s.publish_every:
            return
        if s.coalesce_publish and behind < COALESCE_MAX and not self._queue.empty():
            return  # more updates are about to follow; actors only want the newest
        self._publish()

    def _publish(self) -> None:
        """Publish the current weights (learner thread only: it is the only writer)."""
        if self._publisher is None:
            return
        version = self.applier.version
        frame = self._weights_frame(version, self.applier.theta.detach().numpy())
        self._publisher.put(frame)
        self._published_version = version
        with self._lock:
            self._weights_cache = (version, frame)
            self.stats.weights_published += 1

    def _on_weights_query(self, query: zenoh.Query) -> None:
        with self._lock:
            cached = self._weights_cache
            version = self.applier.version
            params = None if cached and cached[0] == version else self.applier.params()
        frame = cached[1] if params is None and cached else self._weights_frame(version, params)
        query.reply(self.keys.learner_weights, frame)

    # status --------------------------------------------------------------------------------
    def status(self) -> dict[str, Any]:
        """The status document (see :mod:`seasnake.services.learner.status`)."""
        with self._lock:
            doc = self.stats.document(
                version=self.applier.version,
                max_staleness=self.applier.max_staleness,
                queued=self._queue.qsize(),
                queue_size=self.settings.queue_size,
                actors=self.actors.snapshot(),
                config=self.settings.model_dump(mode="json"),
                extra={
                    "namespace": self.bus.namespace,
                    "learner_id": self.learner_id,
                    "num_params": self.applier.num_params,
                    "model": self.spec.model_dump(mode="json"),
                    "resumed_from": str(self.resumed_from) if self.resumed_from else None,
                    "pid": os.getpid(),
                },
            )
            doc["gradients"]["queued_bytes"] = self._queued_bytes
        return doc

    def _on_status(self, query: zenoh.Query) -> None:
        body = json.dumps(self.status()).encode()
        query.reply(query.key_expr, body, encoding=zenoh.Encoding.APPLICATION_JSON)

    # actors --------------------------------------------------------------------------------
    def _on_liveliness(self, sample: zenoh.Sample) -> None:
        actor_id = str(sample.key_expr).rsplit("/", 1)[-1]
        with self._lock:
            if sample.kind == zenoh.SampleKind.PUT:
                self.actors.joined(actor_id)
            else:
                self.actors.left(actor_id)

    # checkpoints and logs ------------------------------------------------------------------
    def _checkpoint(self, force: bool = False) -> Path | None:
        """Write a checkpoint when due (or, with ``force``, whenever something is new)."""
        s = self.settings
        if s.checkpoint_dir is None:
            return None
        version = self.applier.version
        if version == self._last_checkpoint_version:
            return None
        since = version - (self._last_checkpoint_version or 0)
        elapsed = time.monotonic() - self._last_checkpoint_mono
        due = (
            force
            or (s.checkpoint_every_updates and since >= s.checkpoint_every_updates)
            or (s.checkpoint_every_s and elapsed >= s.checkpoint_every_s)
        )
        if not due:
            return None
        try:
            return self.save(Path(s.checkpoint_dir))
        except OSError as exc:
            log.error("checkpoint to %s failed: %s", s.checkpoint_dir, exc)
            with self._lock:
                self.stats.checkpoint_failed(f"{s.checkpoint_dir}: {exc}")
            self._last_checkpoint_mono = time.monotonic()
            return None

    def save(self, directory: Path) -> Path:
        """Checkpoint now into ``directory`` (learner thread, or while not running); keep the
        newest ``keep_checkpoints``. Raises ``OSError`` when the directory is unusable."""
        version = self.applier.version
        with self._lock:
            counters = self.stats.counters()
        counters["seen_sequences"] = self.applier.seen.state_dict()
        path = Path(directory) / checkpoint_name(version)
        save_checkpoint(
            path,
            model=self.applier.synced_model(),
            optimizer=self.applier.optimizer,
            version=version,
            counters=counters,
        )
        prune_checkpoints(directory, self.settings.keep_checkpoints)
        self._last_checkpoint_version = version
        self._last_checkpoint_mono = time.monotonic()
        with self._lock:
            self.stats.checkpoint.update(path=str(path), time=time.time(), version=version)
        log.info("checkpoint %s", path)
        return path

    def _log_tensorboard(self, now: float) -> None:
        if self.settings.tensorboard_dir is None:
            return
        if self._tensorboard is None:
            from torch.utils.tensorboard import SummaryWriter

            self._tensorboard = SummaryWriter(log_dir=str(self.settings.tensorboard_dir))
        if now < self._tensorboard_next:
            return
        self._tensorboard_next = now + self.settings.tensorboard_every_s
        doc = self.status()
        step = doc["version"]
        scalars = {
            "learner/updates_per_s": doc["updates_per_s"],
            "learner/received": doc["gradients"]["received"],
            "learner/rejected": doc["gradients"]["rejected_total"],
            "learner/staleness_mean": doc["staleness"]["mean"],
            "learner/latency_ms_p50": doc["latency_ms"]["p50"],
            "learner/latency_ms_p99": doc["latency_ms"]["p99"],
            "learner/grad_norm": doc["grad_norm"]["mean"],
            "learner/actors_alive": doc["actors_alive"],
            "train/mean_episode_return": doc["mean_episode_return"],
            "train/env_steps": doc["env_steps"],
            "loss/policy": doc["losses"]["policy"],
            "loss/value": doc["losses"]["value"],
            "loss/entropy": doc["losses"]["entropy"],
        }
        for tag, value in scalars.items():
            if value is not None:
                self._tensorboard.add_scalar(tag, value, step)
        self._tensorboard.flush()


def run_learner(settings: LearnerSettings, bus: BusSettings | None = None) -> LearnerService:
    """Run a learner in this process until SIGTERM or SIGINT (then checkpoint and exit)."""
    torch.set_num_threads(1)
    # Frames are handed from Zenoh's threads to the learner thread; a short GIL switch interval
    # keeps that hand-off from adding up to the default 5 ms to a packet's latency.
    sys.setswitchinterval(0.0005)
    service = LearnerService(settings, bus)
    service.resume()

    def _on_signal(signum: int, _frame: object) -> None:
        log.info("signal %d: stopping", signum)
        service.stop()

    previous = {sig: signal.signal(sig, _on_signal) for sig in (signal.SIGTERM, signal.SIGINT)}
    try:
        service.run()
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    return service
