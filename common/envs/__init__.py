"""Gymnasium environments of seasnake.

- ``seasnake/SnakeWindows-v0``: the paper's decentralized window MDP on the simulated snake
  (:class:`seasnake.common.envs.snake_windows.SnakeWindowsEnv`); ``gymnasium.make`` kwargs:
  ``peg_density``, ``seed``, ``episode_seconds``, ``render_mode``, ``reward``.
- ``seasnake/Snake3Joint-v0`` / ``seasnake/Snake2Joint-v0``: the online Q-learning seed's cube
  snake (:class:`seasnake.common.envs.snake3joint.CubeSnakeEnv`); kwargs ``horizon``, ``axis``.
- ``seasnake/SnakeTarget-v0``: a joint-level 10-link planar snake crawling to a target
  (:class:`seasnake.common.envs.snake_target.SnakeTargetEnv`, ``docs/snake-target.md``); 200
  steps of 0.05 s; kwargs ``target_distance``, ``obstacles``, ``camera``, ``mu_t``, ``mu_n``...
- ``seasnake/ArmTrack-v0``: a UR5-like arm's flange reaching goals in 3-D
  (:class:`seasnake.common.envs.arm_track.ArmTrackEnv`, ``docs/arm.md``), the trajectory-tracking
  seed's task; ``seasnake/PlanarArm-v0``: its planar 3-link arm
  (:class:`seasnake.common.envs.planar_arm.PlanarArmEnv`).

The ids are declared once, in :data:`seasnake.common.gym_registration.ENVS`, and registered
whenever a program that imported seasnake (any ``seasnake.*`` module imports the package first)
uses gymnasium; after a non-editable ``pip install .``, with no project import at all.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import gymnasium as gym

from seasnake.common.gym_registration import (
    ARM_TRACK_ID,
    PLANAR_ARM_ID,
    SNAKE2_ID,
    SNAKE3_ID,
    SNAKE_TARGET_ID,
    SNAKE_WINDOWS_ID,
    register_envs,
)


def make_env(env_id: str, env_kwargs: Mapping[str, Any] | None = None) -> gym.Env:
    """``gymnasium.make`` of any registered id, with its kwargs as one mapping."""
    return gym.make(env_id, **(env_kwargs or {}))


__all__ = [
    "ARM_TRACK_ID",
    "PLANAR_ARM_ID",
    "SNAKE2_ID",
    "SNAKE3_ID",
    "SNAKE_TARGET_ID",
    "SNAKE_WINDOWS_ID",
    "make_env",
    "register_envs",
]
