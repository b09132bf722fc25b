"""The DDPG/TD3 update as a pure module: targets, soft updates, delays, checks, persistence."""

from __future__ import annotations

import io

import numpy as np
import pytest
import torch

from seasnake.common.exploration import (
    ExplorationSettings,
    GaussianNoise,
    OrnsteinUhlenbeckNoise,
    exploring_action,
)
from seasnake.services.learner.ddpg import (
    BadBatch,
    DDPGAgent,
    DDPGSettings,
    ReplayBuffer,
    check_batch,
    soft_update,
)

LOW = np.array([-2.0, -1.0], np.float32)
HIGH = np.array([2.0, 1.0], np.float32)
SMALL = {"actor_hidden": (16, 16), "critic_hidden": (16, 16), "batch_size": 32}


def arrays(n: int = 32, obs_dim: int = 3, seed: int = 0) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    return {
        "obs": rng.normal(size=(n, obs_dim)).astype(np.float32),
        "action": rng.uniform(LOW, HIGH, size=(n, 2)).astype(np.float32),
        "reward": rng.normal(size=n).astype(np.float32),
        "next_obs": rng.normal(size=(n, obs_dim)).astype(np.float32),
        "terminated": rng.random(n) < 0.2,
    }


def agent(algorithm: str = "ddpg", **kw: object) -> DDPGAgent:
    return DDPGAgent(3, LOW, HIGH, DDPGSettings(algorithm=algorithm, **SMALL, **kw), seed=1)


def test_actor_outputs_stay_in_the_action_box() -> None:
    a = agent()
    with torch.no_grad():
        out = a.actor(torch.randn(1000, 3) * 100)
    assert (out >= torch.as_tensor(LOW)).all() and (out <= torch.as_tensor(HIGH)).all()


def test_ddpg_target_is_reward_plus_discounted_target_q_and_stops_at_termination() -> None:
    a = agent(gamma=0.9, reward_scale=2.0)
    batch = check_batch(arrays(), 3, LOW, HIGH)
    with torch.no_grad():
        q_next = a.critics_target[0](batch.next_obs, a.actor_target(batch.next_obs))
    expected = 2.0 * batch.reward + 0.9 * (1 - batch.terminated) * q_next
    torch.testing.assert_close(a.target(batch), expected)
    done = batch.terminated.bool()
    torch.testing.assert_close(a.target(batch)[done], 2.0 * batch.reward[done])


def test_td3_target_takes_the_smaller_twin_with_smoothed_actions_in_bounds() -> None:
    a = agent("td3", target_noise=0.0)
    assert len(a.critics) == 2 and a.settings.actor_every == 2
    batch = check_batch(arrays(), 3, LOW, HIGH)
    with torch.no_grad():
        next_action = a.actor_target(batch.next_obs)
        q1 = a.critics_target[0](batch.next_obs, next_action)
        q2 = a.critics_target[1](batch.next_obs, next_action)
    expected = batch.reward + 0.99 * (1 - batch.terminated) * torch.min(q1, q2)
    torch.testing.assert_close(a.target(batch), expected)
    # with noise, the target's actions are clipped into the box: a huge noise changes nothing
    # beyond the bounds (y stays finite and equal to the value at a box corner or inside)
    noisy = agent("td3", target_noise=100.0, noise_clip=100.0)
    assert torch.isfinite(noisy.target(batch)).all()


def test_soft_update_moves_targets_by_tau() -> None:
    source, target = torch.nn.Linear(2, 2), torch.nn.Linear(2, 2)
    before = [p.clone() for p in target.parameters()]
    soft_update(target, source, 0.25)
    for t, b, s in zip(target.parameters(), before, source.parameters(), strict=True):
        torch.testing.assert_close(t, 0.75 * b + 0.25 * s)


def test_td3_updates_the_actor_and_targets_every_second_critic_update() -> None:
    a = agent("td3")
    batch = check_batch(arrays(), 3, LOW, HIGH)
    actor_before = a.actor.flat_params().copy()
    target_before = [p.clone() for p in a.critics_target.parameters()]
    a.update(batch)
    assert a.updates == 1 and a.actor_updates == 0
    np.testing.assert_array_equal(a.actor.flat_params(), actor_before)
    for p, b in zip(a.critics_target.parameters(), target_before, strict=True):
        torch.testing.assert_close(p, b)
    a.update(batch)
    assert a.updates == 2 and a.actor_updates == 1
    assert not np.array_equal(a.actor.flat_params(), actor_before)


def test_ddpg_updates_the_actor_at_every_step() -> None:
    a = agent("ddpg")
    batch = check_batch(arrays(), 3, LOW, HIGH)
    for _ in range(3):
        losses = a.update(batch)
    assert a.actor_updates == 3 and np.isfinite(losses["critic"]) and np.isfinite(losses["actor"])


@pytest.mark.parametrize(
    ("change", "reason"),
    [
        (lambda d: d.pop("reward"), "missing"),
        (lambda d: d.update(obs=d["obs"][:, :2]), "wrong_shape"),
        (lambda d: d.update(action=d["action"][:-1]), "wrong_shape"),
        (lambda d: d["obs"].__setitem__((0, 0), np.nan), "not_finite"),
        (lambda d: d["reward"].__setitem__(3, np.inf), "not_finite"),
        (lambda d: d["action"].__setitem__((0, 0), 5.0), "action_out_of_bounds"),
        (lambda d: d.update(obs=np.array(["a"] * 32)), "wrong_shape"),
    ],
)
def test_bad_batches_are_rejected_with_a_reason(change, reason: str) -> None:
    data = arrays()
    change(data)
    with pytest.raises(BadBatch) as caught:
        check_batch(data, 3, LOW, HIGH)
    assert caught.value.reason == reason


def test_state_dict_round_trips_through_weights_only_torch_load() -> None:
    a = agent("td3")
    batch = check_batch(arrays(), 3, LOW, HIGH)
    for _ in range(4):
        a.update(batch)
    buffer = io.BytesIO()
    torch.save(a.state_dict(), buffer)
    buffer.seek(0)
    state = torch.load(buffer, weights_only=True)
    b = agent("td3")
    b.load_state_dict(state)
    assert (b.updates, b.actor_updates) == (4, 2)
    np.testing.assert_array_equal(a.actor.flat_params(), b.actor.flat_params())
    for x, y in zip(a.critics_target.parameters(), b.critics_target.parameters(), strict=True):
        torch.testing.assert_close(x, y)
    torch.manual_seed(7)
    la = a.update(batch)
    torch.manual_seed(7)
    lb = b.update(batch)
    assert la == lb  # optimizers restored too: the next step is identical
    np.testing.assert_array_equal(a.actor.flat_params(), b.actor.flat_params())
    with pytest.raises(ValueError):
        agent("ddpg").load_state_dict(state)


def test_noise_processes() -> None:
    rng = np.random.default_rng(0)
    gauss = np.array([GaussianNoise(2, 0.3, rng)() for _ in range(20_000)])
    assert gauss.std(axis=0) == pytest.approx([0.3, 0.3], rel=0.05)
    ou = OrnsteinUhlenbeckNoise(2, 0.2, np.random.default_rng(0), theta=0.15)
    xs = np.array([ou() for _ in range(20_000)])
    # stationary std of the OU process: sigma / sqrt(2 theta - theta^2) (dt = 1, discrete form)
    assert xs.std(axis=0) == pytest.approx([0.2 / np.sqrt(0.3 - 0.0225)] * 2, rel=0.15)
    lag1 = np.corrcoef(xs[:-1, 0], xs[1:, 0])[0, 1]
    assert lag1 == pytest.approx(0.85, abs=0.03)  # correlated in time, unlike Gaussian
    ou.reset()
    assert (ou.state == 0).all()
    assert ExplorationSettings(noise="ou").make_noise(2, rng).__class__ is OrnsteinUhlenbeckNoise


def test_exploring_action_is_clipped_to_the_box() -> None:
    a = agent()
    noise = GaussianNoise(2, 10.0, np.random.default_rng(0))
    for _ in range(50):
        act = exploring_action(a.actor, np.zeros(3), noise, LOW, HIGH)
        assert (act >= LOW).all() and (act <= HIGH).all() and act.dtype == np.float32


@pytest.mark.parametrize("algorithm", ["ddpg", "td3"])
def test_learns_a_one_step_bandit(algorithm: str) -> None:
    """Reward ``-(a - c(s))^2`` with a terminal step: the actor must find ``a = c(s)``."""
    rng = np.random.default_rng(0)
    torch.set_num_threads(1)
    buffer = ReplayBuffer(3, 2, 5000)
    centre = np.array([0.5, -0.3], np.float32)
    for _ in range(3000):
        obs = rng.normal(size=3).astype(np.float32)
        goal = centre + 0.3 * obs[:2]
        action = rng.uniform(LOW, HIGH).astype(np.float32)
        buffer.add(obs, action, -float(np.sum((action - goal) ** 2)), obs, True)
    a = DDPGAgent(
        3,
        LOW,
        HIGH,
        DDPGSettings(
            algorithm=algorithm,
            actor_hidden=(32, 32),
            critic_hidden=(64, 64),
            actor_lr=1e-3,
            critic_lr=1e-3,
            batch_size=128,
        ),
        seed=0,
    )
    for _ in range(600):
        a.update(check_batch(buffer.sample_arrays(64), 3, LOW, HIGH))
    test = rng.normal(size=(200, 3)).astype(np.float32)
    with torch.no_grad():
        acted = a.actor(torch.as_tensor(test)).numpy()
    error = np.abs(acted - (centre + 0.3 * test[:, :2])).mean()
    assert error < 0.15, error
