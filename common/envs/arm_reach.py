"""The goal-reaching task shared by the arm environments (the trajectory-tracking seed's MDP).

A goal is drawn within reach; the arm moves its controlled joints by bounded deltas each step and
has ``max_steps`` (100) steps to bring its end-effector within ``threshold`` (0.1 m) of the goal.
The observation is the positions of the arm's tracked points, their differences to the goal and
an "on goal" flag (1 while the end-effector is within the threshold). A trained policy tracks a
path by taking its points as successive goals (:mod:`seasnake.common.tracking`), which
``reset(options={"goal": xyz, "joints": q})`` serves: the arm stays where it is and the 100-step
budget starts again.

Rewards (``reward="final"``, the seed's final version, or ``"original"``, its first one):

- final: ``r_d = 100 sqrt(1 - d/th)`` when ``d <= th`` else ``1 - d/th``, minus
  ``motion_cost * sum(|dq|)`` (the joint motion actually made), plus, when the end-effector has
  stayed within ``th`` for ``arrive_steps`` (25) consecutive steps, an arrive bonus equal to the
  sum of ``r_d`` over those steps; the episode then terminates.
- original: ``-d`` (metres) per step, the plain distance reward the seed started from (its exact
  text is not available here; this is the common form it describes), same termination.
"""

from __future__ import annotations

import abc
import math
from collections import deque
from typing import Any, ClassVar, Literal

import gymnasium as gym
import numpy as np
from gymnasium import spaces

RewardKind = Literal["final", "original"]


def distance_reward(d: float, threshold: float) -> float:
    """The final reward's distance term ``r_d``: steep inside the threshold, linear outside."""
    if d <= threshold:
        return 100.0 * math.sqrt(1.0 - d / threshold)
    return 1.0 - d / threshold


class GoalReachingArmEnv(gym.Env, abc.ABC):
    """An arm reaching a goal with its end-effector; subclasses supply the kinematics."""

    metadata: ClassVar[dict[str, Any]] = {"render_modes": [], "render_fps": 10}

    #: Space dimension (2 or 3) and number of tracked points; set by subclasses.
    dims: int
    n_points: int

    def __init__(
        self,
        n_joints: int,
        max_delta: float,
        reach: float,
        reward: RewardKind = "final",
        threshold: float = 0.1,
        max_steps: int = 100,
        arrive_steps: int = 25,
        motion_cost: float = 1.0,
    ) -> None:
        if reward not in ("final", "original"):
            raise ValueError(f"reward must be 'final' or 'original', got {reward!r}")
        if not threshold > 0 or max_steps < 1 or arrive_steps < 1 or motion_cost < 0:
            raise ValueError("threshold > 0, max_steps >= 1, arrive_steps >= 1, motion_cost >= 0")
        self.reward_kind: RewardKind = reward
        self.threshold = float(threshold)
        self.max_steps = int(max_steps)
        self.arrive_steps = int(arrive_steps)
        self.motion_cost = float(motion_cost)
        self.action_space = spaces.Box(-max_delta, max_delta, shape=(n_joints,), dtype=np.float32)
        span = 2.0 * reach
        n = self.n_points * self.dims
        low = np.concatenate([np.full(n, -reach), np.full(n, -span), [0.0]]).astype(np.float32)
        high = np.concatenate([np.full(n, reach), np.full(n, span), [1.0]]).astype(np.float32)
        self.observation_space = spaces.Box(low, high, dtype=np.float32)
        self.goal = np.zeros(self.dims)
        self._steps = 0
        self._inside: deque[float] = deque(maxlen=self.arrive_steps)

    # ---- kinematics, supplied by the arm ----------------------------------------------------

    @abc.abstractmethod
    def _sample_reachable(self) -> tuple[np.ndarray, np.ndarray]:
        """Random joint angles within the limits and the end-effector position they give."""

    @abc.abstractmethod
    def _set_joints(self, q: np.ndarray) -> None:
        """Put the arm at joint angles ``q`` (clipped to the limits)."""

    @abc.abstractmethod
    def _move(self, targets: np.ndarray) -> None:
        """Move the controlled joints toward ``targets`` (clipped to the limits)."""

    @abc.abstractmethod
    def joint_angles(self) -> np.ndarray:
        """The controlled joints' angles now."""

    @abc.abstractmethod
    def points(self) -> np.ndarray:
        """The tracked points along the arm, the end-effector last, shape (n_points, dims)."""

    @abc.abstractmethod
    def home(self) -> np.ndarray:
        """The controlled joints' angles at a plain reset."""

    # ---- the MDP ----------------------------------------------------------------------------

    def end_effector(self) -> np.ndarray:
        return self.points()[-1]

    def distance(self) -> float:
        return float(np.linalg.norm(self.end_effector() - self.goal))

    def _observation(self) -> np.ndarray:
        points = self.points()
        on_goal = 1.0 if self.distance() <= self.threshold else 0.0
        obs = np.concatenate([points.ravel(), (self.goal - points).ravel(), [on_goal]])
        return np.clip(obs, self.observation_space.low, self.observation_space.high).astype(
            np.float32
        )

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """A new goal; ``options``: ``goal`` (xyz to reach instead of a random one) and
        ``joints`` (start angles instead of the home pose, e.g. where tracking left the arm)."""
        super().reset(seed=seed)
        options = options or {}
        joints = options.get("joints")
        self._set_joints(self.home() if joints is None else np.asarray(joints, dtype=np.float64))
        goal = options.get("goal")
        if goal is None:
            _, goal = self._sample_reachable()
        goal = np.asarray(goal, dtype=np.float64)
        if goal.shape != (self.dims,) or not np.all(np.isfinite(goal)):
            raise ValueError(f"goal must be {self.dims} finite numbers, got {goal!r}")
        self.goal = goal
        self._steps = 0
        self._inside.clear()
        return self._observation(), self._info()

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        low, high = self.action_space.low, self.action_space.high
        delta = np.clip(np.asarray(action, dtype=np.float64), low, high)
        before = self.joint_angles()
        self._move(before + delta)
        change = self.joint_angles() - before
        moved = float(np.abs((change + math.pi) % (2 * math.pi) - math.pi).sum())  # wrapped
        d = self.distance()
        self._steps += 1
        r_d = distance_reward(d, self.threshold)
        if d <= self.threshold:
            self._inside.append(r_d)
        else:
            self._inside.clear()
        arrived = len(self._inside) == self.arrive_steps
        if self.reward_kind == "final":
            reward = r_d - self.motion_cost * moved + (sum(self._inside) if arrived else 0.0)
        else:
            reward = -d
        truncated = not arrived and self._steps >= self.max_steps
        return self._observation(), float(reward), arrived, truncated, self._info()

    def _info(self) -> dict[str, Any]:
        d = self.distance()
        return {"distance": d, "is_success": d <= self.threshold, "goal": self.goal.copy()}
