"""The actors' one handle on the learner: weights in, gradients out, and how fresh they are.

In the manner of Acme's ``VariableClient``, an actor holds a :class:`LearnerClient` and nothing
else of the learner's wire (``learner/weights``, ``learner/gradients``, ``docs/protocol.md``)::

    learner = LearnerClient(session, keys, actor_id, "env", same_shape_check(spec), stop=stop)
    learner.wait_ready()                       # blocks (with backoff) until usable weights
    while running:
        ... act with learner.model, collect a rollout ...
        model = learner.before_gradient()      # THE call before computing a gradient
        grad, stats = compute_gradient(model, ...)
        learner.push(grad, env_steps=n, episode_returns=returns, stats=stats)
        learner.wait_for_learner()             # pause (with backoff) while no learner listens
    learner.close()

The freshness policy (one owner, here; the learner's half is ``services/learner/freshness.py``):

- after each push the copy takes the newest weights the subscription holds, so the next rollout
  acts with them;
- :meth:`LearnerClient.before_gradient`: when the rollout took longer than ``refresh_after_s``
  (a slow simulated snake), take the newest weights again before computing the gradient, and if
  they show the learner moved on by more than ``refresh_versions`` during the rollout, ask the
  learner for its current weights (a get: a busy learner's published frames can trail it);
- flow control: after ``max_ahead`` gradients on one weights version, wait (up to
  ``sync_timeout_s``, then ask with a get) for the learner's next version, so a fast actor
  cannot run ahead of the learner with gradients on ever older weights.

Under this policy an actor's gradients are computed on weights at most a few of its own updates
old, which is what the learner checks, whatever the actor's cadence.

Weights frames that fail validation are counted by reason (``weights_rejected``) and dropped,
among them frames whose ``params`` do not fit the network their own spec describes (counted on
PyTorch's meta device, so a spec asking for enormous layers is rejected without allocating
them). A learner that restarts from a checkpoint publishes a lower version under a new
``learner_id``; those weights are taken even though their version went back. Gradients wait in
a small drop-oldest buffer while no learner subscribes (``common/buffered_publisher.py``).
"""

from __future__ import annotations

import logging
import threading
import time
from collections import Counter
from collections.abc import Callable, Sequence
from typing import Protocol

import numpy as np
import torch
import zenoh

from seasnake.common.buffered_publisher import BufferedPublisher
from seasnake.common.codec import FrameError, decode, encode, require
from seasnake.common.deterministic_actor import DeterministicActor, build_policy
from seasnake.common.keys import Keys
from seasnake.common.messages import sequence_start
from seasnake.common.messages.learner import GradientPacket, WeightsMessage
from seasnake.common.model import ActorCritic, ModelSpec
from seasnake.common.roles import VariableSource
from seasnake.services.learner.client_settings import LearnerClientSettings

__all__ = [
    "LearnerClient",
    "LearnerClientSettings",
    "SpecCheck",
    "model_size",
    "same_shape_check",
]

log = logging.getLogger("seasnake.learner.client")

#: ``check(spec)``: ``None`` if the learner's network fits the actor's data, else why not.
SpecCheck = Callable[[ModelSpec], str | None]


class LossLike(Protocol):
    """What :meth:`LearnerClient.push` reports of the loss (``a3c.LossStats`` has it)."""

    policy_loss: float
    value_loss: float
    entropy: float


def same_shape_check(expected: ModelSpec) -> SpecCheck:
    """A check that the learner's model has the inputs and outputs this actor's data has."""
    fields = ("obs_dim", "action_kind", "n_actions", "action_dim")

    def check(spec: ModelSpec) -> str | None:
        wrong = [f for f in fields if getattr(spec, f) != getattr(expected, f)]
        if bool(spec.rows) != bool(expected.rows):
            wrong.append("rows")
        if not wrong:
            return None
        return ", ".join(
            f"{f}: learner {getattr(spec, f)!r}, actor {getattr(expected, f)!r}" for f in wrong
        )

    return check


def model_size(spec: ModelSpec) -> int:
    """Number of parameters of ``ActorCritic(spec)``, without allocating them; a spec no network
    can be built from (negative or overflowing layer sizes) is a ``bad_model`` FrameError."""
    try:
        with torch.device("meta"):
            return build_policy(spec).num_params()
    except RuntimeError as exc:
        raise FrameError("bad_model", str(exc).splitlines()[0]) from None


class _Weights(VariableSource):
    """Newest valid ``(version, params, spec)`` seen on ``learner/weights`` (put or get): the
    actors' variable source (``common/roles.py``); :class:`LearnerClient` decides when to ask."""

    def __init__(self, session: zenoh.Session, key: str, timeout_s: float) -> None:
        self._session = session
        self._key = key
        self._timeout_s = timeout_s
        self._lock = threading.Lock()
        self.version = -1
        self.learner_id: str | None = None
        self.generation = 0  # bumped on every take, including a learner restart
        self.params: np.ndarray | None = None
        self.spec: ModelSpec | None = None
        self.rejected: Counter[str] = Counter()
        self.received = 0
        self.newer = threading.Event()  # set whenever a newer version may be there
        self._latest_frame: bytes | None = None
        self._sized: tuple[ModelSpec, int] | None = None
        self._subscriber = session.declare_subscriber(key, self._on_sample)

    def _on_sample(self, sample: zenoh.Sample) -> None:
        # Keep only the newest frame; it is decoded when the actor next asks (most versions are
        # superseded before the actor's rollout ends, and decoding each would cost CPU).
        with self._lock:
            self._latest_frame = sample.payload.to_bytes()
        self.newer.set()

    def take_latest(self) -> None:
        """Decode the newest frame the subscription delivered, if any."""
        with self._lock:
            frame, self._latest_frame = self._latest_frame, None
        if frame is not None:
            self.offer(frame)

    def get_variables(self) -> tuple[int, np.ndarray] | None:
        self.take_latest()
        with self._lock:
            return None if self.params is None else (self.version, self.params)

    def offer(self, frame: bytes) -> bool:
        """Take a weights frame if it is valid and newer than what is held (or from a new
        learner run)."""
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
            restarted = self.learner_id is not None and message.learner_id != self.learner_id
            if message.version <= self.version and not restarted:
                return False
            if restarted:
                log.info(
                    "learner restarted (v%d -> v%d): taking its weights",
                    self.version,
                    message.version,
                )
            self.learner_id = message.learner_id
            self.generation += 1
            self.version = message.version
            self.params = params.copy()
            self.spec = message.model
        self.newer.set()
        return True

    def _size_of(self, spec: ModelSpec) -> int:
        if self._sized is None or self._sized[0] != spec:
            self._sized = (spec, model_size(spec))
        return self._sized[1]

    def fetch(self) -> bool:
        """Ask the learner for its current weights; ``True`` if something newer arrived."""
        newer = False
        try:
            for reply in self._session.get(self._key, timeout=self._timeout_s):
                if reply.ok is not None:
                    newer = self.offer(reply.ok.payload.to_bytes()) or newer
        except zenoh.ZError as exc:
            self.rejected["get_failed"] += 1
            log.warning("weights get failed: %s", exc)
        return newer

    def close(self) -> None:
        self._subscriber.undeclare()


class LearnerClient:
    """An actor's model copy that follows the learner, and the sender of its gradients."""

    def __init__(
        self,
        session: zenoh.Session,
        keys: Keys,
        actor_id: str,
        actor_kind: str,
        check_spec: SpecCheck,
        settings: LearnerClientSettings | None = None,
        *,
        stop: threading.Event | None = None,
    ) -> None:
        self.actor_id = actor_id
        self.actor_kind = actor_kind
        self.settings = settings or LearnerClientSettings()
        self.stop = stop or threading.Event()
        self._check_spec = check_spec
        self._weights = _Weights(session, keys.learner_weights, self.settings.weights_timeout_s)
        self._gradients = BufferedPublisher(
            session, keys.learner_gradients_from(actor_id), self.settings.max_pending_gradients
        )
        self.seq = sequence_start()
        self.model: ActorCritic | DeterministicActor | None = None
        self.version = -1  # the version ``model`` holds: what pushed gradients are stamped with
        self.errors: Counter[str] = Counter()  # weights that arrived but do not fit this actor
        self._generation = 0  # the weights' generation the copy holds
        self._bad_version = -1
        self._params: list[torch.nn.Parameter] = []
        self._sizes: list[int] = []
        self._pushed_on_version = 0
        self._rollout_started = time.monotonic()
        self._rollout_version = -1

    # counters ------------------------------------------------------------------------------
    @property
    def sent(self) -> int:
        """Gradients that went out."""
        return self._gradients.sent

    @property
    def dropped(self) -> int:
        """Gradients dropped (oldest first) while no learner listened."""
        return self._gradients.dropped

    @property
    def pending(self) -> int:
        return self._gradients.pending

    @property
    def weights_rejected(self) -> Counter[str]:
        """Weights frames refused, by reason (``bad_frame``, ``non_finite``, ``bad_model``...)."""
        return self._weights.rejected

    @property
    def spec(self) -> ModelSpec | None:
        """The learner's network, as its newest weights describe it."""
        return self._weights.spec

    @property
    def weights_generation(self) -> int:
        """Changes whenever :attr:`model` is loaded with other weights (for caches of them)."""
        return self._generation

    # weights -------------------------------------------------------------------------------
    def update(self) -> bool:
        """Load the newest weights the subscription holds into the copy (never blocks);
        ``True`` if the copy changed."""
        self._weights.take_latest()
        weights = self._weights
        with weights._lock:
            generation, version = weights.generation, weights.version
            params, spec = weights.params, weights.spec
        if params is None or spec is None or generation == self._generation:
            return False
        problem = self._check_spec(spec)
        if problem:
            if version != self._bad_version:
                self.errors["incompatible_model"] += 1
                log.error("%s: learner model does not fit: %s", self.actor_id, problem)
                self._bad_version = version
            return False
        if self.model is None or self.model.spec != spec:
            self.model = build_policy(spec)
            self._params = list(self.model.parameters())
            self._sizes = [p.numel() for p in self._params]
        try:
            self._load(params)
        except ValueError as exc:
            self.errors["bad_params"] += 1
            log.error("%s: weights v%d rejected: %s", self.actor_id, version, exc)
            return False
        self.version = version
        self._generation = generation
        self._pushed_on_version = 0
        return True

    def _load(self, params: np.ndarray) -> None:
        """``load_flat_params`` into precomputed views: the actor loads weights after every
        push, and this is ~4x cheaper than ``vector_to_parameters``."""
        if params.size != sum(self._sizes):
            raise ValueError(f"expected {sum(self._sizes)} parameters, got {params.size}")
        flat = torch.from_numpy(np.ascontiguousarray(params, dtype=np.float32))
        with torch.no_grad():
            for param, chunk in zip(self._params, torch.split(flat, self._sizes), strict=True):
                param.copy_(chunk.view_as(param))

    def wait_ready(self) -> bool:
        """Block (polling the learner with backoff) until the copy holds usable weights;
        ``False`` if stopped first."""
        delay = self.settings.backoff_initial_s
        warned = False
        while not self.stop.is_set():
            if self.update() or (self.model is not None and self._generation):
                self._begin_rollout()
                return True
            self._weights.fetch()
            if self.update():
                self._begin_rollout()
                return True
            if not warned and delay >= 1.0:
                log.info("%s: waiting for the learner's weights", self.actor_id)
                warned = True
            self.stop.wait(delay)
            delay = min(delay * 2, self.settings.backoff_max_s)
        return False

    def _begin_rollout(self) -> None:
        self._rollout_started = time.monotonic()
        self._rollout_version = self.version

    def before_gradient(self) -> ActorCritic:
        """The model to compute the next gradient on, as fresh as the policy asks (see the
        module docstring); push the gradient before the next call to :meth:`update`."""
        if self.model is None:
            raise RuntimeError("wait_ready() first: no weights yet")
        s = self.settings
        took = time.monotonic() - self._rollout_started
        if s.refresh_after_s is not None and took > s.refresh_after_s:
            self.update()
            if self.version - self._rollout_version > s.refresh_versions:
                # the learner moved on fast during the rollout, and its newest published frame
                # can trail it by a backlog: ask it
                self._weights.fetch()
                self.update()
        return self.model

    # gradients -----------------------------------------------------------------------------
    def push(
        self,
        grad: np.ndarray,
        *,
        env_steps: int,
        episode_returns: Sequence[float] = (),
        stats: LossLike | None = None,
    ) -> None:
        """Send one gradient computed on the copy (stamped with :attr:`version`), then take the
        newest weights (waiting for them when ``max_ahead`` gradients went out on this one)."""
        if self.model is None:
            raise RuntimeError("wait_ready() first: a gradient needs the weights it is on")
        packet = GradientPacket(
            actor_id=self.actor_id,
            actor_kind=self.actor_kind,
            seq=self.seq,
            weights_version=self.version,
            env_steps=env_steps,
            episodes=len(episode_returns),
            episode_returns=[float(r) for r in episode_returns],
            policy_loss=stats.policy_loss if stats else 0.0,
            value_loss=stats.value_loss if stats else 0.0,
            entropy=stats.entropy if stats else 0.0,
            sent_at=time.time(),
        )
        self.seq += 1
        self._weights.newer.clear()
        self._gradients.put(encode(packet, {"grad": np.asarray(grad, dtype=np.float32)}))
        self._pushed_on_version += 1
        max_ahead = self.settings.max_ahead
        if not self.update() and max_ahead is not None and self._pushed_on_version >= max_ahead:
            self._weights.newer.wait(self.settings.sync_timeout_s)
            if not self.update() and self.learner_present():
                self._weights.fetch()  # a put can be lost (weights go out with DROP): ask
                self.update()
        self._begin_rollout()

    def learner_present(self) -> bool:
        """Whether a learner subscribes to the gradients right now."""
        return self._gradients.subscribed()

    def wait_for_learner(self) -> bool:
        """While no learner listens, wait with backoff; then send what was buffered. ``False``
        if stopped first."""
        delay = self.settings.backoff_initial_s
        announced = False
        while not self.learner_present():
            if not announced:
                log.warning("%s: learner away, waiting", self.actor_id)
                announced = True
            if self.stop.wait(delay):
                return False
            delay = min(delay * 2, self.settings.backoff_max_s)
        if announced:
            log.info("%s: learner back", self.actor_id)
            self._begin_rollout()
        self._gradients.flush()
        return True

    def close(self) -> None:
        self._gradients.close()
        self._weights.close()
