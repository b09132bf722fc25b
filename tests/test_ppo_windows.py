"""The window agents' PPO (services/learner/ppo_windows.py): its estimates, its update's
direction, the critic warm-up that leaves the policy alone, exploring starts, and a short real
run in the simulator that resumes from its checkpoint."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import torch

from seasnake.common.checkpoints import load_policy
from seasnake.common.envs.snake_windows import SnakeWindowsEnv
from seasnake.common.model import ActorCritic, window_policy_spec
from seasnake.services.learner.ppo_windows import (
    PPOSettings,
    body_values,
    gae,
    group_advantages,
    returns_to_go,
    train,
    update,
)


def test_gae_matches_the_recursion_by_hand():
    rewards = np.array([1.0, 0.0, 2.0], dtype=np.float32)
    values = np.array([0.5, 1.0, 1.5], dtype=np.float32)
    gamma, lam, last = 0.9, 0.8, 3.0
    d2 = 2.0 + gamma * last - 1.5
    d1 = 0.0 + gamma * 1.5 - 1.0
    d0 = 1.0 + gamma * 1.0 - 0.5
    expected = [d0 + gamma * lam * (d1 + gamma * lam * d2), d1 + gamma * lam * d2, d2]
    np.testing.assert_allclose(gae(rewards, values, last, gamma, lam), expected, rtol=1e-6)
    # lambda 1, gamma 1: the advantage is the return to go (with the bootstrap) minus the value
    np.testing.assert_allclose(
        gae(rewards, values, last, 1.0, 1.0), np.array([6.0, 5.0, 5.0]) - values, rtol=1e-6
    )


def test_group_advantages_cancel_what_the_group_shares():
    np.testing.assert_allclose(returns_to_go(np.array([1.0, 1.0]), 2.0, 0.5), [2.0, 2.0])
    shared = np.linspace(5.0, 1.0, 5)  # the arena's luck, the same for every member
    own = [np.array([1.0, 0, 0, 0, 0]), np.zeros(5), np.zeros(5)]
    advantages = group_advantages([shared + o for o in own])
    np.testing.assert_allclose(advantages[0], [1.0, 0, 0, 0, 0])
    np.testing.assert_allclose(advantages[1], [-0.5, 0, 0, 0, 0])
    # a member that ended early: later steps compare the members still running
    short = group_advantages([np.array([3.0, 2.0, 1.0]), np.array([1.0])])
    np.testing.assert_allclose(short[0], [2.0, 0.0, 0.0])
    np.testing.assert_allclose(short[1], [-2.0])


def _episodes(rng: np.random.Generator, count: int = 4, steps: int = 200) -> list[dict]:
    """Synthetic episodes: the shared reward is the number of windows that chose action 0."""
    episodes = []
    for _ in range(count):
        states = rng.normal([0.5, 1.6, 9.4, 0, 0, 0.8, 9.4], 0.3, (steps, 6, 7))
        actions = rng.integers(0, 9, (steps, 6))
        episodes.append({
            "states": states.astype(np.float32), "actions": actions,
            "rewards": (actions == 0).sum(axis=1).astype(np.float32),
            "final_state": states[-1].astype(np.float32), "terminated": True,
        })  # fmt: skip
    return episodes


def _probability_of_action_0(model: ActorCritic, episodes: list[dict]) -> float:
    with torch.no_grad():
        dist, _ = model(torch.as_tensor(np.concatenate([e["states"] for e in episodes])))
    return float(dist.probs[..., 0].mean())


def test_a_policy_step_moves_toward_the_rewarded_action_and_stays_within_the_clip():
    torch.manual_seed(0)
    model = ActorCritic(window_policy_spec())
    optimizer = torch.optim.Adam(model.parameters(), lr=3e-4)
    episodes = _episodes(np.random.default_rng(1))
    # gamma 0: each step's advantage is its own reward minus the value, so action 0 is better
    settings = PPOSettings(gamma=0.0, gae_lambda=0.0, target_kl=None, epochs=4)
    before = _probability_of_action_0(model, episodes)
    stats = update(model, optimizer, episodes, settings, True, torch.Generator().manual_seed(0))
    after = _probability_of_action_0(model, episodes)
    assert before == pytest.approx(1 / 9, abs=0.03) and after > before * 1.05
    assert 0 <= stats["clipped"] < 0.5 and stats["kl"] >= 0 and math.isfinite(stats["value_loss"])


def test_critic_warm_up_changes_the_critic_only_and_lowers_the_value_loss():
    torch.manual_seed(0)
    model = ActorCritic(window_policy_spec())
    optimizer = torch.optim.Adam(model.parameters(), lr=1e-3)
    episodes = _episodes(np.random.default_rng(2))
    for episode in episodes:  # a reward the states predict: the windows' first features
        episode["rewards"] = 2 * episode["states"][:, :, 0].sum(axis=1)
    actor = [p.detach().clone() for p in model.actor.parameters()]
    settings = PPOSettings(gamma=0.0, gae_lambda=0.0)
    generator = torch.Generator().manual_seed(0)
    first = update(model, optimizer, episodes, settings, False, generator)["value_loss"]
    for _ in range(20):
        last = update(model, optimizer, episodes, settings, False, generator)["value_loss"]
    assert all(torch.equal(a, p) for a, p in zip(actor, model.actor.parameters(), strict=True))
    assert last < 0.5 * first
    # the body value is the mean of the window values
    states = torch.as_tensor(episodes[0]["states"][:3])
    with torch.no_grad():
        _, per_window = model(states)
        np.testing.assert_allclose(body_values(model, states), per_window.mean(-1), rtol=1e-6)


def test_an_exploring_start_sets_every_windows_desired_shape():
    env = SnakeWindowsEnv(episode_seconds=1.0)
    try:
        obs, _ = env.reset(options={"arena_seed": 3, "start_shape": (1.3, 8.0)})
        np.testing.assert_allclose(obs[:, 1:3], np.tile([1.3, 8.0], (6, 1)), rtol=1e-6)
        obs, _ = env.reset(options={"arena_seed": 3})  # the next reset is the nominal start
        np.testing.assert_allclose(obs[:, 1:3], np.tile([math.pi / 2, 3 * math.pi], (6, 1)))
        with pytest.raises(ValueError, match="below the robot's limits"):
            env.reset(options={"arena_seed": 3, "start_shape": (1.3, 0.1)})
    finally:
        env.close()


def test_a_short_run_writes_progress_and_checkpoints_and_resumes(tmp_path):
    settings = PPOSettings(
        iterations=2, episodes_per_iteration=2, episode_seconds=2.0, workers=2,
        critic_warmup_iterations=1, validate_every=2, validation_arrays=2,
    )  # fmt: skip
    train(settings, tmp_path, log=lambda _: None)
    rows = [json.loads(line) for line in (tmp_path / "progress.jsonl").read_text().splitlines()]
    assert [r["iteration"] for r in rows] == [1, 2]
    assert [r["policy_step"] for r in rows] == [False, True]
    for mode in ("validation", "validation_sampled"):  # greedy and sampled both recorded
        assert math.isfinite(rows[1][f"{mode}_mean"]) and rows[1][f"{mode}_mean"] > 0
    assert all(0.0 <= r["grad_clipped"] <= 1.0 for r in rows)
    assert all(6.5 < r["mean_frequency"] < 10.5 for r in rows)  # exploring starts in (7, 10)
    best = load_policy(tmp_path / "best.pt")
    assert isinstance(best, ActorCritic) and best.spec.rows == 6
    logs: list[str] = []
    train(settings.model_copy(update={"iterations": 3}), tmp_path, log=logs.append)
    assert logs[0].startswith("resumed from") and "iteration 2" in logs[0]
    rows = [json.loads(line) for line in (tmp_path / "progress.jsonl").read_text().splitlines()]
    assert [r["iteration"] for r in rows] == [1, 2, 3]
    assert sorted(p.name for p in (tmp_path / "checkpoints").iterdir()) == [
        "learner-000000000002.pt", "learner-000000000003.pt",
    ]  # fmt: skip
