"""``seasnake/ArmTrack-v0``: a UR5-like arm's end-effector reaching goals in 3-D (the seed's task).

4 controlled joints (base pan, shoulder lift, elbow, wrist 1) move by deltas in [-0.5, 0.5] rad
per step; the observation (31 numbers) is the xyz of 5 points along the arm (elbow, wrist 1,
wrist 2, wrist 3, flange: :data:`~seasnake.common.sim.ur5_arm.TRACKED_FRAMES`), their differences
to the goal and the on-goal flag; 100 steps per episode; goals are the flange positions of
uniformly drawn joint angles within the limits, kept when at least ``min_goal_height`` above the
table and ``min_goal_radius`` from the base's axis, so every goal is reachable. The MDP and
rewards are :mod:`seasnake.common.envs.arm_reach`'s; the arm is
:class:`~seasnake.common.sim.ur5_arm.UR5Arm` (what is and is not modelled is said there).

``gymnasium.make`` kwargs: ``reward`` ("final" | "original"), ``threshold``, ``max_steps``,
``arrive_steps``, ``motion_cost``, ``dynamics`` ("kinematic" | "motors").
"""

from __future__ import annotations

import numpy as np
import pybullet as pb

from seasnake.common.envs.arm_reach import GoalReachingArmEnv, RewardKind
from seasnake.common.sim.ur5_arm import ArmSpec, UR5Arm, dh_forward, new_client

#: Largest distance of any tracked point from the base (the sum of the DH offsets), m.
UR5_REACH = 0.089159 + 0.425 + 0.39225 + 0.10915 + 0.09465 + 0.0823


class ArmTrackEnv(GoalReachingArmEnv):
    """The UR5-like arm reaching random goals with its flange."""

    dims = 3
    n_points = 5

    def __init__(
        self,
        reward: RewardKind = "final",
        threshold: float = 0.1,
        max_steps: int = 100,
        arrive_steps: int = 25,
        motion_cost: float = 1.0,
        dynamics: str = "kinematic",
        min_goal_height: float = 0.05,
        min_goal_radius: float = 0.15,
        render_mode: str | None = None,
    ) -> None:
        if render_mode is not None:
            raise ValueError("ArmTrack-v0 has no render modes")
        self.spec_arm = ArmSpec(dynamics=dynamics)
        self.min_goal_height = float(min_goal_height)
        self.min_goal_radius = float(min_goal_radius)
        super().__init__(
            n_joints=4, max_delta=0.5, reach=UR5_REACH, reward=reward, threshold=threshold,
            max_steps=max_steps, arrive_steps=arrive_steps, motion_cost=motion_cost,
        )  # fmt: skip
        self._client = new_client(self.spec_arm)
        self.arm = UR5Arm(self._client, self.spec_arm)

    def _sample_reachable(self) -> tuple[np.ndarray, np.ndarray]:
        for _ in range(10_000):
            q = self.np_random.uniform(self.arm.lower, self.arm.upper)
            flange = dh_forward(self.arm.full_angles(q))[-1]
            if flange[2] >= self.min_goal_height and np.hypot(*flange[:2]) >= self.min_goal_radius:
                return q, flange
        raise RuntimeError("no reachable goal found: the goal constraints exclude the workspace")

    def _set_joints(self, q: np.ndarray) -> None:
        self.arm.reset(q)

    def _move(self, targets: np.ndarray) -> None:
        self.arm.move(targets)

    def joint_angles(self) -> np.ndarray:
        return self.arm.controlled_angles()

    def points(self) -> np.ndarray:
        return self.arm.tracked_points()

    def home(self) -> np.ndarray:
        return np.array(self.spec_arm.home)

    def close(self) -> None:
        if getattr(self, "_client", None) is not None:
            pb.disconnect(self._client)
            self._client = None
        super().close()
