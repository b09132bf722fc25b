"""seasnake/SnakeTarget-v0: the env contract, the friction model, the reward and the camera."""

from __future__ import annotations

import math
import warnings

import gymnasium as gym
import numpy as np
import pybullet as pb
import pytest
from gymnasium.utils.env_checker import check_env

from seasnake.common.envs.snake_target import OBS_SIZE, SnakeTargetEnv
from seasnake.common.sim.planar_snake import PlanarSnakeSim, PlanarSnakeSpec

ENV_ID = "seasnake/SnakeTarget-v0"


def serpenoid(step: int, dt: float = 0.05) -> np.ndarray:
    """A travelling wave head to tail (amplitude 0.8 rad, 1 Hz, 1.5 waves): a known gait."""
    phase = 2 * math.pi * step * dt - 2 * math.pi * 1.5 * np.arange(9) / 9
    return (0.8 * np.sin(phase) / (math.pi / 2)).astype(np.float32)


@pytest.mark.parametrize("camera", [False, True])
def test_passes_gymnasium_and_sb3_checkers(camera: bool) -> None:
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    env = gym.make(ENV_ID, camera=camera, obstacles=2)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # SB3's "36x36 for the default CnnPolicy" hint
        check_env(env.unwrapped, skip_render_check=False)
        sb3_check_env(env.unwrapped, warn=True)
    env.close()


def test_spaces_are_the_seeds_table() -> None:
    env = gym.make(ENV_ID)
    assert env.observation_space.shape == (OBS_SIZE,) == (29,)
    assert env.action_space.shape == (9,)
    assert np.all(env.action_space.low == -1) and np.all(env.action_space.high == 1)
    assert env.spec is not None and env.spec.max_episode_steps == 200
    obs, _ = env.reset(seed=0)
    assert obs.dtype == np.float32 and obs.shape == (29,)
    assert obs[-1] == pytest.approx(0.2)  # the target velocity is the last number
    env.close()
    cam = gym.make(ENV_ID, camera=True)
    obs, _ = cam.reset(seed=0)
    assert obs["state"].shape == (29,) and obs["image"].shape == (32, 32, 3)
    assert obs["image"].dtype == np.uint8
    cam.close()


def test_action_sets_joint_targets_scaled_to_half_pi() -> None:
    env = SnakeTargetEnv()
    env.reset(seed=0)
    target = np.array([0.5, -0.5, 0.25, 0, 0, 0, 0, -0.25, 1.0], dtype=np.float32)
    for _ in range(40):
        obs, *_ = env.step(target)
    np.testing.assert_allclose(obs[:9], target * math.pi / 2, atol=0.05)
    env.close()


def test_reward_is_the_decrease_of_head_to_target_distance() -> None:
    env = SnakeTargetEnv()
    _, info = env.reset(seed=3)
    previous, total = info["distance"], 0.0
    for step in range(30):
        _, reward, _, _, info = env.step(serpenoid(step))
        assert reward == pytest.approx(previous - info["distance"], abs=1e-9)
        head = np.asarray(info["head_xy"])
        assert info["distance"] == pytest.approx(float(np.hypot(*(head - env.target_xy))))
        previous = info["distance"]
        total += reward
    assert total == pytest.approx(env.target_distance - info["distance"], abs=1e-9)
    env.close()


def test_a_serpenoid_gait_reaches_the_target_and_terminates_with_success() -> None:
    env = gym.make(ENV_ID)
    env.reset(seed=0)
    for step in range(200):
        _, _, terminated, truncated, info = env.step(serpenoid(step))
        if terminated or truncated:
            break
    assert terminated and info["is_success"], info
    assert info["distance"] <= 0.25
    env.close()


def test_random_actions_do_not_launch_the_body() -> None:
    """Twitching joints must not move the snake far (a physics exploit DDPG would find)."""
    env = gym.make(ENV_ID)
    env.reset(seed=1)
    rng = np.random.default_rng(1)
    for _ in range(200):
        obs, _, terminated, truncated, info = env.step(rng.uniform(-1, 1, 9).astype(np.float32))
        assert np.isfinite(obs).all()
        if terminated or truncated:
            break
    assert float(np.hypot(*info["head_xy"])) < 1.0, info
    env.close()


def test_target_velocity_can_change_during_an_episode() -> None:
    env = gym.make(ENV_ID)
    obs, _ = env.reset(seed=0, options={"target_velocity": 0.1})
    assert obs[-1] == pytest.approx(0.1)
    env.unwrapped.set_target_velocity(0.35)
    obs, *_ = env.step(np.zeros(9, np.float32))
    assert obs[-1] == pytest.approx(0.35)
    with pytest.raises(ValueError):
        env.unwrapped.set_target_velocity(float("nan"))
    env.close()


def test_seeded_resets_repeat_exactly() -> None:
    runs = []
    for _ in range(2):
        env = SnakeTargetEnv(target_spread=0.5, obstacles=3)
        obs, _ = env.reset(seed=11)
        trace = [obs]
        for step in range(10):
            trace.append(env.step(serpenoid(step))[0])
        runs.append((np.array(trace), env.target_xy.copy(), list(env.obstacles)))
        env.close()
    np.testing.assert_array_equal(runs[0][0], runs[1][0])
    np.testing.assert_array_equal(runs[0][1], runs[1][1])
    assert runs[0][2] == runs[1][2] and len(runs[0][2]) == 3


def test_friction_is_anisotropic_with_the_configured_coefficients() -> None:
    """Slide the straight body along and across itself for one step: the deceleration is
    ``mu g`` with the tangential coefficient along the body, much more across it."""
    spec = PlanarSnakeSpec(mu_t=0.1, mu_n=0.6)
    sim = PlanarSnakeSim(spec)
    measured = []
    for axis in (0, 1):
        sim.reset(np.zeros(9), (5.0, 0.0))
        for _ in range(5):
            sim.step(np.zeros(9))  # settle on the ground
        velocity = [0.0, 0.0, 0.0]
        velocity[axis] = 1.0
        pb.resetBaseVelocity(sim.body_id, velocity, [0, 0, 0], physicsClientId=sim.client)
        sim.step(np.zeros(9))
        slowed = 1.0 - sim.head_velocity()[axis]
        measured.append(slowed / (spec.gravity * spec.control_dt))
    sim.close()
    mu_along, mu_across = measured
    assert mu_along == pytest.approx(0.1, rel=0.2)
    assert mu_across == pytest.approx(0.6, rel=0.2)


def test_env_rejects_friction_that_is_not_anisotropic() -> None:
    with pytest.raises(ValueError, match="mu_t < mu_n"):
        SnakeTargetEnv(mu_t=0.5, mu_n=0.5)


def test_head_camera_sees_the_red_target_ahead() -> None:
    env = SnakeTargetEnv(camera=True, target_distance=0.6, success_radius=0.1)
    obs, _ = env.reset(seed=0)
    image = obs["image"].astype(int)
    red = (image[..., 0] > 150) & (image[..., 1] < 80) & (image[..., 2] < 80)
    assert red.sum() >= 4, "the target ball should be in the head camera's view"
    columns = np.nonzero(red)[1]
    assert abs(columns.mean() - 15.5) < 6  # straight ahead: near the image's centre
    env.close()
