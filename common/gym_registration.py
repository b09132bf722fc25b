"""The one registration of the seasnake gymnasium ids (:data:`ENVS`), whenever gymnasium is used.

Importing ``seasnake`` (``package/__init__.py``), which importing any ``seasnake.*`` module does
first, calls :func:`install_hook`; a non-editable install also imports ``seasnake`` at
interpreter start (``seasnake-gymnasium.pth`` at the top of site-packages), so after
``pip install .`` ``gymnasium.make("seasnake/SnakeWindows-v0")`` works in any program. Gymnasium
>= 1.0 (1.4.0 here) no longer loads the ``gymnasium.envs`` entry points of installed
distributions, so the project declares none.

:func:`install_hook` imports only this module (nothing but ``sys``, never gymnasium: about 1 ms,
the least of 30 ``python -X importtime -c pass`` runs, of a 3.5 ms ``site``). It registers at once
if gymnasium's registry is already loaded, else puts a one-shot *post-import hook* at the front
of ``sys.meta_path``: when a program imports gymnasium, the hook lets the real finder load
``gymnasium.envs.registration`` and, once that module has executed, registers the seasnake ids in
its registry (lazily: the entry point is a ``"module:Class"`` string, so the simulator is
imported only by ``make``). A program that never imports gymnasium pays nothing else.

Registration is idempotent and never breaks gymnasium's import: a failure is a warning.
"""

from __future__ import annotations

import sys

TYPE_CHECKING = False  # typing.TYPE_CHECKING without importing typing (5 ms at every start)
if TYPE_CHECKING:
    from collections.abc import Sequence
    from importlib.abc import Loader
    from importlib.machinery import ModuleSpec
    from types import ModuleType
    from typing import Any

    _LoaderBase = Loader
else:
    _LoaderBase = object

SNAKE_WINDOWS_ID = "seasnake/SnakeWindows-v0"
SNAKE3_ID = "seasnake/Snake3Joint-v0"
SNAKE2_ID = "seasnake/Snake2Joint-v0"
SNAKE_TARGET_ID = "seasnake/SnakeTarget-v0"
ARM_TRACK_ID = "seasnake/ArmTrack-v0"
PLANAR_ARM_ID = "seasnake/PlanarArm-v0"

#: The ids and ``gymnasium.register`` arguments of every seasnake environment.
ENVS: dict[str, dict[str, Any]] = {
    SNAKE_WINDOWS_ID: {
        "entry_point": "seasnake.common.envs.snake_windows:SnakeWindowsEnv",
        "disable_env_checker": False,
    },
    SNAKE3_ID: {
        "entry_point": "seasnake.common.envs.snake3joint:CubeSnakeEnv",
        "kwargs": {"n_joints": 3},
        "disable_env_checker": False,
    },
    SNAKE2_ID: {
        "entry_point": "seasnake.common.envs.snake3joint:CubeSnakeEnv",
        "kwargs": {"n_joints": 2},
        "disable_env_checker": False,
    },
    SNAKE_TARGET_ID: {
        "entry_point": "seasnake.common.envs.snake_target:SnakeTargetEnv",
        "max_episode_steps": 200,
        "disable_env_checker": False,
    },
    ARM_TRACK_ID: {"entry_point": "seasnake.common.envs.arm_track:ArmTrackEnv"},
    PLANAR_ARM_ID: {"entry_point": "seasnake.common.envs.planar_arm:PlanarArmEnv"},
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


class _RegisteringLoader(_LoaderBase):
    """Wraps the real loader of ``gymnasium.envs.registration``: execute it, then register."""

    def __init__(self, loader: Loader) -> None:
        self._loader = loader

    def create_module(self, spec: ModuleSpec) -> ModuleType | None:
        return self._loader.create_module(spec)

    def exec_module(self, module: ModuleType) -> None:
        module.__loader__ = self._loader  # introspection sees the real loader
        if module.__spec__ is not None:
            module.__spec__.loader = self._loader
        self._loader.exec_module(module)
        _register_quietly()

    def __getattr__(self, name: str) -> object:
        return getattr(self._loader, name)


class GymnasiumHook:
    """A ``sys.meta_path`` finder that acts once, on ``gymnasium.envs.registration``."""

    def find_spec(
        self, fullname: str, path: Sequence[str] | None = None, target: ModuleType | None = None
    ) -> ModuleSpec | None:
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
