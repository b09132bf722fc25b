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

An installed seasnake registers these ids whenever gymnasium is imported, with no project import
(:mod:`seasnake.common.gym_registration`: a post-import hook installed by a ``.pth`` file, and the
``gymnasium.envs`` entry point for gymnasium versions that load plugins). Importing this package
registers them too (a source checkout run without installing).
"""

from __future__ import annotations

from seasnake.common.gym_registration import register_envs

SNAKE_WINDOWS_ID = "seasnake/SnakeWindows-v0"
SNAKE_TARGET_ID = "seasnake/SnakeTarget-v0"

register_envs()

SNAKE3_ID = "seasnake/Snake3Joint-v0"
SNAKE2_ID = "seasnake/Snake2Joint-v0"
ARM_TRACK_ID = "seasnake/ArmTrack-v0"
PLANAR_ARM_ID = "seasnake/PlanarArm-v0"

__all__ = [
    "ARM_TRACK_ID",
    "PLANAR_ARM_ID",
    "SNAKE2_ID",
    "SNAKE3_ID",
    "SNAKE_TARGET_ID",
    "SNAKE_WINDOWS_ID",
    "register_envs",
]
