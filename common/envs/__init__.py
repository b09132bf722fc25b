"""Gymnasium environments of seasnake, registered on import (``import seasnake.common.envs``).

- ``seasnake/SnakeWindows-v0``: the paper's decentralized window MDP on the simulated snake
  (:class:`seasnake.common.envs.snake_windows.SnakeWindowsEnv`); ``gymnasium.make`` kwargs:
  ``peg_density``, ``seed``, ``episode_seconds``, ``render_mode``, ``squared_reward``.
- ``seasnake/ArmTrack-v0``: a UR5-like arm's flange reaching goals in 3-D
  (:class:`seasnake.common.envs.arm_track.ArmTrackEnv`), the trajectory-tracking seed's task.
- ``seasnake/PlanarArm-v0``: the seed's planar 3-link arm
  (:class:`seasnake.common.envs.planar_arm.PlanarArmEnv`).
"""

from __future__ import annotations

from gymnasium.envs.registration import register, registry

SNAKE_WINDOWS_ID = "seasnake/SnakeWindows-v0"

if SNAKE_WINDOWS_ID not in registry:
    register(
        id=SNAKE_WINDOWS_ID,
        entry_point="seasnake.common.envs.snake_windows:SnakeWindowsEnv",
        disable_env_checker=False,
    )

ARM_TRACK_ID = "seasnake/ArmTrack-v0"
PLANAR_ARM_ID = "seasnake/PlanarArm-v0"

for env_id, entry_point in (
    (ARM_TRACK_ID, "seasnake.common.envs.arm_track:ArmTrackEnv"),
    (PLANAR_ARM_ID, "seasnake.common.envs.planar_arm:PlanarArmEnv"),
):
    if env_id not in registry:
        register(id=env_id, entry_point=entry_point, disable_env_checker=False)

__all__ = ["ARM_TRACK_ID", "PLANAR_ARM_ID", "SNAKE_WINDOWS_ID"]
