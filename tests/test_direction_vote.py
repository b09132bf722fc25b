"""The robust direction screen (issue 25): honest identities that share an expected gradient
are never screened, noise and a fixed unrelated bias are, and there is no verdict without a
majority."""

from __future__ import annotations

import contextlib
from collections import Counter

import numpy as np
import pytest

from seasnake.common.messages.learner import GradientPacket
from seasnake.services.learner.direction_vote import MIN_DIRECTIONS, DirectionVote
from seasnake.services.learner.kind import Rejected
from seasnake.services.learner.screen import PacketScreen
from seasnake.services.learner.settings import LearnerSettings

N = 1_000


def _honest(rng: np.random.Generator, mean: np.ndarray) -> np.ndarray:
    """A noisy estimate of ``mean``: a single gradient's cosine with it is about 0.3."""
    return (mean + rng.standard_normal(N).astype(np.float32) * 0.1).astype(np.float32)


def _screen(senders: dict[str, object], rounds: int, min_cosine: float = 0.2) -> Counter[str]:
    """Each round every sender sends one gradient (a callable of the round); rejections by
    sender."""
    screen = PacketScreen(LearnerSettings(robust=True, robust_min_cosine=min_cosine), N)
    rejected: Counter[str] = Counter()
    for step in range(rounds):
        for actor, make in senders.items():
            packet = GradientPacket(actor_id=actor, seq=step, weights_version=0, env_steps=5)
            try:
                screen.check(packet, {"grad": make(step)})  # type: ignore[operator]
            except Rejected as exc:
                assert exc.reason in ("outlier_direction", "outlier_norm")
                rejected[actor] += 1
    return rejected


def _mean(rng: np.random.Generator) -> np.ndarray:
    mean = rng.standard_normal(N).astype(np.float32)
    return mean / np.linalg.norm(mean)


def test_a_noise_sender_is_screened_and_the_honest_ones_are_not() -> None:
    rng = np.random.default_rng(0)
    mean = _mean(rng)

    def noise(_: int) -> np.ndarray:
        grad = rng.standard_normal(N).astype(np.float32)
        return grad * np.float32(3.0 / np.linalg.norm(grad))  # an honest gradient's size

    rejected = _screen(
        {
            "actor-1": lambda _: _honest(rng, mean),
            "actor-2": lambda _: _honest(rng, mean),
            "guest-2": noise,
        },
        rounds=300,
    )
    assert rejected["actor-1"] == rejected["actor-2"] == 0
    assert rejected["guest-2"] >= 300 - 2 * MIN_DIRECTIONS


def test_a_fixed_unrelated_bias_is_screened() -> None:
    """The gradient of -log pi(a=0), say: always the same direction, not the task's."""
    rng = np.random.default_rng(1)
    mean, bias = _mean(rng), _mean(rng)
    rejected = _screen(
        {
            "actor-1": lambda _: _honest(rng, mean),
            "actor-2": lambda _: _honest(rng, mean),
            "actor-3": lambda _: _honest(rng, mean),
            "guest-1": lambda _: 3 * bias,
        },
        rounds=200,
    )
    assert sum(rejected[a] for a in ("actor-1", "actor-2", "actor-3")) == 0
    assert rejected["guest-1"] >= 200 - 2 * MIN_DIRECTIONS


def test_honest_identities_follow_a_gradient_that_turns_as_training_goes() -> None:
    """The expected gradient rotates by 90 degrees over the run: the directions follow it."""
    rng = np.random.default_rng(2)
    start, end = _mean(rng), _mean(rng)
    end = end - np.dot(end, start) * start
    end /= np.linalg.norm(end)

    def honest(step: int) -> np.ndarray:
        angle = np.pi / 2 * step / 600
        return _honest(rng, np.cos(angle) * start + np.sin(angle) * end)

    rejected = _screen({f"actor-{i}": honest for i in range(1, 4)}, rounds=600)
    assert sum(rejected.values()) == 0


def test_two_identities_are_no_majority() -> None:
    rng = np.random.default_rng(3)
    mean, bias = _mean(rng), _mean(rng)
    rejected = _screen({"actor-1": lambda _: _honest(rng, mean), "guest-1": lambda _: bias}, 200)
    assert sum(rejected.values()) == 0


def test_a_screened_identity_that_agrees_again_is_let_back_in() -> None:
    rng = np.random.default_rng(4)
    mean, bias = _mean(rng), _mean(rng)

    def turning(step: int) -> np.ndarray:
        return bias if step < 100 else _honest(rng, mean)

    vote = DirectionVote(N, 0.2)
    outcomes = []
    for step in range(200):
        for actor, make in (
            ("actor-1", lambda _: _honest(rng, mean)),
            ("actor-2", lambda _: _honest(rng, mean)),
            ("actor-3", turning),
        ):
            grad = make(step)
            try:
                vote.check(actor, grad, float(np.linalg.norm(grad)))
                ok = True
            except Rejected:
                ok = False
            if actor == "actor-3":
                outcomes.append(ok)
    assert not any(outcomes[MIN_DIRECTIONS + 16 : 100])  # screened while biased
    assert all(outcomes[150:])  # back in once its direction has turned
    assert vote.status()["agreement"]["actor-3"] > 0.5


def test_zero_and_misshapen_gradients_do_not_vote() -> None:
    vote = DirectionVote(N, 0.2)
    for _ in range(50):
        vote.check("guest-1", np.zeros(N, np.float32), 0.0)
        vote.check("guest-2", np.ones(N + 1, np.float32), 1.0)
    assert vote.directions == {}
    assert vote.status()["voters"] == 0


def test_minus_one_reports_the_agreement_and_rejects_nothing() -> None:
    rng = np.random.default_rng(5)
    mean, bias = _mean(rng), _mean(rng)
    rejected = _screen(
        {
            "actor-1": lambda _: _honest(rng, mean),
            "actor-2": lambda _: _honest(rng, mean),
            "guest-1": lambda _: bias,
        },
        rounds=100,
        min_cosine=-1.0,
    )
    assert sum(rejected.values()) == 0
    assert PacketScreen(LearnerSettings(), N).status()["directions"] is None


def test_a_late_noise_sender_is_judged_from_its_first_gradient() -> None:
    """Joining a session whose two honest identities already vote, it gets nothing applied; a
    late honest identity gets in from its first gradients (at most a couple lost)."""
    rng = np.random.default_rng(6)
    mean = _mean(rng)
    vote = DirectionVote(N, 0.2)
    rejected: Counter[str] = Counter()
    for step in range(120):
        senders = ["actor-1", "actor-2"] + (["guest-2", "actor-3"] if step >= 50 else [])
        for actor in senders:
            grad = rng.standard_normal(N).astype(np.float32) if actor == "guest-2" else None
            grad = _honest(rng, mean) if grad is None else grad
            try:
                vote.check(actor, grad, float(np.linalg.norm(grad)))
            except Rejected:
                rejected[actor] += 1
    assert rejected["guest-2"] == 70
    assert rejected["actor-3"] <= 2
    assert rejected["actor-1"] == rejected["actor-2"] == 0


def test_an_identity_out_of_agreement_has_no_say_in_the_norm_estimate() -> None:
    """Honest norms about 3.2 and 6.3; a screened guest's tiny ones would make the median of the
    three votes the lower honest one."""
    rng = np.random.default_rng(7)
    mean = _mean(rng)
    screen = PacketScreen(LearnerSettings(robust=True), N)
    scale = {"actor-1": 1.0, "actor-2": 2.0}
    for step in range(64):
        for actor in ("actor-1", "actor-2", "guest-2"):
            if actor == "guest-2":
                grad = rng.standard_normal(N).astype(np.float32)
                grad *= np.float32(0.1 / np.linalg.norm(grad))
            else:
                grad = _honest(rng, mean) * np.float32(scale[actor])
            packet = GradientPacket(actor_id=actor, seq=step, weights_version=0, env_steps=5)
            with contextlib.suppress(Rejected):
                screen.check(packet, {"grad": grad})
    assert screen.directions is not None and screen.directions.outliers == {"guest-2"}
    honest = float(np.linalg.norm(_honest(rng, mean)))
    assert screen.estimate() == pytest.approx(1.5 * honest, rel=0.05)
