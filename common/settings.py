"""One way to configure a seasnake process: a settings class, its CLI options, its record.

Every process (learner, replay, actors) has ONE pydantic-settings class, subclassing
:class:`ProcessSettings`, whose fields hold every knob with its default and description. From it:

- the environment: ``SEASNAKE_<SECTION>_<FIELD>`` (the subclass sets ``env_prefix``), as in
  ``deploy/compose.yaml``;
- the command line: :func:`settings_command` gives a command one option per named field
  (:func:`option`: default ``None``, "not given"; help from the field's description, default
  and environment variable) and calls it with the settings built from them, so each setting is
  named once per command and its default is written once, in the settings class.
  :meth:`ProcessSettings.from_flags` puts the given flags on top of the environment. A CLI
  that must keep its own literal defaults can be checked against the class with
  :func:`option_default_conflicts` (a test);
- the record: :func:`write_effective_settings` writes what a process actually runs with
  (defaults, environment and flags resolved) as JSON into its run directory at start, so a
  run can be read, compared and repeated later.

Usage::

    class ReplaySettings(ProcessSettings):
        model_config = SettingsConfigDict(env_prefix="SEASNAKE_REPLAY_")
        capacity: int = Field(default=1_000_000, ge=1, description="transitions kept")

    @app.command("replay")
    @settings_command(ReplaySettings, "capacity", Flag("data_dir", "--data"))
    def main(settings: ReplaySettings, verbose: bool = False):
        write_effective_settings(run_directory(fallback=settings.data_dir), "replay", settings)
"""

from __future__ import annotations

import dataclasses
import functools
import inspect
import json
import os
import re
import time
import types
import typing
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Annotated, Any, Self, TypeVar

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
        return env_var(cls, field)


def env_var(settings: type[BaseSettings], field: str) -> str:
    """The environment variable a pydantic-settings class reads ``field`` from: its
    ``env_prefix`` and the field's name, upper-cased (``SEASNAKE_REPLAY_CAPACITY``)."""
    if field not in settings.model_fields:
        raise KeyError(f"{settings.__name__} has no field {field!r}")
    prefix = settings.model_config.get("env_prefix", ENV_PREFIX) or ""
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
    required = settings.model_fields[field].is_required()
    default = None if required else field_default(settings, field)
    said = required or (default is None and "default" in text)  # "(default: the run's)"
    details = [] if said else [f"default: {_shown(default)}"]
    env = env_var(settings, field) if issubclass(settings, BaseSettings) else None
    details += [f"env {env}"] if env else []
    if not details:
        return typer.Option(*param_decls, help=text, show_default=False, **kwargs)
    return typer.Option(
        *param_decls, help=f"{text} ({'; '.join(details)})", show_default=False, **kwargs
    )


def _shown(value: Any) -> str:
    if isinstance(value, Path):
        return str(value)
    if isinstance(value, tuple | list):
        return ",".join(str(v) for v in value) if value else "none"
    if value == "":
        return '""'
    return "none" if value is None else str(value)


M = TypeVar("M", bound=BaseModel)


@dataclasses.dataclass(frozen=True, init=False)
class Flag:
    """How a settings field shows on a command line when not as ``--field-name``: its flag
    declarations (``"--env"``, ``"--explore/--no-explore"``, ``"--out", "-o"``), whether it is
    hidden, and how its text becomes the field's value (``parse``, e.g. JSON)."""

    field: str
    decls: tuple[str, ...] = ()
    hidden: bool = False
    parse: Callable[[Any], Any] | None = None
    option_type: Any = None  # the CLI type when it is not the field's (e.g. str for a dict)

    def __init__(
        self,
        field: str,
        *decls: str,
        hidden: bool = False,
        parse: Callable[[Any], Any] | None = None,
        option_type: Any = None,
    ) -> None:
        for name, value in (("field", field), ("decls", decls), ("hidden", hidden),
                            ("parse", parse), ("option_type", option_type)):  # fmt: skip
            object.__setattr__(self, name, value)

    @property
    def parameter(self) -> str:
        """The command's parameter name: the first long flag's (``--env`` -> ``env``)."""
        for decl in self.decls:
            if decl.startswith("--"):
                return decl[2:].split("/")[0].replace("-", "_")
        return self.field

    @property
    def flag(self) -> str:
        """The flag a user types (for messages)."""
        return f"--{self.parameter.replace('_', '-')}"


@dataclasses.dataclass
class SettingsOptions:
    """The options :func:`settings_command` gave a command: field -> :class:`Flag`."""

    settings: type[BaseModel]
    flags: dict[str, Flag] = dataclasses.field(default_factory=dict)

    def flag_of(self, field_name: str) -> str:
        flag = self.flags.get(field_name)
        return flag.flag if flag else f"--{field_name.replace('_', '-')}"

    def build(self, given: Mapping[str, Any]) -> Any:
        """The settings from the environment with the given flags (by field) on top; a bad value
        is a usage error naming its flag and environment variable."""
        import typer
        from pydantic import ValidationError

        values = {}
        for name, value in given.items():
            parse = self.flags[name].parse if name in self.flags else None
            values[name] = parse(value) if parse is not None and value is not None else value
        try:
            if issubclass(self.settings, ProcessSettings):
                return self.settings.from_flags(**values)
            return self.settings(**{k: v for k, v in values.items() if v is not None})
        except ValidationError as exc:
            problems = []
            for error in exc.errors():
                name = str(error["loc"][0]) if error["loc"] else "?"
                where = self.flag_of(name)
                if issubclass(self.settings, BaseSettings) and name in self.settings.model_fields:
                    where += f" (env {env_var(self.settings, name)})"
                problems.append(f"{where}: {error['msg']}")
            raise typer.BadParameter("; ".join(problems)) from None


def settings_command(
    settings: type[M], *fields: str | Flag, into: str = "settings"
) -> Callable[[Callable[..., Any]], Callable[..., Any]]:
    """Decorate a typer command so that it takes one option per named field of ``settings``
    (:func:`option`: its help from the field, default "not given") and is called with
    ``into=<the settings built from them>`` (flags on top of the environment, on top of the
    defaults) instead; the command's other parameters stay as written. The options given are
    kept on the wrapper as ``settings_options`` (:class:`SettingsOptions`, for tests and for
    messages that name a flag)."""
    flags = [f if isinstance(f, Flag) else Flag(f) for f in fields]
    options = SettingsOptions(settings, {f.field: f for f in flags})

    def decorate(command: Callable[..., Any]) -> Callable[..., Any]:
        own = inspect.signature(command, eval_str=True)
        parameters = [
            inspect.Parameter(
                f.parameter,
                inspect.Parameter.KEYWORD_ONLY,
                annotation=Annotated[
                    _option_type(settings, f),
                    option(settings, f.field, *f.decls, hidden=f.hidden),
                ],
                default=... if settings.model_fields[f.field].is_required() else None,
            )
            for f in flags
        ]
        rest = [
            p.replace(kind=inspect.Parameter.KEYWORD_ONLY)
            for name, p in own.parameters.items()
            if name != into
        ]

        @functools.wraps(command)
        def wrapper(**kwargs: Any) -> Any:
            given = {f.field: kwargs.pop(f.parameter, None) for f in flags}
            return command(**{into: options.build(given)}, **kwargs)

        wrapper.__signature__ = own.replace(parameters=parameters + rest)  # type: ignore[attr-defined]
        wrapper.__annotations__ = {p.name: p.annotation for p in parameters + rest}
        del wrapper.__wrapped__  # typer reads the signature above, not the command's
        wrapper.settings_options = options  # type: ignore[attr-defined]
        return wrapper

    return decorate


def options_of(command: Callable[..., Any]) -> SettingsOptions:
    """The :class:`SettingsOptions` :func:`settings_command` kept on ``command``."""
    options = getattr(command, "settings_options", None)
    if not isinstance(options, SettingsOptions):
        raise TypeError(f"{command!r} was not made by settings_command")
    return options


def _option_type(settings: type[BaseModel], flag: Flag) -> Any:
    """The CLI type of a field: its own when click has one (int, float, str, bool, Path, a
    list of those), else ``str`` (a JSON object, a literal), always optional (``None``: not
    given) unless the field is required."""
    if flag.option_type is not None:
        return flag.option_type
    info = settings.model_fields[flag.field]
    annotation = info.annotation
    if typing.get_origin(annotation) in (typing.Union, types.UnionType):
        members = [a for a in typing.get_args(annotation) if a is not type(None)]
        annotation = members[0] if len(members) == 1 else str
    simple = (int, float, str, bool, Path)
    if typing.get_origin(annotation) is list and typing.get_args(annotation)[0] in simple:
        chosen: Any = annotation
    else:
        chosen = annotation if annotation in simple else str
    return chosen if info.is_required() else chosen | None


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
