"""``seasnake/SnakeWindows-v0``: the paper's decentralized MDP on the simulated SEA snake.

One row per window: the observation is the (6, 7) window states of ``shape-control.md``
``(tau_mod, A_j, O_j, F_j, F_{6+j}, A0, ws0)``, the action one of the 9 shape increments per
window (``MultiDiscrete([9] * 6)``, the robot's limits applied), and the reward the windows'
shared one, :func:`seasnake.common.window_mdp.progress_reward` by default: this step's progress
along the direction of travel of the last gait cycle, the same function offline learning uses
on stored trials (``reward="squared"`` / ``"distance"``: the paper's Eq. 11 with the episode's
start as origin, kept for the ablation). An episode is ``episode_seconds`` of control steps
(15 s = 764 steps by default) in a fresh randomized peg array; it is truncated, never
terminated, unless the physics goes unstable.

Arrays are reproducible: ``reset(seed=s)`` seeds the environment, and each reset draws its
arena from the environment's generator; ``reset(options={"arena_seed": k})`` picks the arena of
trial ``k`` directly (the arena :func:`seasnake.common.sim_trials.run_compliant_trial` uses for seed
``k``), so a policy and the compliant controller can be compared from identical starts.
``options={"start_shape": (A, O)}`` starts every window's desired shape there instead of the
controller's (pi/2, 3 pi): exploring starts for training; evaluations never set it.

``info``: ``position`` (3,) in the logs' frame ``(x, height, y)``, ``progress`` (ground-plane
distance from the episode's start, m) and ``arena_seed``.
"""

from __future__ import annotations

import math
from collections import deque
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from seasnake.common.shape_control import ShapeController
from seasnake.common.shape_params import ShapeParams
from seasnake.common.sim.peg_array import PegArraySpec, sample_arena
from seasnake.common.sim.robot import SimulatedSnake, start_angles
from seasnake.common.sim.world import SnakeWorld, WorldSpec
from seasnake.common.window_mdp import (
    DEFAULT_REWARD,
    DIRECTION_STEPS,
    REWARD_KINDS,
    WINDOW_STATE_SCALE,
    WINDOW_STATE_SHIFT,
    RewardKind,
    progress_reward,
    shared_reward,
)

#: Arena seeds drawn by resets without ``arena_seed`` stay below this.
_ARENA_SEEDS = 2**31 - 1


class SnakeWindowsEnv(gym.Env):
    """Six window agents adapting the serpenoid of the simulated snake in a peg array."""

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": 15}
    #: The fixed (shift, scale) a network applies to each observation row (ModelSpec.obs_shift).
    obs_standardisation: ClassVar[tuple[tuple[float, ...], tuple[float, ...]]] = (
        WINDOW_STATE_SHIFT,
        WINDOW_STATE_SCALE,
    )

    def __init__(
        self,
        peg_density: float | None = None,
        seed: int | None = None,
        episode_seconds: float = 15.0,
        render_mode: str | None = None,
        reward: RewardKind = DEFAULT_REWARD,
        params: ShapeParams | None = None,
        world: WorldSpec | None = None,
        pegs: PegArraySpec | None = None,
    ) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        if not episode_seconds > 0:
            raise ValueError(f"episode_seconds must be positive, got {episode_seconds}")
        self.params = params if params is not None else ShapeParams()
        self.world_spec = world if world is not None else WorldSpec()
        peg_spec = pegs if pegs is not None else PegArraySpec()
        if peg_density is not None:
            peg_spec = peg_spec.model_copy(update={"peg_density": float(peg_density)})
        self.peg_spec = PegArraySpec.model_validate(peg_spec.model_dump())
        if reward not in REWARD_KINDS:
            raise ValueError(f"reward must be one of {', '.join(REWARD_KINDS)}, got {reward!r}")
        self.render_mode = render_mode
        self.reward_kind = reward
        self.episode_steps = max(1, round(episode_seconds / self.params.dt))
        w = self.params.n_windows
        self.observation_space = spaces.Box(
            low=np.tile(np.array([0, 0, 0, -np.inf, -np.inf, 0, 0], dtype=np.float32), (w, 1)),
            high=np.tile(
                np.array([1, np.inf, np.inf, np.inf, np.inf, np.inf, np.inf], dtype=np.float32),
                (w, 1),
            ),
            dtype=np.float32,
        )
        self.action_space = spaces.MultiDiscrete([9] * w)
        self._world = SnakeWorld(self.world_spec)
        self._snake = SimulatedSnake(self._world, ShapeController(self.params, mode="policy"))
        self._start = start_angles(self.params)
        self._pending_seed = seed
        self._steps = 0
        self._origin = np.zeros(3)
        self._position = np.zeros(3)
        self._arena_seed: int | None = None
        # positions of the last gait cycle (the progress reward's direction of travel)
        self._recent: deque[np.ndarray] = deque(maxlen=DIRECTION_STEPS + 1)

    # --------------------------------------------------------------- episode

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        if seed is None and self._pending_seed is not None:
            seed = self._pending_seed
        self._pending_seed = None
        super().reset(seed=seed)
        options = options or {}
        if "arena_seed" in options:
            arena_seed = int(options["arena_seed"])
        else:
            arena_seed = int(self.np_random.integers(_ARENA_SEEDS))
        arena = sample_arena(arena_seed, self.peg_spec, self.world_spec.body, self._start)
        self._snake.reset(arena)
        if "start_shape" in options:  # an exploring start: every window's desired (A, O)
            amplitude, frequency = (float(v) for v in options["start_shape"])
            self._snake.controller.set_desired_shape(amplitude, frequency)
        self._arena_seed = arena_seed
        self._steps = 0
        self._origin = self._world.position()
        self._position = self._origin
        self._recent.clear()
        self._recent.append(self._origin)
        return self._observation(), self._info()

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        actions = np.asarray(action).reshape(-1)
        if (
            actions.shape != self.action_space.shape
            or not np.issubdtype(actions.dtype, np.integer)
            or not all(0 <= index <= 8 for index in actions.tolist())
        ):
            raise ValueError(
                f"action must be {self.params.n_windows} integers in 0..8, got {action!r}"
            )
        self._snake.step(actions)
        self._steps += 1
        previous, self._position = self._position, self._world.position()
        obs = self._observation()
        info = self._info()
        if not (np.isfinite(obs).all() and math.isfinite(self._position.sum())):
            # Unstable physics: end the episode instead of feeding NaN to a learner.
            info["unstable"] = True
            return np.zeros_like(obs), 0.0, True, False, info
        if self.reward_kind == "progress":
            reward = progress_reward(previous, self._position, self._recent[0])
        else:
            squared = self.reward_kind == "squared"
            reward = shared_reward(previous, self._position, self._origin, squared=squared)
        self._recent.append(self._position)
        truncated = self._steps >= self.episode_steps
        return obs, reward, False, truncated, info

    def _observation(self) -> np.ndarray:
        return self._snake.observe().astype(np.float32)

    def _info(self) -> dict[str, Any]:
        # the ground plane is coordinates 0 and 2 (seasnake.common.window_mdp.ground_plane), in
        # floats
        x, _, y = self._position.tolist()
        x0, _, y0 = self._origin.tolist()
        return {
            "position": self._position.copy(),
            "progress": math.hypot(x - x0, y - y0),
            "arena_seed": self._arena_seed,
        }

    # ---------------------------------------------------------------- extras

    @property
    def world(self) -> SnakeWorld:
        """The simulated world (PyBullet client, body, pegs) of this environment."""
        return self._world

    @property
    def controller(self) -> ShapeController:
        """The shape controller (policy mode) the actions drive."""
        return self._snake.controller

    def render(self) -> np.ndarray | None:
        if self.render_mode != "rgb_array":
            return None
        return self._world.render_top_view()

    def close(self) -> None:
        self._world.close()
        super().close()
