"""The A3C worker's mathematics: returns, losses and the pushed gradient (paper Eq. 9-10)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from common.model import ActorCritic, ModelSpec, window_policy_spec
from services.actors.a3c import (
    RolloutBuilder,
    a3c_loss,
    compute_gradient,
    discounted_returns,
    state_values,
)
from services.actors.offline import episode_returns
from services.actors.settings import A3CSettings


def test_settings_default_to_the_paper() -> None:
    settings = A3CSettings()
    assert (settings.gamma, settings.n_steps, settings.entropy_coef) == (0.995, 89, 0.01)


def test_returns_bootstrap_from_the_last_value() -> None:
    returns = discounted_returns(np.array([1.0, 1.0, 1.0]), bootstrap=10.0, gamma=0.5)
    # R2 = 1 + 0.5*10, R1 = 1 + 0.5*R2, R0 = 1 + 0.5*R1
    np.testing.assert_allclose(returns, [3.0, 4.0, 6.0])


def test_returns_stop_at_episode_ends() -> None:
    returns = discounted_returns(
        np.array([1.0, 2.0, 3.0]), bootstrap=100.0, gamma=0.9, dones=np.array([False, True, False])
    )
    np.testing.assert_allclose(returns, [1.0 + 0.9 * 2.0, 2.0, 3.0 + 90.0])


def test_returns_per_row_share_the_reward_but_not_the_bootstrap() -> None:
    rewards = np.repeat(np.array([[1.0], [0.0]]), 3, axis=1)
    returns = discounted_returns(rewards, bootstrap=np.array([0.0, 1.0, 2.0]), gamma=0.5)
    np.testing.assert_allclose(returns, [[1.0, 1.25, 1.5], [0.0, 0.5, 1.0]])
    with pytest.raises(ValueError, match="per-row bootstrap"):
        discounted_returns(np.ones(3), bootstrap=np.ones(2), gamma=0.5)


def test_offline_episode_returns_end_at_the_last_step() -> None:
    rewards = np.array([[1.0, 0.0, 1.0], [0.0, 0.0, 2.0]])
    np.testing.assert_allclose(
        episode_returns(rewards, gamma=0.5), [[1.25, 0.5, 1.0], [0.5, 1.0, 2.0]]
    )


def _cartpole_model(seed: int = 0) -> ActorCritic:
    torch.manual_seed(seed)
    spec = ModelSpec(obs_dim=4, action_kind="discrete", n_actions=2, value_activation="none")
    return ActorCritic(spec)


def test_loss_is_the_papers_value_and_policy_terms() -> None:
    model = _cartpole_model()
    obs = torch.randn(5, 4)
    actions = torch.tensor([0, 1, 1, 0, 1])
    returns = torch.randn(5)
    settings = A3CSettings(entropy_coef=0.01, value_coef=0.5)
    loss, stats = a3c_loss(model, obs, actions, returns, settings)
    dist, values = model(obs)
    advantage = (returns - values).detach()
    policy = -(dist.log_prob(actions) * advantage).mean() - 0.01 * dist.entropy().mean()
    value = ((returns - values) ** 2).mean()
    assert float(loss.detach()) == pytest.approx(float((policy + 0.5 * value).detach()), rel=1e-6)
    assert stats.value_loss == pytest.approx(float(value.detach()), rel=1e-6)
    assert stats.entropy == pytest.approx(float(dist.entropy().mean().detach()), rel=1e-6)


def test_descending_the_gradient_favours_actions_with_positive_advantage() -> None:
    model = _cartpole_model()
    obs = np.zeros((8, 4), dtype=np.float32)
    actions = np.ones(8, dtype=np.int64)
    with torch.no_grad():
        _, value = model(torch.as_tensor(obs))
    returns = value.numpy() + 1.0  # every action 1 did better than expected
    before = model.flat_params().copy()
    grad, stats = compute_gradient(model, obs, actions, returns, A3CSettings(entropy_coef=0.0))
    assert grad.shape == (model.num_params(),) and np.isfinite(grad).all()
    assert stats.grad_norm == pytest.approx(float(np.linalg.norm(grad)), rel=1e-5)
    np.testing.assert_array_equal(model.flat_params(), before)  # the copy is not changed
    assert all(p.grad is None for p in model.parameters())
    prob = model(torch.zeros(1, 4))[0].probs[0, 1].item()
    model.load_flat_params(before - 0.1 * grad)
    assert model(torch.zeros(1, 4))[0].probs[0, 1].item() > prob


def test_gradient_clipping_bounds_the_pushed_norm() -> None:
    model = _cartpole_model()
    obs = np.random.default_rng(0).normal(size=(16, 4)).astype(np.float32)
    returns = np.full(16, 100.0)
    grad, stats = compute_gradient(
        model, obs, np.zeros(16, dtype=np.int64), returns, A3CSettings(max_grad_norm=0.5)
    )
    assert stats.grad_norm > 0.5
    assert float(np.linalg.norm(grad)) == pytest.approx(0.5, rel=1e-4)


def test_mismatched_batches_are_refused() -> None:
    model = _cartpole_model()
    with pytest.raises(ValueError, match="batch sizes differ"):
        compute_gradient(model, np.zeros((3, 4)), np.zeros(2), np.zeros(3), A3CSettings())


def test_row_rollouts_bootstrap_each_row_from_its_own_value() -> None:
    torch.manual_seed(0)
    model = ActorCritic(window_policy_spec(value_activation="none"))
    rng = np.random.default_rng(1)
    builder = RolloutBuilder()
    for _ in range(4):
        obs = rng.normal(size=(6, 7)).astype(np.float32)
        builder.append(obs, model.act(obs), 0.5, False)
    last = rng.normal(size=(6, 7)).astype(np.float32)
    rollout = builder.drain(last, last_done=False)
    assert len(builder) == 0
    returns = rollout.returns(model, gamma=0.9)
    assert returns.shape == (4, 6)
    bootstrap = state_values(model, last)
    np.testing.assert_allclose(returns[-1], 0.5 + 0.9 * bootstrap)
    grad, _ = compute_gradient(model, rollout.obs, rollout.actions, returns, A3CSettings())
    assert grad.shape == (model.num_params(),)


def test_terminated_rollouts_do_not_bootstrap() -> None:
    model = _cartpole_model()
    builder = RolloutBuilder()
    for _ in range(3):
        builder.append(np.zeros(4), np.int64(0), 1.0, False)
    rollout = builder.drain(np.ones(4), last_done=True)
    np.testing.assert_allclose(rollout.returns(model, gamma=0.5), [1.75, 1.5, 1.0])


def test_continuous_actions_sum_log_probabilities_over_dimensions() -> None:
    torch.manual_seed(0)
    spec = ModelSpec(obs_dim=3, action_kind="continuous", action_dim=2, value_activation="none")
    model = ActorCritic(spec)
    obs = np.zeros((4, 3), dtype=np.float32)
    actions = np.zeros((4, 2), dtype=np.float32)
    grad, stats = compute_gradient(model, obs, actions, np.ones(4), A3CSettings())
    assert grad.shape == (model.num_params(),) and np.isfinite(grad).all()
    with torch.no_grad():
        expected = float(model(torch.zeros(1, 3))[0].entropy().sum())
    assert stats.entropy == pytest.approx(expected)
