"""Gymnasium environments of seasnake, registered on import (``import seasnake.common.envs``).

- ``seasnake/SnakeWindows-v0``: the paper's decentralized window MDP on the simulated snake
  (:class:`seasnake.common.envs.snake_windows.SnakeWindowsEnv`); ``gymnasium.make`` kwargs:
  ``peg_density``, ``seed``, ``episode_seconds``, ``render_mode``, ``squared_reward``.
- ``seasnake/Snake3Joint-v0`` / ``seasnake/Snake2Joint-v0``: the online Q-learning seed's cube
  snake (:class:`seasnake.common.envs.snake3joint.CubeSnakeEnv`); kwargs ``horizon``, ``axis``.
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

for _joints in (3, 2):
    if f"seasnake/Snake{_joints}Joint-v0" not in registry:
        register(
            id=f"seasnake/Snake{_joints}Joint-v0",
            entry_point="seasnake.common.envs.snake3joint:CubeSnakeEnv",
            kwargs={"n_joints": _joints},
            disable_env_checker=False,
        )
SNAKE3_ID = "seasnake/Snake3Joint-v0"
SNAKE2_ID = "seasnake/Snake2Joint-v0"

__all__ = ["SNAKE2_ID", "SNAKE3_ID", "SNAKE_WINDOWS_ID"]
