"""Gymnasium environments of seasnake, registered on import (``import seasnake.common.envs``).

- ``seasnake/SnakeWindows-v0``: the paper's decentralized window MDP on the simulated snake
  (:class:`seasnake.common.envs.snake_windows.SnakeWindowsEnv`); ``gymnasium.make`` kwargs:
  ``peg_density``, ``seed``, ``episode_seconds``, ``render_mode``, ``squared_reward``.
- ``seasnake/SnakeTarget-v0``: a joint-level 10-link planar snake crawling to a target
  (:class:`seasnake.common.envs.snake_target.SnakeTargetEnv`, ``docs/snake-target.md``); 200
  steps of 0.05 s; kwargs ``target_distance``, ``obstacles``, ``camera``, ``mu_t``, ``mu_n``...
"""

from __future__ import annotations

from gymnasium.envs.registration import register, registry

SNAKE_WINDOWS_ID = "seasnake/SnakeWindows-v0"
SNAKE_TARGET_ID = "seasnake/SnakeTarget-v0"

if SNAKE_WINDOWS_ID not in registry:
    register(
        id=SNAKE_WINDOWS_ID,
        entry_point="seasnake.common.envs.snake_windows:SnakeWindowsEnv",
        disable_env_checker=False,
    )

if SNAKE_TARGET_ID not in registry:
    register(
        id=SNAKE_TARGET_ID,
        entry_point="seasnake.common.envs.snake_target:SnakeTargetEnv",
        max_episode_steps=200,
        disable_env_checker=False,
    )

__all__ = ["SNAKE_TARGET_ID", "SNAKE_WINDOWS_ID"]
