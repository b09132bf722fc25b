"""``window`` actor: the A3C worker of one window of a ``body`` (the paper's decentralized agent).

It follows the body's :class:`BodyStep` frames, answers each with its window's increment chosen by
its copy of the global policy (``window_policy_spec()``: 7-number state in, 9 actions out), and
learns from its own row: every ``n_steps`` steps (89, the paper's episode) or at an episode's end
it pushes the gradient of its rollout through its learner client, which then takes the newest
weights. The per-step action comes from a numpy copy of the policy's actor
(:class:`~seasnake.common.numpy_policy.NumpyActor`, rebuilt when the weights change): the body
waits on its 6 windows every step, and torch's per-call cost was most of a window's step.
"""

from __future__ import annotations

import logging
import queue
from collections import Counter
from typing import Any

import numpy as np

from seasnake.common.codec import FrameError, decode, encode, require
from seasnake.common.messages.body import BodyStep, WindowAction
from seasnake.common.model import window_policy_spec
from seasnake.common.roles import Step
from seasnake.common.window_mdp import STATE_SIZE
from seasnake.services.actors.a3c import RolloutBuilder
from seasnake.services.actors.env_actor import A3CActor
from seasnake.services.actors.loop import ActorLoop
from seasnake.services.actors.runtime import ActorContext
from seasnake.services.actors.settings import A3CSettings
from seasnake.services.learner.client import (
    LearnerClient,
    LearnerClientSettings,
    same_shape_check,
)

log = logging.getLogger("seasnake.actors.window")


class WindowActor(A3CActor):
    """The A3C actor for one window: its one state's action, as a plain index."""

    def select_action(self, observation: np.ndarray) -> int:
        return int(np.asarray(super().select_action(observation)).reshape(-1)[0])


def run_window(
    ctx: ActorContext,
    body_id: str,
    window: int,
    *,
    settings: A3CSettings | None = None,
    learner_settings: LearnerClientSettings | None = None,
    max_steps: int | None = None,
    log_every_s: float = 10.0,
) -> dict[str, Any]:
    """Serve window ``window`` of body ``body_id`` until stopped; return its counters."""
    learner = LearnerClient(
        ctx.session, ctx.keys, ctx.actor_id, ctx.kind, same_shape_check(window_policy_spec()),
        learner_settings, stop=ctx.stop,
    )  # fmt: skip
    inbox: queue.Queue[bytes] = queue.Queue(maxsize=64)
    rejected: Counter[str] = Counter()

    def on_step(sample: Any) -> None:
        try:
            inbox.put_nowait(sample.payload.to_bytes())
        except queue.Full:
            rejected["inbox_full"] += 1

    step_sub = ctx.session.declare_subscriber(ctx.keys.body_step(body_id), on_step)
    action_pub = ctx.session.declare_publisher(ctx.keys.body_action(body_id, window))
    loop = ActorLoop(ctx, log, counters=("steps", "gradients", "episodes"),
                     log_every_s=log_every_s)  # fmt: skip
    loop.status = lambda: (
        f"steps {loop.counters['steps']} gradients {loop.counters['gradients']} weights "
        f"v{learner.version} pushed {learner.sent} rejected {dict(rejected)}"
    )
    loop.on_exit(learner.close, step_sub.undeclare, action_pub.undeclare)
    actor = WindowActor(learner, settings or A3CSettings(), loop.counters)
    previous: tuple[int, int, np.ndarray, int] | None = None  # episode, step, state, action
    episode_return = 0.0

    def answer() -> None:
        """Take the next step frame: learn from the transition it ends, answer its action."""
        nonlocal previous, episode_return
        try:
            message, arrays = decode(inbox.get(timeout=0.2), BodyStep)
            states = require(arrays, "states", shape=(None, STATE_SIZE), finite=True)
            if window >= len(states):
                raise FrameError("bad_shape", f"no row {window} in states {states.shape}")
        except queue.Empty:
            return
        except FrameError as exc:
            rejected[exc.reason] += 1
            return
        if inbox.qsize() > 0 and not message.done:
            rejected["skipped_late"] += 1  # a newer step is waiting: answer that one
            return
        state = np.array(states[window], dtype=np.float32)
        follows = previous is not None and previous[:2] == (message.episode, message.step - 1)
        if previous is not None and not follows:
            actor.rollout = RolloutBuilder()  # a gap (late join, restart): start a fresh rollout
        if follows:
            episode_return += message.reward
        if message.done:
            loop.episode(episode_return)
        terminated = message.done and not message.truncated
        if follows:
            assert previous is not None
            actor.observe(
                Step(previous[2], np.int64(previous[3]), message.reward, state, terminated,
                     message.done and message.truncated, {},
                     episode_return if message.done else None)
            )  # fmt: skip
        elif message.done:
            actor.finished.append(episode_return)
        if message.done:
            previous, episode_return = None, 0.0
            return
        action = actor.select_action(state)
        reply = WindowAction(
            body_id=body_id, window=window, step=message.step, action=action,
            actor_id=ctx.actor_id,
        )  # fmt: skip
        action_pub.put(encode(reply))
        previous = (message.episode, message.step, state, action)
        loop.counters["steps"] += 1

    with loop:
        if not learner.wait_ready():
            return dict(loop.counters)
        log.info("%s: window %d of %s, weights v%d", ctx.actor_id, window, body_id, learner.version)
        loop.run(answer, loop.at_most(max_steps, "steps"))
    return loop.result(rejected=dict(rejected), pushed=learner.sent)
