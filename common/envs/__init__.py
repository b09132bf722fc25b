"""Gymnasium environments of seasnake, registered on import (``import seasnake.common.envs``).

- ``seasnake/SnakeWindows-v0``: the paper's decentralized window MDP on the simulated snake
  (:class:`seasnake.common.envs.snake_windows.SnakeWindowsEnv`); ``gymnasium.make`` kwargs:
  ``peg_density``, ``seed``, ``episode_seconds``, ``render_mode``, ``squared_reward``.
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

__all__ = ["SNAKE_WINDOWS_ID"]
