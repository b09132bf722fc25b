"""``env`` actor: one gymnasium environment copy (any registered id) as an A3C worker.

In the one actor loop (``loop.py``), :class:`A3CActor` acts with the learner client's copy for
up to ``n_steps`` steps or until the episode ends, streams each transition to replay, then calls
``learner.before_gradient()`` (after a slow rollout it takes the newest weights:
``services/learner/client.py``), computes the rollout's gradient on them and pushes it. Row
environments (``seasnake/SnakeWindows-v0``: obs ``(6, 7)``, ``MultiDiscrete([9] * 6)``) apply
the one policy to every row, as the paper's windows share one network.

With ``exploration`` set (``seasnake actor env --explore``), the actor only acts and streams,
for the replay learner (``seasnake learner --kind ddpg``): it runs the learner's deterministic
policy plus exploration noise (:mod:`seasnake.common.exploration`: Gaussian or
Ornstein-Uhlenbeck), uniformly random actions for its first ``random_steps``, streams every
transition to replay, takes the newest published weights every ``weights_every`` steps and at
each episode's end, and never sends a gradient. Any number of them can join.
"""

from __future__ import annotations

import logging
from collections.abc import MutableMapping
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from seasnake.common.envs import make_env
from seasnake.common.exploration import ExplorationSettings, exploring_action
from seasnake.common.flat_observation import flat_observation_dim
from seasnake.common.model import ModelSpec
from seasnake.common.numpy_policy import NumpyActor
from seasnake.common.roles import Actor, Step
from seasnake.services.actors.a3c import RolloutBuilder, compute_gradient
from seasnake.services.actors.episode_log import EpisodeLog
from seasnake.services.actors.loop import ActorLoop
from seasnake.services.actors.replay_adder import ReplayAdder
from seasnake.services.actors.runtime import ActorContext
from seasnake.services.actors.settings import A3CSettings, BusClientSettings
from seasnake.services.learner.client import (
    LearnerClient,
    LearnerClientSettings,
    SpecCheck,
    same_shape_check,
)

log = logging.getLogger("seasnake.actors.env")


def _clients(
    ctx: ActorContext, env_id: str, check: SpecCheck, learner: LearnerClientSettings | None,
    replay: BusClientSettings | None,
) -> tuple[LearnerClient, ReplayAdder]:  # fmt: skip
    """An env actor's two bus clients: weights from the learner, transitions to replay."""
    bus = ctx.session, ctx.keys, ctx.actor_id, ctx.kind
    return LearnerClient(*bus, check, learner, stop=ctx.stop), ReplayAdder(*bus, env_id, replay)


class A3CActor(Actor):
    """Acts with the learner client's copy and pushes the gradient of each rollout of up to
    ``n_steps`` steps (or to an episode's end); the window worker learns the same way."""

    def __init__(
        self,
        learner: LearnerClient,
        settings: A3CSettings,
        counters: MutableMapping[str, Any],
        adder: ReplayAdder | None = None,
        rng: np.random.Generator | None = None,
    ) -> None:
        self.learner, self.settings, self.counters, self.adder = learner, settings, counters, adder
        self.rollout = RolloutBuilder()
        self.finished: list[float] = []  # returns of the episodes ended since the last push
        self._pushed = False
        self.rng = rng if rng is not None else np.random.default_rng()
        self.policy: NumpyActor | None = None
        self.policy_generation = -1

    def select_action(self, observation: np.ndarray) -> Any:
        """Discrete policies act through a numpy copy of the actor network, rebuilt when the
        weights change (torch's ``act`` costs about 0.3 ms a call, 6 % of a snake step and
        most of a CartPole one: docs/benchmarks.md); continuous ones through torch."""
        learner = self.learner
        model = learner.model
        assert model is not None
        if model.spec.action_kind != "discrete":
            return model.act(observation)
        if self.policy is None or self.policy_generation != learner.weights_generation:
            self.policy = NumpyActor(model, self.rng)
            self.policy_generation = learner.weights_generation
        actions = self.policy.act(observation)
        return actions if model.spec.rows else actions.reshape(())

    def observe(self, step: Step) -> None:
        if self.adder is not None:
            self.adder.add(step.obs, step.action, step.reward, step.next_obs, step.terminated,
                           step.truncated)  # fmt: skip
        self.rollout.append(step.obs, step.action, step.reward, step.terminated)
        if step.episode_return is not None:
            self.finished.append(step.episode_return)
        if step.ended or len(self.rollout) >= self.settings.n_steps:
            self.push(step.next_obs, step.terminated)

    def push(self, last_obs: np.ndarray, terminated: bool) -> None:
        """The rollout's gradient, on weights as fresh as the learner client's policy asks."""
        steps, learner = len(self.rollout), self.learner
        model = learner.before_gradient()
        batch = self.rollout.drain(last_obs, terminated)
        returns = batch.returns(model, self.settings.gamma)
        grad, stats = compute_gradient(model, batch.obs, batch.actions, returns, self.settings)
        learner.push(grad, env_steps=steps, episode_returns=self.finished, stats=stats)
        self.counters["gradients"] += 1
        self.finished = []
        self._pushed = True

    def update(self) -> None:
        if self._pushed:  # after a push, pause while no learner listens
            self._pushed = False
            self.learner.wait_for_learner()


def run_env_actor(
    ctx: ActorContext,
    env_id: str,
    *,
    env_kwargs: dict[str, Any] | None = None,
    seed: int | None = None,
    settings: A3CSettings | None = None,
    learner_settings: LearnerClientSettings | None = None,
    clients: BusClientSettings | None = None,
    max_steps: int | None = None,
    log_every_s: float = 10.0,
    exploration: ExplorationSettings | None = None,
    episode_dir: Path | None = None,
) -> dict[str, Any]:
    """Run until stopped (or ``max_steps`` env steps); return the actor's counters."""
    if exploration is not None:
        return run_exploring_actor(
            ctx, env_id, exploration, env_kwargs=env_kwargs, seed=seed,
            learner_settings=learner_settings, clients=clients, max_steps=max_steps,
            log_every_s=log_every_s, episode_dir=episode_dir,
        )  # fmt: skip
    env = make_env(env_id, env_kwargs)
    expected = ModelSpec.from_spaces(env.observation_space, env.action_space)
    learner, adder = _clients(ctx, env_id, same_shape_check(expected), learner_settings, clients)
    loop = ActorLoop(ctx, log, counters=("env_steps", "episodes", "gradients"),
                     log_every_s=log_every_s)  # fmt: skip
    loop.status = lambda: (
        f"steps {loop.counters['env_steps']} episodes {loop.counters['episodes']} mean return "
        f"{loop.mean_text()} weights v{learner.version} pushed {learner.sent} dropped "
        f"{learner.dropped} transitions sent {adder.sent_transitions}"
    )
    loop.on_exit(env.close, learner.close, adder.close)
    with loop:
        if not learner.wait_ready():
            return dict(loop.counters)
        log.info("%s: %s with weights v%d", ctx.actor_id, env_id, learner.version)
        actor = A3CActor(
            learner, settings or A3CSettings(), loop.counters, adder, np.random.default_rng(seed)
        )
        loop.run_episodes(env, actor, seed=seed, max_steps=max_steps)
    return loop.result(
        pushed=learner.sent, dropped=learner.dropped, transitions=adder.sent_transitions,
        mean_return=loop.mean_return(),
    )  # fmt: skip


def deterministic_check(expected: ModelSpec) -> SpecCheck:
    """The learner must publish a deterministic policy with this env's inputs and outputs."""
    same = same_shape_check(expected)

    def check(spec: ModelSpec) -> str | None:
        if spec.policy != "deterministic":
            return f"policy: learner {spec.policy!r}, an exploring actor needs 'deterministic'"
        return same(spec)

    return check


class ExploringActor(Actor):
    """``mu(s) + noise`` (uniformly random for the first ``random_steps``), paced to the
    learner's updates; streams every transition and takes newer weights every ``weights_every``
    steps and at each episode's end."""

    def __init__(
        self,
        env: gym.Env,
        learner: LearnerClient,
        adder: ReplayAdder,
        exploration: ExplorationSettings,
        loop: ActorLoop,
        seed: int | None,
        episodes: EpisodeLog | None,
        weights_every: int,
    ) -> None:
        self.space = env.action_space
        self.low = np.asarray(self.space.low, np.float32)
        self.high = np.asarray(self.space.high, np.float32)
        self.learner, self.adder, self.exploration = learner, adder, exploration
        self.loop, self.counters = loop, loop.counters
        self.noise = exploration.make_noise(self.low.size, np.random.default_rng(seed))
        self.space.seed(None if seed is None else seed + 1)
        self.episodes, self.weights_every = episodes, weights_every
        self.episode_start, self.ended = 0, False

    def _ahead(self) -> bool:
        pace = self.exploration.max_steps_per_update
        limit = self.exploration.random_steps + (pace or 0) * self.learner.version
        return pace is not None and self.counters["env_steps"] > limit

    def select_action(self, observation: np.ndarray) -> np.ndarray:
        if self._ahead():  # stay within pace x the learner's updates (see settings)
            self.adder.flush()  # the learner may be waiting for exactly these transitions
            while self._ahead() and not self.loop.stopped():
                self.counters["paced_waits"] += 1
                self.loop.ctx.stop.wait(0.02)
                self.learner.update()
        if self.counters["env_steps"] < self.exploration.random_steps:
            return self.space.sample()
        assert self.learner.model is not None
        return exploring_action(self.learner.model, observation, self.noise, self.low, self.high)

    def observe_first(self, observation: np.ndarray) -> None:
        self.noise.reset()
        self.episode_start = self.counters["env_steps"]

    def observe(self, step: Step) -> None:
        self.adder.add(step.obs, step.action, step.reward, step.next_obs, step.terminated,
                       step.truncated)  # fmt: skip
        self.ended = step.ended
        if step.episode_return is None:
            return
        self.counters["successes"] += int(bool(step.info.get("is_success", False)))
        if self.episodes is not None:  # success: the episode ended by arriving
            self.episodes.record(
                env_steps=self.counters["env_steps"], episode_return=step.episode_return,
                length=self.counters["env_steps"] - self.episode_start,
                success=step.terminated, version=self.learner.version,
            )  # fmt: skip

    def update(self) -> None:
        if self.ended or self.counters["env_steps"] % self.weights_every == 0:
            self.learner.update()


def run_exploring_actor(
    ctx: ActorContext,
    env_id: str,
    exploration: ExplorationSettings,
    *,
    env_kwargs: dict[str, Any] | None = None,
    seed: int | None = None,
    learner_settings: LearnerClientSettings | None = None,
    clients: BusClientSettings | None = None,
    max_steps: int | None = None,
    log_every_s: float = 10.0,
    weights_every: int = 50,
    episode_dir: Path | None = None,
) -> dict[str, Any]:
    """Act with ``mu(s) + noise``, stream every transition, send no gradients; with
    ``episode_dir`` (the run directory), log each episode's metrics there
    (:class:`~seasnake.services.actors.episode_log.EpisodeLog`)."""
    env = make_env(env_id, env_kwargs)
    try:  # a Dict observation (the camera) is refused before joining the bus
        flat_observation_dim(env.observation_space, "an exploring actor (DDPG/TD3 from replay)")
    except ValueError:
        env.close()
        raise
    expected = ModelSpec.from_spaces(env.observation_space, env.action_space)
    learner, adder = _clients(ctx, env_id, deterministic_check(expected), learner_settings, clients)
    counters = ("env_steps", "episodes", "gradients", "successes", "paced_waits")
    loop = ActorLoop(ctx, log, counters=counters, log_every_s=log_every_s)
    loop.status = lambda: (
        f"steps {loop.counters['env_steps']} episodes {loop.counters['episodes']} mean return "
        f"{loop.mean_text(2)} weights v{learner.version} transitions sent {adder.sent_transitions}"
    )
    episodes = EpisodeLog(episode_dir, ctx.actor_id) if episode_dir is not None else None
    loop.on_exit(env.close, learner.close, adder.close, *([episodes.close] if episodes else []))
    with loop:
        if not learner.wait_ready():
            return dict(loop.counters)
        log.info("%s: exploring %s with weights v%d", ctx.actor_id, env_id, learner.version)
        actor = ExploringActor(
            env, learner, adder, exploration, loop, seed, episodes, weights_every
        )
        loop.run_episodes(env, actor, seed=seed, max_steps=max_steps)
    return loop.result(
        transitions=adder.sent_transitions, weights_version=learner.version,
        mean_return=loop.mean_return(),
    )  # fmt: skip
