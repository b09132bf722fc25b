"""Trajectory tracking with a goal-reaching arm policy: the seed's paths and its accuracy.

A path is a sequence of points; the policy tracks it by taking the points as successive goals
of the goal-reaching MDP (:mod:`seasnake.common.envs.arm_reach`): for each point the arm, left
where the previous point left it, gets up to ``max_steps`` (100) steps, stopping early when the
episode terminates (arrived); the point counts as reached when the end-effector ends within the
threshold. Accuracy is the share of points reached, in order.

Paths (sizes are ours where the seed gives none; all lie inside the arms' workspaces):

- 3-D, for ``ArmTrack-v0``, around ``CENTRE_3D``: ``crown`` (a 0.15 m circle whose height
  zigzags 0.06 m through 5 points), ``rectangle`` (0.30 x 0.20 m, horizontal), ``helix``
  (radius 0.10 m, 2 turns rising 0.30 m);
- 2-D, for ``PlanarArm-v0``: ``semicircle`` (radius 0.5 m about the base, from 0 to pi) and
  ``rectangle`` (0.6 x 0.3 m, centred 0.5 m ahead of the base).

A reference policy, :func:`jacobian_policy` (damped least squares on the arm's own forward
kinematics), shows what a classical controller reaches on the same paths.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from seasnake.common.envs.arm_reach import GoalReachingArmEnv

Policy = Callable[[np.ndarray], np.ndarray]
SHAPES_3D = ("crown", "rectangle", "helix")
SHAPES_2D = ("semicircle", "rectangle")
CENTRE_3D = np.array([-0.40, -0.20, 0.30])
POINTS_PER_PATH = 60


def _rectangle_perimeter(width: float, height: float, n: int) -> np.ndarray:
    """``n`` points evenly spaced along a width x height rectangle's perimeter, (n, 2),
    centred on the origin, starting at a corner."""
    corners = np.array(
        [[-width / 2, -height / 2], [width / 2, -height / 2], [width / 2, height / 2],
         [-width / 2, height / 2], [-width / 2, -height / 2]]
    )  # fmt: skip
    edges = np.diff(corners, axis=0)
    lengths = np.linalg.norm(edges, axis=1)
    s = np.linspace(0.0, lengths.sum(), n, endpoint=False)
    bounds = np.concatenate([[0.0], np.cumsum(lengths)])
    edge = np.searchsorted(bounds, s, side="right") - 1
    frac = (s - bounds[edge]) / lengths[edge]
    return corners[edge] + frac[:, None] * edges[edge]


def path_points(shape: str, dims: int, n: int = POINTS_PER_PATH) -> np.ndarray:
    """The points of a named path, shape (n, dims)."""
    if dims == 3:
        t = np.linspace(0.0, 2 * math.pi, n, endpoint=False)
        if shape == "crown":
            zigzag = 1.0 - np.abs(((5 * t / (2 * math.pi)) % 1.0) * 2 - 1)  # 0..1, 5 peaks
            rel = np.stack([0.15 * np.cos(t), 0.15 * np.sin(t), 0.06 * zigzag], axis=1)
        elif shape == "rectangle":
            rel = np.column_stack([_rectangle_perimeter(0.30, 0.20, n), np.zeros(n)])
        elif shape == "helix":
            turns = np.linspace(0.0, 4 * math.pi, n)
            rel = np.stack(
                [0.10 * np.cos(turns), 0.10 * np.sin(turns), np.linspace(-0.15, 0.15, n)], axis=1
            )
        else:
            raise ValueError(f"unknown 3-D shape {shape!r}; choose from {', '.join(SHAPES_3D)}")
        return CENTRE_3D + rel
    if dims == 2:
        if shape == "semicircle":
            a = np.linspace(0.0, math.pi, n)
            return np.stack([0.5 * np.cos(a), 0.5 * np.sin(a)], axis=1)
        if shape == "rectangle":
            return _rectangle_perimeter(0.6, 0.3, n) + np.array([0.0, 0.5])
        raise ValueError(f"unknown 2-D shape {shape!r}; choose from {', '.join(SHAPES_2D)}")
    raise ValueError(f"paths are 2-D or 3-D, not {dims}-D")


@dataclass
class TrackResult:
    """One tracked path: which points were reached and where the end-effector went."""

    shape: str
    targets: np.ndarray
    reached: np.ndarray  # bool per point
    final_positions: np.ndarray  # end-effector at the end of each point's steps
    trajectory: np.ndarray  # end-effector after every step
    steps: list[int] = field(default_factory=list)

    @property
    def accuracy(self) -> float:
        return float(self.reached.mean())

    def to_json(self) -> dict:
        return {
            "shape": self.shape,
            "points": len(self.targets),
            "reached": int(self.reached.sum()),
            "accuracy": self.accuracy,
            "mean_final_error_m": float(
                np.linalg.norm(self.final_positions - self.targets, axis=1).mean()
            ),
            "mean_steps_per_point": float(np.mean(self.steps)),
        }


def track(
    env: GoalReachingArmEnv, policy: Policy, shape: str, points: np.ndarray | None = None
) -> TrackResult:
    """Track ``shape``'s points (or ``points``) with ``policy``, point by point, in order."""
    targets = path_points(shape, env.dims) if points is None else np.asarray(points, float)
    reached, finals, trajectory, steps = [], [], [], []
    joints = None
    for goal in targets:
        obs, info = env.reset(options={"goal": goal, "joints": joints})
        n = 0
        for n in range(1, env.max_steps + 1):  # noqa: B007 - n is read after the loop
            obs, _, terminated, truncated, info = env.step(policy(obs))
            trajectory.append(env.end_effector())
            if terminated or truncated:
                break
        reached.append(bool(info["distance"] <= env.threshold))
        finals.append(env.end_effector())
        steps.append(n)
        joints = env.joint_angles()
    return TrackResult(shape, targets, np.array(reached), np.array(finals), np.array(trajectory),
                       steps)  # fmt: skip


def jacobian_policy(env: GoalReachingArmEnv, gain: float = 0.5, damping: float = 0.05) -> Policy:
    """A classical reference controller: damped-least-squares steps toward the goal, using a
    finite-difference Jacobian of the arm's own forward kinematics (not the observation)."""

    def act(_obs: np.ndarray) -> np.ndarray:
        q = env.joint_angles()
        tip = env.end_effector()
        eps = 1e-4
        jac = np.empty((env.dims, q.size))
        for j in range(q.size):
            dq = np.zeros_like(q)
            dq[j] = eps
            env._set_joints(q + dq)
            jac[:, j] = (env.end_effector() - tip) / eps
        env._set_joints(q)
        error = env.goal - tip
        step = jac.T @ np.linalg.solve(jac @ jac.T + damping**2 * np.eye(env.dims), gain * error)
        return np.clip(step, env.action_space.low, env.action_space.high).astype(np.float32)

    return act


def plot_tracking(result: TrackResult, path: Path) -> None:
    """The path against the tracked end-effector: 3-D (or 2-D) view and one panel per axis."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    dims = result.targets.shape[1]
    fig = plt.figure(figsize=(11, 4.2))
    if dims == 3:
        ax = fig.add_subplot(1, 2, 1, projection="3d")
        ax.plot(*result.targets.T, "o-", ms=3, label="path")
        ax.plot(*result.trajectory.T, "-", lw=1, label="end-effector")
        ax.set_zlabel("z (m)")
    else:
        ax = fig.add_subplot(1, 2, 1)
        ax.plot(*result.targets.T, "o-", ms=3, label="path")
        ax.plot(*result.trajectory.T, "-", lw=1, label="end-effector")
        ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(f"{result.shape}: accuracy {result.accuracy:.1%}")
    ax.legend(loc="best", fontsize=8)
    for i, name in enumerate("xyz"[:dims]):
        sub = fig.add_subplot(dims, 2, 2 * (i + 1))
        sub.plot(result.targets[:, i], "o", ms=3, label="path point")
        sub.plot(result.final_positions[:, i], ".-", lw=1, label="reached position")
        sub.set_ylabel(f"{name} (m)")
        if i == 0:
            sub.legend(loc="best", fontsize=7)
    fig.supxlabel("path point")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
