"""The A3C worker's side of the bus: a model copy that follows the learner and pushes gradients.

Every actor kind (env copies, window workers, offline workers) learns the same way: compute the
gradient on its current copy of the weights, push it stamped with that copy's version, then take
the newest weights. This class holds the copy and the two bus clients, and knows how to wait
(with backoff, never crashing) while the learner is away.
"""

from __future__ import annotations

import logging
from collections import Counter
from collections.abc import Callable, Sequence

import numpy as np
import torch

from seasnake.common.model import ActorCritic, ModelSpec
from seasnake.services.actors.a3c import LossStats, compute_gradient
from seasnake.services.actors.gradient_pusher import GradientPusher
from seasnake.services.actors.runtime import ActorContext
from seasnake.services.actors.settings import A3CSettings, BusClientSettings
from seasnake.services.actors.variable_source import BusVariableSource

log = logging.getLogger("seasnake.actors.worker")

SpecCheck = Callable[[ModelSpec], str | None]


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


class A3CWorker:
    """Model copy + variable source + gradient pusher of one actor."""

    def __init__(
        self,
        ctx: ActorContext,
        check_spec: SpecCheck,
        settings: A3CSettings | None = None,
        clients: BusClientSettings | None = None,
        max_ahead: int | None = None,
    ) -> None:
        """``max_ahead``: after this many gradients on one weights version, wait (briefly) for
        the learner's next version, so a fast worker does not outrun it into stale rejections."""
        self.ctx = ctx
        self.max_ahead = max_ahead
        self.settings = settings or A3CSettings()
        self.clients = clients or BusClientSettings()
        self._check_spec = check_spec
        self.source = BusVariableSource(ctx.session, ctx.keys, self.clients)
        self.pusher = GradientPusher(ctx.session, ctx.keys, ctx.actor_id, ctx.kind, self.clients)
        self._seq_at_version = self.pusher.seq
        self.model: ActorCritic | None = None
        self._params: list[torch.nn.Parameter] = []
        self._sizes: list[int] = []
        self.version = -1
        self._generation = 0  # the source's generation the copy holds
        self.errors: Counter[str] = Counter()
        self._bad_version = -1
        self.last_stats: LossStats | None = None

    def sync(self) -> bool:
        """Take the newest weights if the source has new ones; ``True`` if taken."""
        # get_variables() first: it decodes the newest frame, which bumps the generation (read
        # before it, the first sync after new weights arrived would see no change)
        held = self.source.get_variables()
        generation = self.source.generation
        spec = self.source.spec
        if held is None or spec is None or generation == self._generation:
            return False
        version, params = held
        problem = self._check_spec(spec)
        if problem:
            if version != self._bad_version:
                self.errors["incompatible_model"] += 1
                log.error("%s: learner model does not fit: %s", self.ctx.actor_id, problem)
                self._bad_version = version
            return False
        if self.model is None or self.model.spec != spec:
            self.model = ActorCritic(spec)
            self._params = list(self.model.parameters())
            self._sizes = [p.numel() for p in self._params]
        try:
            self._load(params)
        except ValueError as exc:
            self.errors["bad_params"] += 1
            log.error("%s: weights v%d rejected: %s", self.ctx.actor_id, version, exc)
            return False
        self.version = version
        self._generation = generation
        self._seq_at_version = self.pusher.seq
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
        """Block until the copy holds usable weights (``False`` if stopped first)."""
        while not self.ctx.stop.is_set():
            if self.sync():
                return True
            if not self.source.wait(self.ctx.stop, newer_than=self.source.version):
                return False
        return False

    def wait_for_learner(self) -> bool:
        """While no learner listens, wait with backoff; then send what was buffered."""
        delay = self.clients.backoff_initial_s
        announced = False
        while not self.pusher.learner_present():
            if not announced:
                log.warning("%s: learner away, waiting", self.ctx.actor_id)
                announced = True
            if self.ctx.stop.wait(delay):
                return False
            delay = min(delay * 2, self.clients.backoff_max_s)
        if announced:
            log.info("%s: learner back", self.ctx.actor_id)
        self.pusher.flush()
        return True

    def learn(
        self,
        obs: np.ndarray,
        actions: np.ndarray,
        returns: np.ndarray,
        *,
        env_steps: int,
        episode_returns: Sequence[float] = (),
    ) -> LossStats:
        """Gradient on the current copy, pushed with its version, then the newest weights."""
        assert self.model is not None, "wait_ready() first"
        grad, stats = compute_gradient(self.model, obs, actions, returns, self.settings)
        self.source.newer.clear()
        self.pusher.push(
            grad, self.version, env_steps=env_steps, episode_returns=episode_returns, stats=stats
        )
        self.last_stats = stats
        synced = self.sync()
        ahead = self.max_ahead is not None and (
            self.pusher.seq - self._seq_at_version >= self.max_ahead
        )
        if not synced and ahead:
            self.source.newer.wait(self.clients.sync_timeout_s)
            self.sync()
        return stats

    def close(self) -> None:
        self.pusher.close()
        self.source.close()
