"""``seasnake/SnakeWindows-v0``: the checkers' contract, spaces, seeding, info and render."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest

import seasnake.common  # noqa: F401 - importing the package registers the environments
from seasnake.common.envs import SNAKE_WINDOWS_ID
from seasnake.common.envs.snake_windows import SnakeWindowsEnv

SHORT = {"peg_density": 20.0, "episode_seconds": 0.5}


def make(**kw: object) -> gym.Env:
    return gym.make(SNAKE_WINDOWS_ID, **{**SHORT, **kw})


def test_gymnasium_and_sb3_checkers_pass() -> None:
    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    env = make(render_mode="rgb_array", seed=3)
    with warnings.catch_warnings():
        # Both checkers warn about the unbounded force columns and the (6, 7) shape; neither
        # is an error (the forces have no physical bound worth clipping, the rows are windows).
        warnings.simplefilter("ignore", UserWarning)
        check_env(env.unwrapped, skip_render_check=False)
        sb3_check_env(env.unwrapped, warn=True)
    env.close()


def test_spaces_episode_length_reward_and_info() -> None:
    env = make(seed=1)
    assert env.observation_space.shape == (6, 7)
    assert env.action_space == gym.spaces.MultiDiscrete([9] * 6)
    obs, info = env.reset()
    assert obs.dtype == np.float32 and obs.shape == (6, 7)
    assert set(info) >= {"position", "progress"} and info["progress"] == 0.0
    # The spec's state: tau_mod of step 1, A = pi/2 and O = 3 pi before any step, A0, ws0.
    assert obs[:, 0] == pytest.approx(np.pi / 160 / (2 * np.pi / 1.8), rel=1e-5)
    assert obs[:, 1] == pytest.approx(np.pi / 2)
    assert obs[:, 2] == pytest.approx(3 * np.pi)
    assert obs[:, 5] == pytest.approx(np.pi / 4) and obs[:, 6] == pytest.approx(3 * np.pi)
    steps, done, rewards = 0, False, []
    while not done:
        obs, reward, terminated, truncated, info = env.step(np.full(6, 8))  # +dA, +dO
        assert -1.0 <= reward <= 1.0 and not terminated
        rewards.append(reward)
        steps += 1
        done = truncated
    assert steps == round(0.5 / (np.pi / 160))
    # 25 increments of +0.005 / +0.012 (window shifts move values between windows, not off).
    assert obs[:, 1].max() == pytest.approx(np.pi / 2 + steps * 0.005, abs=1e-5)
    assert info["position"].shape == (3,) and info["progress"] >= 0.0
    env.close()


def test_reset_seed_and_arena_seed_reproduce_the_episode() -> None:
    env = make()
    first = [env.reset(seed=11)[0]]
    actions = np.random.default_rng(0).integers(0, 9, size=(10, 6))
    first += [env.step(a)[0] for a in actions]
    again = [env.reset(seed=11)[0]]
    again += [env.step(a)[0] for a in actions]
    np.testing.assert_array_equal(np.array(first), np.array(again))
    _, info = env.reset(options={"arena_seed": 5})
    _, info_again = env.reset(seed=99, options={"arena_seed": 5})
    assert info["arena_seed"] == info_again["arena_seed"] == 5
    np.testing.assert_array_equal(info["position"], info_again["position"])
    env.close()


def test_render_shows_snake_and_pegs() -> None:
    env = make(render_mode="rgb_array", seed=2)
    env.reset()
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    red, _green, blue = (frame[..., i].astype(int) for i in range(3))
    snake = (red > 150) & (blue < 90) & (red - blue > 80)  # orange modules
    pegs = (blue > red + 15) & (red < 110)  # dark blue-grey pegs
    assert snake.sum() > 100
    assert pegs.sum() > 100
    env.close()


def test_bad_action_and_options_are_rejected_clearly() -> None:
    env = make()
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"integers in 0\.\.8"):
        env.step(np.full(6, 9))
    with pytest.raises(ValueError, match=r"integers in 0\.\.8"):
        env.step(np.zeros(5, dtype=np.int64))
    with pytest.raises(ValueError, match="render_mode"):
        SnakeWindowsEnv(render_mode="human")
    env.close()
