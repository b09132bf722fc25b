"""The arm environments (ArmTrack-v0, PlanarArm-v0), their reward and the tracking protocol."""

from __future__ import annotations

import math
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import seasnake.common  # noqa: F401 - registers the seasnake/* ids
from seasnake.common.envs.arm_reach import distance_reward
from seasnake.common.sim.ur5_arm import ArmSpec, UR5Arm, dh_forward, new_client
from seasnake.common.tracking import SHAPES_2D, SHAPES_3D, jacobian_policy, path_points, track

ARMS = {"seasnake/ArmTrack-v0": SHAPES_3D, "seasnake/PlanarArm-v0": SHAPES_2D}


@pytest.fixture(params=sorted(ARMS))
def env(request: pytest.FixtureRequest):
    made = gym.make(request.param).unwrapped
    made.reset(seed=0)
    yield made
    made.close()


def test_the_pybullet_arm_is_the_ur5_dh_chain() -> None:
    """Every link frame PyBullet computes is the DH frame numpy computes, for random angles."""
    spec = ArmSpec()
    arm = UR5Arm(new_client(spec), spec)
    rng = np.random.default_rng(1)
    for _ in range(20):
        q = rng.uniform(arm.lower, arm.upper)
        arm.reset(q)
        np.testing.assert_allclose(arm.frame_origins(), dh_forward(arm.full_angles(q))[1:],
                                   atol=1e-6)  # fmt: skip
    # at zero angles the UR5 lies along -x: reach a2 + a3, height d1 - d5, depth d4 + d6
    flange = dh_forward(np.zeros(6))[-1]
    np.testing.assert_allclose(flange, [-0.81725, -0.19145, -0.005491], atol=1e-6)


def test_both_arms_pass_the_environment_checkers(env) -> None:
    check_env(env)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        sb3_check_env(env)
    # the only remark allowed: ArmTrack keeps the seed's +-0.5 rad deltas instead of [-1, 1]
    remarks = [str(w.message) for w in caught if "symmetric and normalized" not in str(w.message)]
    assert remarks == []


def test_observation_is_points_differences_and_on_goal_flag(env) -> None:
    obs, info = env.reset(seed=3)
    n = env.n_points * env.dims
    assert obs.shape == (2 * n + 1,) == env.observation_space.shape
    assert obs.shape[0] == {3: 31, 2: 13}[env.dims]
    points = env.points()
    np.testing.assert_allclose(obs[:n], points.ravel(), atol=1e-6)
    np.testing.assert_allclose(obs[n : 2 * n], (env.goal - points).ravel(), atol=1e-6)
    assert obs[-1] == float(info["distance"] <= env.threshold) == 0.0
    # at the goal itself the flag is up
    obs, _ = env.reset(options={"goal": env.end_effector()})
    assert obs[-1] == 1.0


def test_distance_term_of_the_final_reward() -> None:
    assert distance_reward(0.0, 0.1) == 100.0
    assert distance_reward(0.1, 0.1) == 0.0
    assert distance_reward(0.075, 0.1) == pytest.approx(50.0)
    assert distance_reward(0.3, 0.1) == pytest.approx(-2.0)


def test_final_reward_penalizes_motion_and_pays_the_arrive_bonus(env) -> None:
    env.reset(options={"goal": env.end_effector()})  # start on the goal
    zero = np.zeros(env.action_space.shape, dtype=np.float32)
    rewards = []
    for step in range(env.arrive_steps):
        _, reward, terminated, truncated, info = env.step(zero)
        rewards.append(reward)
        assert terminated == (step == env.arrive_steps - 1) and not truncated
    r_d = distance_reward(0.0, env.threshold)
    assert rewards[:-1] == pytest.approx([r_d] * (env.arrive_steps - 1))
    assert rewards[-1] == pytest.approx(r_d + env.arrive_steps * r_d)  # bonus = sum of r_d
    # a move away costs its joint motion on top of the distance term
    env.reset(options={"goal": env.end_effector()})
    action = np.full(env.action_space.shape, 0.1, dtype=np.float32)
    q0 = env.joint_angles()
    _, reward, *_, info = env.step(action)
    moved = np.abs(env.joint_angles() - q0).sum()
    assert moved == pytest.approx(0.1 * action.size, rel=1e-6)
    assert reward == pytest.approx(distance_reward(info["distance"], env.threshold) - moved)


def test_original_reward_is_the_negative_distance() -> None:
    env = gym.make("seasnake/ArmTrack-v0", reward="original").unwrapped
    env.reset(seed=5)
    for _ in range(5):
        _, reward, _, _, info = env.step(env.action_space.sample())
        assert reward == pytest.approx(-info["distance"])
    env.close()


def test_episodes_last_100_steps_unless_the_arm_arrives(env) -> None:
    env.reset(seed=2)
    env.action_space.seed(2)
    outcomes = [env.step(env.action_space.sample())[2:4] for _ in range(100)]
    assert outcomes[:-1] == [(False, False)] * 99 and outcomes[-1] == (False, True)


def test_random_goals_are_reachable_by_construction(env) -> None:
    """Each goal is where the end-effector is at some joint angles within the limits."""
    for _ in range(50):
        q, goal = env._sample_reachable()
        env.reset(options={"goal": goal, "joints": q})
        assert env.distance() < 1e-6
        if env.dims == 3:
            assert goal[2] >= env.min_goal_height
        assert np.hypot(goal[0], goal[1]) >= env.min_goal_radius


def test_tracking_accuracy_separates_a_controller_from_random_actions(env) -> None:
    shapes = ARMS["seasnake/ArmTrack-v0" if env.dims == 3 else "seasnake/PlanarArm-v0"]
    for shape in shapes:
        result = track(env, jacobian_policy(env), shape)
        assert result.accuracy == 1.0, shape
        assert (
            len(result.targets) == len(result.final_positions) == len(path_points(shape, env.dims))
        )
    random_result = track(env, lambda _obs: env.action_space.sample(), shapes[0])
    assert random_result.accuracy < 0.2


def test_paths_lie_inside_the_workspace() -> None:
    for shape in SHAPES_3D:
        points = path_points(shape, 3)
        assert points.shape == (60, 3) and points[:, 2].min() > 0.1
        assert np.linalg.norm(points, axis=1).max() < 0.9
    for shape in SHAPES_2D:
        assert np.linalg.norm(path_points(shape, 2), axis=1).max() < 0.9
    with pytest.raises(ValueError, match="unknown 3-D shape"):
        path_points("semicircle", 3)


def test_bad_settings_and_goals_are_refused() -> None:
    with pytest.raises(ValueError, match="reward"):
        gym.make("seasnake/PlanarArm-v0", reward="nope")
    env = gym.make("seasnake/PlanarArm-v0").unwrapped
    with pytest.raises(ValueError, match="goal"):
        env.reset(options={"goal": [math.nan, 0.0]})
    with pytest.raises(ValueError, match="goal"):
        env.reset(options={"goal": [0.0, 0.0, 0.0]})


def test_eval_track_command_reports_accuracy_and_refuses_bad_input(tmp_path) -> None:
    import json
    import subprocess
    import sys

    def run(*args: str) -> subprocess.CompletedProcess:
        return subprocess.run(
            [sys.executable, "-m", "seasnake.cli.app", "eval-track", *args],
            capture_output=True, text=True, timeout=300,
        )  # fmt: skip

    done = run("--arm", "planar", "--shape", "semicircle", "--json", "--plot-dir", str(tmp_path))
    assert done.returncode == 0, done.stderr
    shapes = json.loads(done.stdout)["shapes"]
    assert shapes["semicircle"]["accuracy"] == 1.0 and shapes["semicircle"]["points"] == 60
    assert (tmp_path / "track-semicircle.png").stat().st_size > 10_000
    for bad, message in (
        (["--shape", "semicircle"], "not a path of the arm arm"),
        (["--arm", "elbow"], "--arm must be one of"),
        (["--policy", str(tmp_path / "none")], "no such checkpoint"),
    ):
        refused = run(*bad)
        assert refused.returncode == 2 and message in refused.stderr, refused.stderr
        assert "Traceback" not in refused.stderr
