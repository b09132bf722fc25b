"""``seasnake/SnakeTarget-v0``: a joint-level planar snake that learns to crawl to a target.

The environment of "Locomotion Control Framework for Snake-like Robot using Deep Reinforcement
Learning" on :mod:`seasnake.common.sim.planar_snake` (10 equal links, 9 joints about the
vertical, anisotropic Coulomb friction ``mu_t < mu_n``). A target lies ``target_distance`` m
ahead of the head (optionally offset sideways by up to ``target_spread``); obstacles are
optional cylinders between the two.

- **Observation** (the seed's Table 1, 29 float32): 9 joint angles (rad), 9 joint velocities
  (rad/s), the head link's speed (m/s), 9 joint torques (N m), and the target velocity (m/s), a
  setting that can be changed during an episode (:meth:`SnakeTargetEnv.set_target_velocity`,
  or ``reset(options={"target_velocity": v})``). With ``camera=True`` the observation is a
  ``Dict``: ``state`` (the 29 numbers) and ``image``, a 32x32 RGB view of a head camera with a
  90-degree field of view (uint8, channels last).
- **Action**: 9 joint position targets, ``a`` in ``[-1, 1]`` scaled to ``a pi/2`` rad.
- **Reward**: ``r = d_i - d_{i+1}``, the decrease of the head's distance to the target over the
  step (m).
- **End**: terminated when the head is within ``success_radius`` of the target
  (``info["is_success"]``, SB3's convention); truncated after 200 steps (10 s) by the
  registration's time limit. A step whose physics produced non-finite numbers also terminates
  (reward 0), rather than passing NaN on.

``info``: ``distance`` (m), ``head_xy``, ``is_success``.
"""

from __future__ import annotations

import math
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from seasnake.common.sim.planar_snake import PlanarSnakeSim, PlanarSnakeSpec

N_JOINTS = 9
OBS_SIZE = 3 * N_JOINTS + 2  # 29
IMAGE_SIZE = 32
CAMERA_FOV_DEG = 90.0


def observation_bounds(max_torque: float) -> tuple[np.ndarray, np.ndarray]:
    """Bounds of the 29 numbers (observations are clipped into them)."""
    angle, speed, head, target = math.pi, 50.0, 20.0, 10.0
    torque = max_torque * 1.5
    high = np.array(
        [angle] * N_JOINTS + [speed] * N_JOINTS + [head] + [torque] * N_JOINTS + [target],
        dtype=np.float32,
    )
    low = -high
    low[2 * N_JOINTS] = 0.0  # the head's speed
    return low, high


class SnakeTargetEnv(gym.Env):
    """A 10-link planar snake whose 9 joint targets are the action; reward: approach."""

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": 20}

    def __init__(
        self,
        target_distance: float = 2.0,
        target_spread: float = 0.0,
        success_radius: float = 0.25,
        target_velocity: float = 0.2,
        obstacles: int = 0,
        obstacle_radius: float = 0.05,
        camera: bool = False,
        mu_t: float | None = None,
        mu_n: float | None = None,
        snake: PlanarSnakeSpec | None = None,
        render_mode: str | None = None,
    ) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        if not target_distance > success_radius > 0:
            raise ValueError("need target_distance > success_radius > 0")
        if obstacles < 0 or target_spread < 0:
            raise ValueError("obstacles and target_spread must not be negative")
        spec = snake if snake is not None else PlanarSnakeSpec()
        friction = {k: v for k, v in (("mu_t", mu_t), ("mu_n", mu_n)) if v is not None}
        if friction:
            spec = spec.model_copy(update=friction)
            spec = PlanarSnakeSpec.model_validate(spec.model_dump())  # re-check the values
        if spec.n_links != N_JOINTS + 1:
            raise ValueError(f"SnakeTarget-v0 has {N_JOINTS + 1} links, got {spec.n_links}")
        if not spec.mu_t < spec.mu_n:
            raise ValueError(f"the snake needs mu_t < mu_n, got {spec.mu_t} and {spec.mu_n}")
        self.spec_snake = spec
        self.target_distance = float(target_distance)
        self.target_spread = float(target_spread)
        self.success_radius = float(success_radius)
        self.target_velocity = float(target_velocity)
        self.n_obstacles = int(obstacles)
        self.obstacle_radius = float(obstacle_radius)
        self.camera = bool(camera)
        self.render_mode = render_mode

        self.action_space = spaces.Box(-1.0, 1.0, shape=(N_JOINTS,), dtype=np.float32)
        low, high = observation_bounds(spec.max_torque)
        self._low, self._high = low, high
        state_space = spaces.Box(low, high, dtype=np.float32)
        if self.camera:
            image = spaces.Box(0, 255, shape=(IMAGE_SIZE, IMAGE_SIZE, 3), dtype=np.uint8)
            self.observation_space: spaces.Space = spaces.Dict(
                {"state": state_space, "image": image}
            )
        else:
            self.observation_space = state_space
        self.sim = PlanarSnakeSim(spec)
        self.target_xy = np.array([self.target_distance, 0.0])
        self.obstacles: list[tuple[float, float, float]] = []
        self._distance = self.target_distance

    # gymnasium API ---------------------------------------------------------------------------
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Any, dict[str, Any]]:
        super().reset(seed=seed)
        options = options or {}
        if "target_velocity" in options:
            self.set_target_velocity(options["target_velocity"])
        rng = self.np_random
        lateral = rng.uniform(-self.target_spread, self.target_spread) if self.target_spread else 0
        self.target_xy = np.array([self.target_distance, float(lateral)])
        self.obstacles = self._place_obstacles(rng)
        angles = rng.uniform(-0.05, 0.05, N_JOINTS)
        self.sim.reset(angles, (float(self.target_xy[0]), float(self.target_xy[1])), self.obstacles)
        self._distance = self._head_distance()
        return self._observation(), self._info(False)

    def step(self, action: np.ndarray) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        action = np.asarray(action, dtype=np.float64).reshape(N_JOINTS)
        targets = np.clip(action, -1.0, 1.0) * (math.pi / 2)
        self.sim.step(targets)
        distance = self._head_distance()
        if not math.isfinite(distance):
            return self._observation(), 0.0, True, False, self._info(False)
        reward = self._distance - distance
        self._distance = distance
        success = distance <= self.success_radius
        return self._observation(), float(reward), bool(success), False, self._info(success)

    def render(self) -> np.ndarray | None:
        if self.render_mode != "rgb_array":
            return None
        return self.sim.render_top_view()

    def close(self) -> None:
        self.sim.close()

    # the target velocity (part of the observation, changeable at any time) -------------------
    def set_target_velocity(self, velocity: float) -> None:
        """Change the target velocity the next observations report (m/s)."""
        velocity = float(velocity)
        if not math.isfinite(velocity) or abs(velocity) > self._high[-1]:
            raise ValueError(f"target velocity must be finite and within 10 m/s, got {velocity}")
        self.target_velocity = velocity

    # internals -------------------------------------------------------------------------------
    def _place_obstacles(self, rng: np.random.Generator) -> list[tuple[float, float, float]]:
        """Cylinders uniformly in the strip between the head and the target."""
        if not self.n_obstacles:
            return []
        x0, x1 = 0.3, max(0.35, self.target_distance - self.success_radius - 0.1)
        width = max(0.5, self.target_spread + 0.3)
        return [
            (float(rng.uniform(x0, x1)), float(rng.uniform(-width, width)), self.obstacle_radius)
            for _ in range(self.n_obstacles)
        ]

    def _head_distance(self) -> float:
        head, _ = self.sim.head_pose()
        return float(np.hypot(*(head[:2] - self.target_xy)))

    def _state(self) -> np.ndarray:
        angles, velocities, torques = self.sim.joint_states()
        speed = float(np.hypot(*self.sim.head_velocity()[:2]))
        state = np.concatenate([angles, velocities, [speed], torques, [self.target_velocity]])
        state = np.nan_to_num(state, nan=0.0, posinf=0.0, neginf=0.0)
        return np.clip(state, self._low, self._high).astype(np.float32)

    def _observation(self) -> Any:
        state = self._state()
        if not self.camera:
            return state
        image = self.sim.camera_image(IMAGE_SIZE, CAMERA_FOV_DEG)
        return {"state": state, "image": image}

    def _info(self, success: bool) -> dict[str, Any]:
        head, _ = self.sim.head_pose()
        return {
            "distance": float(self._distance),
            "head_xy": head[:2].astype(np.float64),
            "is_success": bool(success),
        }
