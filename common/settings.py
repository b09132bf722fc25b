"""One way to configure a seasnake process: a settings class, its CLI options, its record.

Every process (learner, replay, actors) has ONE pydantic-settings class, subclassing
:class:`ProcessSettings`, whose fields hold every knob with its default and description. From it:

- the environment: ``SEASNAKE_<SECTION>_<FIELD>`` (the subclass sets ``env_prefix``), as in
  ``deploy/compose.yaml``;
- the command line: :func:`option` makes a typer option for a field whose default is ``None``
  ("not given") and whose help text shows the field's description, default and variable, so
  the default is written once, in the settings class. :meth:`ProcessSettings.from_flags`
  puts the given flags on top of the environment. A CLI that must keep its own literal
  defaults can be checked against the class with :func:`option_default_conflicts` (a test);
- the record: :func:`write_effective_settings` writes what a process actually runs with
  (defaults, environment and flags resolved) as JSON into its run directory at start, so a
  run can be read, compared and repeated later.

Usage::

    class ReplaySettings(ProcessSettings):
        model_config = SettingsConfigDict(env_prefix="SEASNAKE_REPLAY_")
        capacity: int = Field(default=1_000_000, ge=1, description="transitions kept")

    def main(capacity: Annotated[int | None, option(ReplaySettings, "capacity")] = None):
        settings = ReplaySettings.from_flags(capacity=capacity)
        write_effective_settings(run_directory(fallback=settings.data_dir), "replay", settings)
"""

from __future__ import annotations

import inspect
import json
import os
import re
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any, Self

from pydantic import BaseModel
from pydantic_settings import BaseSettings, SettingsConfigDict

ENV_PREFIX = "SEASNAKE_"
#: Set by ``seasnake up`` for the processes it starts: where each writes its settings record.
RUN_DIR_ENV = "SEASNAKE_RUN_DIR"
SETTINGS_SUBDIR = "settings"


class ProcessSettings(BaseSettings):
    """Base of every process's settings class: environment variables ``SEASNAKE_*`` (a subclass
    narrows the prefix, e.g. ``SEASNAKE_REPLAY_``); unknown variables are ignored (one
    environment serves every process of a deployment); defaults are validated too."""

    model_config = SettingsConfigDict(env_prefix=ENV_PREFIX, extra="ignore", validate_default=True)

    @classmethod
    def from_flags(cls, **flags: Any) -> Self:
        """The environment's settings (and the defaults) with the flags that were given (not
        ``None``) on top: a flag beats its environment variable, which beats the default."""
        return cls(**{name: value for name, value in flags.items() if value is not None})

    @classmethod
    def env_var(cls, field: str) -> str:
        """The environment variable of ``field`` (``SEASNAKE_REPLAY_CAPACITY``)."""
        if field not in cls.model_fields:
            raise KeyError(f"{cls.__name__} has no field {field!r}")
        prefix = cls.model_config.get("env_prefix", ENV_PREFIX) or ""
        return f"{prefix}{field}".upper()


def field_default(settings: type[BaseModel], field: str) -> Any:
    """The default of ``settings.field`` (default factories called)."""
    return settings.model_fields[field].get_default(call_default_factory=True)


def option(
    settings: type[BaseModel], field: str, *param_decls: str, help: str | None = None, **kwargs: Any
) -> Any:
    """A typer option for ``settings.field``, to use as ``Annotated[T | None, option(...)] =
    None``: ``None`` means "not given" (the environment or the field's default applies), and the
    help shows the field's description, its default and its environment variable, so neither the
    default nor the text is repeated in the CLI. ``param_decls`` rename the flag
    (default ``--field-name``)."""
    import typer

    if field not in settings.model_fields:
        raise KeyError(f"{settings.__name__} has no field {field!r}")
    text = help or settings.model_fields[field].description or field.replace("_", " ")
    default = field_default(settings, field)
    env = settings.env_var(field) if issubclass(settings, ProcessSettings) else None
    details = [f"default: {_shown(default)}"] + ([f"env {env}"] if env else [])
    return typer.Option(
        *param_decls, help=f"{text} ({'; '.join(details)})", show_default=False, **kwargs
    )


def _shown(value: Any) -> str:
    if isinstance(value, Path):
        return str(value)
    if isinstance(value, tuple | list):
        return ",".join(str(v) for v in value) if value else "none"
    return "none" if value is None else str(value)


def option_default_conflicts(
    command: Callable[..., Any],
    settings: type[BaseModel],
    renamed: Mapping[str, str] | None = None,
) -> list[str]:
    """Parameters of a typer ``command`` that correspond to a field of ``settings`` (same name,
    or through ``renamed``: parameter -> field) and whose default is neither ``None`` nor the
    field's default. A test asserts this is empty, so a CLI keeping literal defaults cannot
    drift from the settings class."""
    renamed = dict(renamed or {})
    conflicts = []
    for name, parameter in inspect.signature(command).parameters.items():
        field = renamed.get(name, name)
        if field not in settings.model_fields:
            continue
        default = parameter.default
        if hasattr(default, "default") and type(default).__module__.startswith("typer"):
            default = default.default  # the old `x: int = typer.Option(89)` style
        if default is inspect.Parameter.empty or default is None or default is Ellipsis:
            continue
        expected = field_default(settings, field)
        if _normalised(default) != _normalised(expected):
            conflicts.append(
                f"{command.__name__}({name}={default!r}) but {settings.__name__}.{field}"
                f" defaults to {expected!r}"
            )
    return conflicts


def _normalised(value: Any) -> Any:
    return list(value) if isinstance(value, tuple | list) else value


def run_directory(fallback: Path | None = None) -> Path | None:
    """The run directory of this process: ``$SEASNAKE_RUN_DIR`` (set by ``seasnake up``), else
    ``fallback`` (e.g. the replay's data directory), else ``None``."""
    value = os.environ.get(RUN_DIR_ENV, "").strip()
    if value:
        return Path(value)
    return fallback


def effective_settings(*models: BaseModel) -> dict[str, Any]:
    """The JSON form of ``models``, keyed by class name (secrets stay masked: pydantic dumps a
    ``SecretStr`` as ``**********``)."""
    return {type(model).__name__: model.model_dump(mode="json") for model in models}


def write_effective_settings(
    run_dir: Path | None, process: str, *models: BaseModel, extra: Mapping[str, Any] | None = None
) -> Path | None:
    """Write ``models`` (the effective settings of ``process``) atomically to
    ``<run_dir>/settings/<process>.json``; return the path (``None`` when ``run_dir`` is None).

    The document: ``{"process", "pid", "started_at" (unix time), "settings": {class name:
    fields}, **extra}``. Call it once at start, after flags and environment are resolved."""
    if run_dir is None:
        return None
    name = re.sub(r"[^A-Za-z0-9_.-]", "_", process) or "process"
    directory = Path(run_dir) / SETTINGS_SUBDIR
    directory.mkdir(parents=True, exist_ok=True)
    document = {
        "process": process,
        "pid": os.getpid(),
        "started_at": round(time.time(), 3),
        "settings": effective_settings(*models),
        **dict(extra or {}),
    }
    path = directory / f"{name}.json"
    temporary = path.with_suffix(f".json.{os.getpid()}.tmp")
    temporary.write_text(json.dumps(document, indent=2, sort_keys=True) + "\n")
    os.replace(temporary, path)
    return path


def read_effective_settings(run_dir: Path, process: str) -> dict[str, Any]:
    """The settings record ``process`` wrote into ``run_dir`` (for tests and tools)."""
    name = re.sub(r"[^A-Za-z0-9_.-]", "_", process) or "process"
    return json.loads((Path(run_dir) / SETTINGS_SUBDIR / f"{name}.json").read_text())
