"""The cube snake of the online Q-learning seed: spaces, discretization, physics, checker."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from seasnake.common.envs.snake3joint import CubeSnakeEnv, action_moves, discretize
from seasnake.common.sim.snake3joint import CubeSnake, CubeSnakeSpec

HOLD_3 = 13  # base-3 digits (1, 1, 1): every joint holds its target


@pytest.mark.parametrize(
    ("env_id", "pairs", "nvec", "actions"),
    [
        ("seasnake/Snake3Joint-v0", 9_261_000, [7, 7, 7, 10, 10, 10], 27),
        ("seasnake/Snake2Joint-v0", 441_000, [7, 7, 10, 10, 10], 9),
    ],
)
def test_registered_env_has_the_seeds_sizes_and_passes_the_checker(
    env_id: str, pairs: int, nvec: list[int], actions: int
) -> None:
    env = gym.make(env_id)
    try:
        check_env(env.unwrapped, skip_render_check=True)
        assert env.unwrapped.state_action_pairs == pairs
        assert list(env.observation_space.nvec) == nvec
        assert env.action_space.n == actions
    finally:
        env.close()


def test_discretize_bins_joints_on_the_targets_and_orientation_in_36_degrees() -> None:
    angles = np.radians([-108.0, -17.9, 18.1, 107.0, 130.0])
    state = discretize(angles, np.array([0.0, 35.9, 36.0, 359.9, -1.0]))
    assert list(state) == [0, 3, 4, 6, 6, 0, 0, 1, 9, 9]


def test_action_digits_are_each_joints_move() -> None:
    assert list(action_moves(0, 3)) == [-1, -1, -1]
    assert list(action_moves(HOLD_3, 3)) == [0, 0, 0]
    assert list(action_moves(26, 3)) == [1, 1, 1]
    assert list(action_moves(5, 3)) == [1, 0, -1]  # 5 = 2 + 1 * 3 + 0 * 9


def test_targets_stop_at_the_108_degree_limits_and_the_joints_follow() -> None:
    env = CubeSnakeEnv()
    obs, _ = env.reset(seed=0)
    for _ in range(5):
        obs, *_ = env.step(26)  # +36 each time, five times: 180 degrees asked, 108 allowed
    _, _, _, _, info = env.step(HOLD_3)
    env.close()
    assert list(obs[:3]) == [6, 6, 6]
    assert np.allclose(np.degrees(info["joint_angles"]), 108.0, atol=5.0)


def test_reward_is_the_centre_of_mass_displacement_along_the_axis() -> None:
    env = CubeSnakeEnv(axis=(0.0, 1.0))
    _, info = env.reset(seed=0)
    rng = np.random.default_rng(1)
    total = 0.0
    for _ in range(40):
        before = info["position"]
        _, reward, terminated, _, info = env.step(int(rng.integers(27)))
        assert not terminated
        assert reward == pytest.approx(info["position"][1] - before[1], abs=1e-12)
        total += reward
    env.close()
    assert info["distance"] == pytest.approx(total, abs=1e-9)
    assert total != 0.0


def test_truncation_is_bookkeeping_and_continue_keeps_the_pose() -> None:
    env = CubeSnakeEnv(horizon=3)
    env.reset(seed=0)
    flags = [env.step(26)[3] for _ in range(3)]
    assert flags == [False, False, True]
    before = env._sim.centre_of_mass()  # type: ignore[union-attr]
    obs, info = env.reset(options={"continue": True})
    assert list(obs[:3]) == [6, 6, 6]  # still bent (3 x 36 = 108 degrees)
    assert np.allclose(info["position"], before)
    obs, _ = env.reset()  # a plain reset rebuilds the straight snake
    assert list(obs[:3]) == [3, 3, 3]
    env.close()


def test_same_actions_give_the_same_trajectory() -> None:
    def run() -> list[float]:
        env = CubeSnakeEnv()
        env.reset(seed=0)
        out = [env.step(a)[1] for a in (26, 0, 5, 17, 22, 3, 13, 9)]
        env.close()
        return out

    assert run() == run()


def test_ten_substeps_move_like_a_fine_simulation() -> None:
    """The chosen 10 sub-steps (20 ms) against 40 (5 ms): same random actions, same mean motion
    per iteration within 15 %, joints within a few degrees of their targets (bins are 36)."""
    moves = np.random.default_rng(0).integers(-1, 2, (300, 3))

    def motion(substeps: int) -> tuple[float, float]:
        snake = CubeSnake(CubeSnakeSpec(substeps=substeps))
        steps, errors = [], []
        for m in moves:
            before = snake.centre_of_mass()
            snake.step(m)
            steps.append(np.linalg.norm(snake.centre_of_mass()[:2] - before[:2]))
            errors.append(np.abs(snake.joint_angles() - snake.targets).max())
        snake.close()
        return float(np.mean(steps)), math.degrees(float(np.quantile(errors, 0.9)))

    coarse, coarse_err = motion(10)
    fine, _ = motion(40)
    assert coarse == pytest.approx(fine, rel=0.15)
    assert coarse > 0.005  # random actions do move the body
    assert coarse_err < 6.0


def test_bad_arguments_are_clear_errors() -> None:
    with pytest.raises(ValueError, match="horizon"):
        CubeSnakeEnv(horizon=0)
    with pytest.raises(ValueError, match="axis"):
        CubeSnakeEnv(axis=(0.0, 0.0))
    env = CubeSnakeEnv()
    with pytest.raises(RuntimeError, match="reset"):
        env.step(0)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="not in"):
        env.step(27)
    env.close()
