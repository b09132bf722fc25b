"""The A3C worker's mathematics: returns, losses and the pushed gradient (paper Eq. 9-10)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from seasnake.common.model import ActorCritic, ModelSpec, window_policy_spec
from seasnake.services.actors.a3c import (
    RolloutBuilder,
    a3c_loss,
    compute_gradient,
    discounted_returns,
    lambda_returns,
    policy_weights,
    state_values,
)
from seasnake.services.actors.offline import episode_returns, logged_batch
from seasnake.services.actors.settings import A3CSettings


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


# --- losses for logged (off-policy) data -------------------------------------------------------

OFF_POLICY = ("awr", "crr_binary", "truncated_is")


def _window_model(seed: int = 0) -> ActorCritic:
    torch.manual_seed(seed)
    return ActorCritic(window_policy_spec(value_activation="none"))


def test_offline_actors_use_the_logged_data_loss_and_on_policy_actors_the_papers() -> None:
    settings = A3CSettings()
    assert settings.policy_loss == "a3c"
    assert settings.for_logged_data().policy_loss == settings.offline_policy_loss == "awr"
    assert A3CSettings(offline_policy_loss="a3c").for_logged_data().policy_loss == "a3c"


def _policy_term_at(model: ActorCritic, kind: str, push: float) -> tuple[float, np.ndarray]:
    """Policy loss and gradient on a batch whose logged action (3) has logit ``-push`` below
    the others, with advantages of both signs."""
    with torch.no_grad():
        model.actor[-1].weight.zero_()
        model.actor[-1].bias.zero_()
        model.actor[-1].bias[3] = -push
    rng = np.random.default_rng(0)
    obs = rng.normal(size=(64, 7)).astype(np.float32)
    values = state_values(model, obs)
    returns = values + rng.normal(size=64) * 2.0
    settings = A3CSettings(policy_loss=kind, entropy_coef=0.0, value_coef=0.0)
    grad, stats = compute_gradient(model, obs, np.full(64, 3), returns, settings)
    return stats.policy_loss, grad


@pytest.mark.parametrize("kind", OFF_POLICY)
def test_off_policy_losses_stay_bounded_as_the_logged_action_becomes_impossible(
    kind: str,
) -> None:
    model = _window_model()
    norms = []
    for push in (0.0, 10.0, 100.0, 1e4):
        loss, grad = _policy_term_at(model, kind, push)
        assert np.isfinite(loss) and np.isfinite(grad).all()
        norms.append(float(np.linalg.norm(grad)))
        if kind in ("awr", "crr_binary"):
            # a weighted negative log-likelihood: never below 0, whatever pi(a) is
            assert loss >= 0.0
    # the output layer's bias gradient is mean_t w_t (pi - onehot): at most sqrt(2) * max_weight
    assert max(norms) <= np.sqrt(2) * A3CSettings().max_weight * 10
    if kind == "truncated_is":
        # its weight is pi(a) itself: the push stops once the logged action is improbable
        assert norms[-1] < 1e-6 and abs(loss) < 1e-6


def test_the_papers_loss_on_logged_actions_has_no_minimum() -> None:
    """The divergence the off-policy losses fix: with negative advantages, A3C's loss keeps
    falling (without bound) as the logged action becomes impossible."""
    model = _window_model()
    losses = [_policy_term_at(model, "a3c", push)[0] for push in (0.0, 100.0, 1e4)]
    assert losses[0] > losses[1] > losses[2] and losses[2] < -1e3


def test_awr_weights_are_clipped_and_never_negative() -> None:
    advantage = torch.tensor([-100.0, -1.0, 0.0, 1.0, 1000.0])
    settings = A3CSettings(policy_loss="awr", awr_beta=0.2)
    weights = policy_weights(advantage, torch.zeros(5), settings)
    assert (weights >= 0).all() and float(weights.max()) == pytest.approx(20.0)
    assert torch.all(weights[1:] >= weights[:-1])  # better actions weigh more
    binary = policy_weights(advantage, torch.zeros(5), A3CSettings(policy_loss="crr_binary"))
    assert binary.tolist() == [0.0, 0.0, 0.0, 1.0, 1.0]


@pytest.mark.parametrize("kind", OFF_POLICY)
def test_off_policy_losses_learn_the_best_logged_action(kind: str) -> None:
    """A deterministic logged controller that sweeps the 9 actions in turn, by a clock the
    window's state does not show; the best action (2 in context 0, 6 in context 1) earns 1, the
    others 0. Learning from its one-step episodes, the greedy policy takes the best action."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # 2 cores shared: a tiny network gains nothing from more
    try:
        model = _window_model(seed=1)
        optimizer = torch.optim.Adam(model.parameters(), lr=3e-3)
        rng = np.random.default_rng(0)
        best = np.array([2, 6])
        settings = A3CSettings(policy_loss=kind, entropy_coef=0.0)
        for step in range(200):
            context = rng.integers(2, size=126)
            obs = np.zeros((126, 7), dtype=np.float32)
            obs[np.arange(126), context] = 1.0
            actions = (np.arange(126) + step) % 9
            rewards = (actions == best[context]).astype(np.float64)
            grad, _ = compute_gradient(model, obs, actions, rewards, settings)
            model.load_flat_grads(grad)
            optimizer.step()
    finally:
        torch.set_num_threads(threads)
    probe = np.zeros((2, 7), dtype=np.float32)
    probe[[0, 1], [0, 1]] = 1.0
    assert model.act(probe, greedy=True).tolist() == [2, 6]


def test_lambda_returns_bootstrap_from_the_last_state() -> None:
    rewards = np.array([[1.0, 2.0, 3.0]])
    values = np.array([[0.0, 10.0, 20.0]])
    # R1 = 2 + 0.5 * 20 = 12 ; R0 = 1 + 0.5 * (0.5 * 10 + 0.5 * R1) = 6.5
    np.testing.assert_allclose(lambda_returns(rewards, values, 0.5, 0.5), [[6.5, 12.0]])
    np.testing.assert_allclose(lambda_returns(rewards, values, 0.5, 0.0), [[6.0, 12.0]])
    with pytest.raises(ValueError, match="L >= 2"):
        lambda_returns(np.ones((2, 1)), np.ones((2, 1)), 0.5, 0.5)


def test_logged_batches_keep_the_last_step_as_bootstrap_or_use_the_papers_return() -> None:
    model = _window_model()
    rng = np.random.default_rng(0)
    states = rng.normal(size=(6, 89, 7))
    actions = rng.integers(9, size=(6, 89))
    rewards = rng.normal(size=(6, 89))
    obs, logged, returns = logged_batch(model, states, actions, rewards, A3CSettings())
    assert obs.shape == (6, 88, 7) and logged.shape == returns.shape == (6, 88)
    values = state_values(model, states).reshape(6, 89)
    np.testing.assert_allclose(returns[:, -1], rewards[:, -2] + 0.995 * values[:, -1], rtol=1e-6)
    paper = A3CSettings(offline_lambda=None)
    obs, logged, returns = logged_batch(model, states, actions, rewards, paper)
    assert obs.shape == (6, 89, 7)
    np.testing.assert_allclose(returns, episode_returns(rewards, 0.995))
