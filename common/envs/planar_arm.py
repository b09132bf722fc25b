"""``seasnake/PlanarArm-v0``: the seed's 2-D 3-link arm reaching goals in its plane.

Three revolute joints in series (links ``link_lengths``, 0.4 / 0.3 / 0.2 m by default: the
seed does not give them), turning without limits (angles wrapped to [-pi, pi)), moved by
deltas in [-1, 1] rad per step; the 13-D observation is the xy of the three link ends (the last
is the end-effector), their differences to the goal and the on-goal flag. Kinematics are exact
(no physics: a planar position-controlled arm has none that matters to the task). Goals are the
end-effector positions of uniformly drawn joint angles, kept at least ``min_goal_radius`` from
the base. The MDP and rewards are :mod:`seasnake.common.envs.arm_reach`'s.
"""

from __future__ import annotations

import math

import numpy as np

from seasnake.common.envs.arm_reach import GoalReachingArmEnv, RewardKind


def wrap(angles: np.ndarray) -> np.ndarray:
    """Angles wrapped to [-pi, pi)."""
    return (angles + math.pi) % (2 * math.pi) - math.pi


def planar_points(q: np.ndarray, lengths: np.ndarray) -> np.ndarray:
    """The link ends of a planar serial arm with joint angles ``q``, shape (len(q), 2)."""
    headings = np.cumsum(q)
    steps = np.stack([lengths * np.cos(headings), lengths * np.sin(headings)], axis=1)
    return np.cumsum(steps, axis=0)


class PlanarArmEnv(GoalReachingArmEnv):
    """A planar 3-link arm reaching random goals with its tip."""

    dims = 2
    n_points = 3

    def __init__(
        self,
        reward: RewardKind = "final",
        threshold: float = 0.1,
        max_steps: int = 100,
        arrive_steps: int = 25,
        motion_cost: float = 1.0,
        link_lengths: tuple[float, float, float] = (0.4, 0.3, 0.2),
        min_goal_radius: float = 0.15,
        render_mode: str | None = None,
    ) -> None:
        if render_mode is not None:
            raise ValueError("PlanarArm-v0 has no render modes")
        self.lengths = np.asarray(link_lengths, dtype=np.float64)
        if self.lengths.shape != (3,) or not np.all(self.lengths > 0):
            raise ValueError(f"link_lengths must be 3 positive numbers, got {link_lengths!r}")
        self.min_goal_radius = float(min_goal_radius)
        super().__init__(
            n_joints=3, max_delta=1.0, reach=float(self.lengths.sum()), reward=reward,
            threshold=threshold, max_steps=max_steps, arrive_steps=arrive_steps,
            motion_cost=motion_cost,
        )  # fmt: skip
        self._q = self.home()

    def _sample_reachable(self) -> tuple[np.ndarray, np.ndarray]:
        for _ in range(10_000):
            q = self.np_random.uniform(-math.pi, math.pi, size=3)
            tip = planar_points(q, self.lengths)[-1]
            if np.hypot(*tip) >= self.min_goal_radius:
                return q, tip
        raise RuntimeError("no reachable goal found: min_goal_radius excludes the workspace")

    def _set_joints(self, q: np.ndarray) -> None:
        self._q = wrap(np.asarray(q, dtype=np.float64))

    def _move(self, targets: np.ndarray) -> None:
        self._q = wrap(np.asarray(targets, dtype=np.float64))

    def joint_angles(self) -> np.ndarray:
        return self._q.copy()

    def points(self) -> np.ndarray:
        return planar_points(self._q, self.lengths)

    def home(self) -> np.ndarray:
        return np.array([math.pi / 2, -math.pi / 2, 0.0])
