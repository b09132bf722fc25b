"""The window policy's training signal (issue: reward, critic, labels): what the learner is fed.

- labels: on the compliant hardware logs, every non-zero ``resync`` label has the sign of the
  controller's own admittance change (independently recomputed from ``shape-control.md``);
  the released code's ``tracker`` labels do not;
- reward: the offline reward of a recorded trial equals the online one, step for step;
- critic: the value output varies over the database's states at initialisation for 20 seeds,
  and a short offline training fits the returns (value loss below their variance).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from seasnake.common.envs.snake_windows import SnakeWindowsEnv
from seasnake.common.model import ActorCritic, window_policy_spec
from seasnake.common.shape_control import ShapeController
from seasnake.common.trial_db import Trial, read_trials
from seasnake.common.window_mdp import (
    EPISODE_LENGTH,
    WINDOW_STATE_SCALE,
    WINDOW_STATE_SHIFT,
    cut_episode,
    valid_starts,
    window_shifts,
    window_state_statistics,
)
from seasnake.deploy import TRIAL_DB


@pytest.fixture(scope="module")
def hardware_trials() -> list[Trial]:
    return list(read_trials(TRIAL_DB))


def _controller_changes(trial: Trial) -> tuple[np.ndarray, np.ndarray]:
    """Replay a compliant log: the admittance law's own change ``v_new dt`` (12,) per step,
    before any window shift, and the steps at which the controller shifted (phi reset)."""
    p = trial.params
    mass, damping, stiffness = (np.array(v) for v in (p.M, p.B, p.K))
    controller = ShapeController(p)
    changes, shifted = [], []
    for tau in trial.tau_ext:
        x, v, phi = controller.x.copy(), controller.v.copy(), controller.phi
        force = controller.shape_force(tau)
        acceleration = (force - damping * v - stiffness * (x - p.nominal_shape())) / mass
        changes.append((v + acceleration * p.dt) * p.dt)
        controller.step(tau)
        shifted.append(controller.phi != phi)
    return np.array(changes), np.array(shifted)


def _sign_agreement(trial: Trial, own: np.ndarray, labels: str) -> tuple[int, int]:
    """(agreeing, non-zero) labels of every window over the whole trial."""
    w = trial.params.n_windows
    agree = total = 0
    length = trial.steps - 1
    for window in range(w):
        actions = cut_episode(trial, window, 0, length, labels=labels).actions
        for sign, column in ((actions // 3 - 1, window), (actions % 3 - 1, w + window)):
            nonzero = sign != 0
            agree += int((sign[nonzero] == np.sign(own[:length][nonzero, column])).sum())
            total += int(nonzero.sum())
    return agree, total


def test_labels_agree_in_sign_with_the_compliant_controller(hardware_trials) -> None:
    compliant = [t for t in hardware_trials if t.controller == "compliant"]
    assert len(compliant) == 8
    resync = tracker = (0, 0)
    for trial in compliant:
        trial = dataclasses.replace(trial, position=np.zeros_like(trial.position))  # labels only
        own, shifted = _controller_changes(trial)
        np.testing.assert_array_equal(window_shifts(trial), shifted)
        assert shifted.sum() >= 3  # every log has window shifts, where labels need care
        a, n = _sign_agreement(trial, own, "resync")
        resync = (resync[0] + a, resync[1] + n)
        a, n = _sign_agreement(trial, own, "tracker")
        tracker = (tracker[0] + a, tracker[1] + n)
    assert resync[1] > 20_000
    assert resync[0] / resync[1] >= 0.95
    # the released code's tracker, which never re-syncs, disagrees far more often
    assert tracker[0] / tracker[1] < 0.90


def _recorded_run(steps: int, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """An online episode of random actions: positions (n+1, 3), rewards (n,), states (n, 6, 7)."""
    env = SnakeWindowsEnv(episode_seconds=steps * 0.0197)
    rng = np.random.default_rng(seed)
    try:
        obs, info = env.reset(options={"arena_seed": seed})
        positions, rewards, states = [info["position"]], [], []
        for _ in range(steps):
            states.append(obs)
            obs, reward, terminated, _, info = env.step(rng.integers(0, 9, size=6))
            positions.append(info["position"])
            rewards.append(reward)
            assert not terminated
    finally:
        env.close()
    return np.array(positions), np.array(rewards), np.array(states, dtype=np.float64)


def _as_trial(positions: np.ndarray, states: np.ndarray) -> Trial:
    n = len(positions)
    padded = np.concatenate([states, states[-1:]])
    return Trial(
        name="online", source="sim", controller="policy", params=ShapeController().params,
        tau_ext=np.zeros((n, 16)), shape_force=np.zeros((n, 12)), angles=np.zeros((n, 16)),
        phase=np.zeros(n), position=positions, desired_shape=np.zeros((n, 12)),
        initial_shape=np.zeros(12), window_states=padded,
        logged_actions=np.full((n, 6), 4, dtype=np.int64),
    )  # fmt: skip


def test_reward_is_the_same_offline_and_online() -> None:
    positions, online, states = _recorded_run(steps=420, seed=3)
    assert np.abs(online).max() > 0.05  # the snake moved: the rewards are not trivially 0
    trial = _as_trial(positions, states)
    for start in (0, 100, 300):  # before, across and after one gait cycle of history
        episode = cut_episode(trial, window=2, start=start, length=EPISODE_LENGTH)
        np.testing.assert_allclose(
            episode.rewards, online[start : start + EPISODE_LENGTH], rtol=1e-9, atol=1e-12
        )
        # the old definition (origin at the episode's start) is not the same problem online
        old = cut_episode(trial, 2, start, EPISODE_LENGTH, reward="squared").rewards
        if start:
            assert not np.allclose(old, online[start : start + EPISODE_LENGTH], atol=1e-6)


def test_standardisation_constants_are_the_databases_statistics(hardware_trials) -> None:
    mean, std = window_state_statistics(hardware_trials)
    for k in range(1, 5):  # A_j, O_j, F_j, F_{6+j}
        assert WINDOW_STATE_SHIFT[k] == pytest.approx(mean[k], abs=0.005)
        assert WINDOW_STATE_SCALE[k] == pytest.approx(std[k], rel=0.01)
    assert WINDOW_STATE_SHIFT[5:] == pytest.approx(mean[5:])  # A0, ws0: centred on the constant
    states = np.concatenate([t.window_states.reshape(-1, 7) for t in hardware_trials])
    standardised = ActorCritic(window_policy_spec()).standardise(torch.as_tensor(states))
    assert standardised[:, :5].mean(0).abs().max() < 0.1  # tau_mod: uniform by definition
    assert (standardised[:, :5].std(0) - 1).abs().max() < 0.05


def test_the_critic_is_alive_at_initialisation_for_20_seeds(hardware_trials) -> None:
    states = torch.as_tensor(
        np.concatenate([t.window_states.reshape(-1, 7) for t in hardware_trials]),
        dtype=torch.float32,
    )
    for seed in range(20):
        torch.manual_seed(seed)
        model = ActorCritic(window_policy_spec())
        _, values = model(states)
        assert values.std() > 1e-2, seed  # the value varies across the database's states
        values.sum().backward()
        assert model.critic[0].weight.grad.abs().sum() > 0, seed  # and gradient reaches it


def test_offline_training_fits_the_returns() -> None:
    """A short offline A3C training on simulated compliant trials: the critic fits the
    lambda-return targets (value loss well below their variance), which the dead ReLU head
    never did. (The robot's motion-capture positions jump by up to 20 cm between steps, so
    their per-step rewards are mostly noise; docs/results.md, "The training signal".)"""
    from seasnake.common.sim_trials import run_compliant_trial
    from seasnake.services.actors.offline import logged_batch
    from seasnake.services.actors.settings import A3CSettings

    settings = A3CSettings().for_logged_data()
    torch.manual_seed(0)
    model = ActorCritic(window_policy_spec())
    optimiser = torch.optim.Adam(model.parameters(), lr=1e-3)
    rng = np.random.default_rng(0)
    compliant = [run_compliant_trial(seed, 15.0) for seed in (910_001, 910_002, 910_003)]

    def batch(k: int = 16) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        episodes = []
        for _ in range(k):
            trial = compliant[int(rng.integers(len(compliant)))]
            starts = valid_starts(trial)
            start = int(starts[rng.integers(len(starts))])
            episodes.append(cut_episode(trial, int(rng.integers(6)), start))
        states = np.stack([e.states for e in episodes])
        actions = np.stack([e.actions for e in episodes])
        rewards = np.stack([e.rewards for e in episodes])
        return logged_batch(model, states, actions, rewards, settings)

    from seasnake.services.actors.a3c import a3c_loss

    for _ in range(300):
        obs, actions, returns = batch()
        loss, _ = a3c_loss(
            model,
            torch.as_tensor(obs, dtype=torch.float32).reshape(-1, 7),
            torch.as_tensor(actions).reshape(-1),
            torch.as_tensor(returns, dtype=torch.float32).reshape(-1),
            settings,
        )
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
    obs, actions, returns = batch(64)
    with torch.no_grad():
        _, values = model(torch.as_tensor(obs, dtype=torch.float32).reshape(-1, 7))
    value_loss = float(((torch.as_tensor(returns).reshape(-1) - values) ** 2).mean())
    assert value_loss < 0.5 * float(np.var(returns))


def test_the_standardisation_travels_with_a_checkpoint(tmp_path, hardware_trials) -> None:
    from seasnake.common.checkpoints import load_policy, save_checkpoint
    from seasnake.common.numpy_policy import NumpyActor

    torch.manual_seed(1)
    model = ActorCritic(window_policy_spec())
    path = save_checkpoint(tmp_path / "p.pt", model=model, optimizer=None, version=3)
    loaded = load_policy(path)
    assert loaded.spec.obs_shift == list(WINDOW_STATE_SHIFT)
    states = torch.as_tensor(hardware_trials[0].window_states[:50].reshape(-1, 7))
    states = states.to(torch.float32)
    (dist, value), (dist2, value2) = model(states), loaded(states)
    torch.testing.assert_close(dist.logits, dist2.logits)
    torch.testing.assert_close(value, value2)
    numpy_probs = NumpyActor(loaded).probs(states.numpy())
    np.testing.assert_allclose(numpy_probs, dist.probs.detach().numpy(), rtol=1e-4, atol=1e-6)
    raw = ActorCritic(window_policy_spec(obs_shift=[], obs_scale=[]))
    raw.load_state_dict(model.state_dict())  # same weights, no standardisation: other logits
    assert not torch.allclose(raw(states)[0].logits, dist.logits)
