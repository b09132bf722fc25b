"""Gymnasium environments of seasnake.

- ``seasnake/SnakeWindows-v0``: the paper's decentralized window MDP on the simulated snake
  (:class:`seasnake.common.envs.snake_windows.SnakeWindowsEnv`); ``gymnasium.make`` kwargs:
  ``peg_density``, ``seed``, ``episode_seconds``, ``render_mode``, ``squared_reward``.

An installed seasnake registers these ids whenever gymnasium is imported, with no project import
(:mod:`seasnake.common.gym_registration`: a post-import hook installed by a ``.pth`` file, and the
``gymnasium.envs`` entry point for gymnasium versions that load plugins). Importing this package
registers them too (a source checkout run without installing).
"""

from __future__ import annotations

from seasnake.common.gym_registration import register_envs

SNAKE_WINDOWS_ID = "seasnake/SnakeWindows-v0"

register_envs()

__all__ = ["SNAKE_WINDOWS_ID", "register_envs"]
