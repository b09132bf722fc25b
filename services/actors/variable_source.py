"""The actors' view of the learner's weights: a bus client that follows ``learner/weights``.

The learner publishes a :class:`WeightsMessage` frame after updates and answers a get on the same
key with the latest one. This source keeps the newest valid version it has seen (from either), so
``get_variables()`` never blocks; :meth:`wait` polls with backoff while the learner is away.
Frames that fail validation are counted by reason and dropped, among them frames whose
``params`` do not fit the network their own spec describes (counted on PyTorch's meta device, so
a spec asking for enormous layers is rejected without allocating them).

A learner that restarts from a checkpoint publishes a lower version under a new ``learner_id``;
those weights are taken even though their version went back (otherwise every actor would keep
computing gradients on a version the learner no longer has). ``generation`` counts every take,
so workers compare generations, not versions.
"""

from __future__ import annotations

import logging
import threading
from collections import Counter

import numpy as np
import torch
import zenoh

from seasnake.common.codec import FrameError, decode, require
from seasnake.common.keys import Keys
from seasnake.common.messages.learner import WeightsMessage
from seasnake.common.model import ActorCritic, ModelSpec
from seasnake.common.roles import VariableSource
from seasnake.services.actors.settings import BusClientSettings

log = logging.getLogger("seasnake.actors.weights")


def model_size(spec: ModelSpec) -> int:
    """Number of parameters of ``ActorCritic(spec)``, without allocating them; a spec no network
    can be built from (negative or overflowing layer sizes) is a ``bad_model`` FrameError."""
    try:
        with torch.device("meta"):
            return ActorCritic(spec).num_params()
    except RuntimeError as exc:
        raise FrameError("bad_model", str(exc).splitlines()[0]) from None


class BusVariableSource(VariableSource):
    """Newest ``(version, params)`` of the learner, with the :class:`ModelSpec` they fit."""

    def __init__(
        self, session: zenoh.Session, keys: Keys, settings: BusClientSettings | None = None
    ) -> None:
        self._session = session
        self._key = keys.learner_weights
        self._settings = settings or BusClientSettings()
        self._lock = threading.Lock()
        self._version = -1
        self._learner_id: str | None = None
        self.generation = 0  # bumped on every weights take, including a learner restart
        self._params: np.ndarray | None = None
        self._spec: ModelSpec | None = None
        self.rejected: Counter[str] = Counter()
        self.received = 0
        self.newer = threading.Event()  # set whenever a newer version may be there
        self._latest_frame: bytes | None = None
        self._sized: tuple[ModelSpec, int] | None = None  # the last spec checked, its size
        self._subscriber = session.declare_subscriber(self._key, self._on_sample)

    # receiving --------------------------------------------------------------------------------
    def _on_sample(self, sample: zenoh.Sample) -> None:
        # Keep only the newest frame; it is decoded when the actor next asks (most versions are
        # superseded before the actor's rollout ends, and decoding each would cost CPU).
        with self._lock:
            self._latest_frame = sample.payload.to_bytes()
        self.newer.set()

    def _take_latest(self) -> None:
        with self._lock:
            frame, self._latest_frame = self._latest_frame, None
        if frame is not None:
            self.offer(frame)

    def offer(self, frame: bytes) -> bool:
        """Take a weights frame if it is valid and newer than what we hold (or from a new run)."""
        try:
            message, arrays = decode(frame, WeightsMessage)
            params = require(arrays, "params", dtype="<f4", shape=(None,), finite=True)
            expected = self._size_of(message.model)
            if params.size != expected:
                raise FrameError(
                    "bad_shape", f"{params.size} params for a model of {expected} parameters"
                )
        except FrameError as exc:
            self.rejected[exc.reason] += 1
            log.warning("rejected weights frame: %s", exc)
            return False
        with self._lock:
            self.received += 1
            restarted = self._learner_id is not None and message.learner_id != self._learner_id
            if message.version <= self._version and not restarted:
                return False
            if restarted:
                log.info(
                    "learner restarted (v%d -> v%d): taking its weights",
                    self._version,
                    message.version,
                )
            self._learner_id = message.learner_id
            self.generation += 1
            self._version = message.version
            self._params = params.copy()
            self._spec = message.model
        self.newer.set()
        return True

    def _size_of(self, spec: ModelSpec) -> int:
        if self._sized is None or self._sized[0] != spec:
            self._sized = (spec, model_size(spec))
        return self._sized[1]

    def fetch(self, timeout: float | None = None) -> bool:
        """Ask the learner for its latest weights; ``True`` if something newer arrived."""
        timeout = timeout or self._settings.weights_timeout_s
        newer = False
        try:
            replies = self._session.get(self._key, timeout=timeout)
            for reply in replies:
                if reply.ok is not None:
                    newer = self.offer(reply.ok.payload.to_bytes()) or newer
        except zenoh.ZError as exc:
            self.rejected["get_failed"] += 1
            log.warning("weights get failed: %s", exc)
        return newer

    # the role -----------------------------------------------------------------------------
    def get_variables(self) -> tuple[int, np.ndarray] | None:
        self._take_latest()
        with self._lock:
            if self._params is None:
                return None
            return self._version, self._params

    @property
    def version(self) -> int:
        self._take_latest()
        return self._version

    @property
    def spec(self) -> ModelSpec | None:
        return self._spec

    def wait(self, stop: threading.Event, newer_than: int = -1) -> bool:
        """Block (with backoff) until a version above ``newer_than`` (or a restarted learner's
        weights) is held, or ``stop`` is set."""
        delay = self._settings.backoff_initial_s
        warned = False
        start = self.generation
        while not stop.is_set():
            if self.version > newer_than or self.generation > start:
                return True
            self.fetch()
            if self.version > newer_than or self.generation > start:
                return True
            if not warned and delay >= 1.0:
                log.info("waiting for the learner's weights on %s", self._key)
                warned = True
            stop.wait(delay)
            delay = min(delay * 2, self._settings.backoff_max_s)
        return False

    def close(self) -> None:
        self._subscriber.undeclare()
