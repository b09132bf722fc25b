"""Registers seasnake's gymnasium ids whenever gymnasium is used: no project import needed.

After ``pip install seasnake``, ``gymnasium.make("seasnake/SnakeWindows-v0")`` works in any
program. Two mechanisms, because gymnasium changed:

- gymnasium < 1.0 loads the ``gymnasium.envs`` entry points of installed distributions when it is
  imported; ours (``pyproject.toml``, name ``__root__`` so that no namespace is forced on the
  ids) calls :func:`register_envs`.
- gymnasium >= 1.0 (1.4.0 here) no longer loads plugin entry points at all. The distribution
  therefore installs ``seasnake-gymnasium.pth`` into site-packages; at interpreter start it
  imports only this module (nothing but ``sys``, never gymnasium: about 1 ms, the least of 30
  ``python -X importtime -c pass`` runs, of a 3.5 ms ``site``), which puts a one-shot
  *post-import hook* at the front of ``sys.meta_path``. When
  a program imports gymnasium, the hook lets the real finder load
  ``gymnasium.envs.registration`` and, once that module has executed, registers the seasnake ids
  in its registry (lazily: the entry point is a ``"module:Class"`` string, so the simulator is
  imported only by ``make``). A program that never imports gymnasium pays nothing else.

Registration is idempotent and never breaks gymnasium's import: a failure is a warning.
``import seasnake.common.envs`` still registers too (for source checkouts without the ``.pth``).
"""

from __future__ import annotations

import sys

#: The ids and ``gymnasium.register`` arguments of every seasnake environment.
ENVS: dict[str, dict[str, object]] = {
    "seasnake/SnakeWindows-v0": {
        "entry_point": "seasnake.common.envs.snake_windows:SnakeWindowsEnv",
        "disable_env_checker": False,
    },
    "seasnake/Snake3Joint-v0": {
        "entry_point": "seasnake.common.envs.snake3joint:CubeSnakeEnv",
        "kwargs": {"n_joints": 3},
        "disable_env_checker": False,
    },
    "seasnake/Snake2Joint-v0": {
        "entry_point": "seasnake.common.envs.snake3joint:CubeSnakeEnv",
        "kwargs": {"n_joints": 2},
        "disable_env_checker": False,
    },
    "seasnake/SnakeTarget-v0": {
        "entry_point": "seasnake.common.envs.snake_target:SnakeTargetEnv",
        "max_episode_steps": 200,
        "disable_env_checker": False,
    },
}

TARGET = "gymnasium.envs.registration"


def register_envs() -> None:
    """Register the ids of :data:`ENVS` that gymnasium's registry lacks (idempotent)."""
    from gymnasium.envs.registration import register, registry

    for env_id, kwargs in ENVS.items():
        if env_id not in registry:
            register(id=env_id, **kwargs)


def _register_quietly() -> None:
    try:
        register_envs()
    except Exception as exc:  # a broken registration must never break `import gymnasium`
        import warnings

        warnings.warn(f"seasnake: registering the gymnasium ids failed: {exc}", stacklevel=2)


class _RegisteringLoader:
    """Wraps the real loader of ``gymnasium.envs.registration``: execute it, then register."""

    def __init__(self, loader: object) -> None:
        self._loader = loader

    def create_module(self, spec: object) -> object:
        return self._loader.create_module(spec)

    def exec_module(self, module: object) -> None:
        module.__loader__ = self._loader  # introspection sees the real loader
        if getattr(module, "__spec__", None) is not None:
            module.__spec__.loader = self._loader
        self._loader.exec_module(module)
        _register_quietly()

    def __getattr__(self, name: str) -> object:
        return getattr(self._loader, name)


class GymnasiumHook:
    """A ``sys.meta_path`` finder that acts once, on ``gymnasium.envs.registration``."""

    def find_spec(self, fullname: str, path: object = None, target: object = None) -> object:
        if fullname != TARGET:
            return None
        remove_hook()
        for finder in sys.meta_path:  # the finder that would have found it without us
            find = getattr(finder, "find_spec", None)
            spec = find(fullname, path, target) if find is not None else None
            if spec is not None:
                if spec.loader is not None and hasattr(spec.loader, "exec_module"):
                    spec.loader = _RegisteringLoader(spec.loader)
                return spec
        return None


def remove_hook() -> None:
    sys.meta_path[:] = [f for f in sys.meta_path if not isinstance(f, GymnasiumHook)]


def install_hook() -> None:
    """Register now if gymnasium's registry is loaded, else when it is (once, idempotent)."""
    if TARGET in sys.modules:
        _register_quietly()
    elif not any(isinstance(f, GymnasiumHook) for f in sys.meta_path):
        sys.meta_path.insert(0, GymnasiumHook())


install_hook()
