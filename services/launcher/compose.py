"""Reading ``deploy/compose.yaml`` the way ``docker compose`` does, for local processes.

Only what a local run needs is interpreted: each service's ``command``, ``environment`` (with
``${VAR}`` / ``${VAR:-default}`` interpolation and ``$$`` escapes), ``deploy.replicas``,
``restart``, ``depends_on``, ``volumes`` (named ones become folders of the run directory, bind
mounts their host paths) and the ``org.seasnake.*`` labels. Services with
``org.seasnake.local: router`` (the Zenoh router image) are stood in for by the launcher's
embedded router.
"""

from __future__ import annotations

import os
import re
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import yaml
from pydantic import BaseModel, Field

ROUTER_LABEL = "org.seasnake.local"
STATUS_LABEL = "org.seasnake.status-key"
STOP_ORDER_LABEL = "org.seasnake.stop-order"
_VARIABLE = re.compile(r"\$(?:\$|\{([A-Za-z_][A-Za-z0-9_]*)(?:(:?-)([^}]*))?\}|([A-Za-z_]\w*))")


class ComposeError(ValueError):
    """A compose file that cannot be run locally (with the reason)."""


class ServiceDef(BaseModel):
    """One compose service, as the launcher needs it."""

    name: str
    command: list[str] = Field(default_factory=list)
    environment: dict[str, str] = Field(default_factory=dict)
    replicas: int = 1
    restart: str = "no"
    depends_on: dict[str, str] = Field(default_factory=dict, description="service -> condition")
    volumes: dict[str, str] = Field(default_factory=dict, description="named volume -> target")
    binds: dict[str, str] = Field(default_factory=dict, description="target -> host path")
    labels: dict[str, str] = Field(default_factory=dict)

    @property
    def is_router(self) -> bool:
        return self.labels.get(ROUTER_LABEL) == "router"

    @property
    def status_key(self) -> str | None:
        return self.labels.get(STATUS_LABEL)

    @property
    def stop_order(self) -> int:
        """Lower stops first (actors before the learner before replay)."""
        return int(self.labels.get(STOP_ORDER_LABEL, "0"))


def interpolate(text: str, env: Mapping[str, str]) -> str:
    """Compose's variable substitution: ``${VAR}``, ``${VAR:-default}``, ``${VAR-default}``,
    ``$VAR`` and ``$$`` for a literal dollar."""

    def substitute(match: re.Match[str]) -> str:
        if match.group(0) == "$$":
            return "$"
        name = match.group(1) or match.group(4)
        operator, default = match.group(2), match.group(3) or ""
        value = env.get(name)
        if operator == ":-" and not value:
            return default
        if operator == "-" and value is None:
            return default
        return value or ""

    return _VARIABLE.sub(substitute, text)


def _interpolate_tree(node: Any, env: Mapping[str, str]) -> Any:
    if isinstance(node, str):
        return interpolate(node, env)
    if isinstance(node, list):
        return [_interpolate_tree(item, env) for item in node]
    if isinstance(node, dict):
        return {key: _interpolate_tree(value, env) for key, value in node.items()}
    return node


def _as_dict(value: Any, what: str) -> dict[str, str]:
    if value is None:
        return {}
    if isinstance(value, dict):
        return {str(k): "" if v is None else str(v) for k, v in value.items()}
    if isinstance(value, list):
        out = {}
        for item in value:
            key, _, val = str(item).partition("=")
            out[key] = val
        return out
    raise ComposeError(f"{what} must be a mapping or a list of KEY=VALUE")


_YAML_NAMES = {dict: "mapping", list: "list", str: "string"}


def _expect(value: Any, kinds: type | tuple[type, ...], what: str) -> Any:
    """``value`` if it is one of ``kinds``; a ComposeError naming the field otherwise."""
    if not isinstance(value, kinds):
        wanted = kinds if isinstance(kinds, tuple) else (kinds,)
        names = " or ".join(_YAML_NAMES.get(k, k.__name__) for k in wanted)
        raise ComposeError(f"{what} must be a {names}, got {value!r}")
    return value


def _service(name: str, raw: dict[str, Any], base_dir: Path) -> ServiceDef:
    _expect(raw, dict, f"service {name!r}")
    command = _expect(raw.get("command", []), (list, str), f"{name}.command")
    if isinstance(command, str):
        import shlex

        command = shlex.split(command)
    depends = _expect(raw.get("depends_on", {}), (list, dict), f"{name}.depends_on")
    if isinstance(depends, list):
        depends = {dep: "service_started" for dep in depends}
    volumes: dict[str, str] = {}
    binds: dict[str, str] = {}
    for volume in _expect(raw.get("volumes", []), list, f"{name}.volumes"):
        if isinstance(volume, dict):
            source, target = volume.get("source"), volume.get("target")
        else:
            source, _, rest = str(volume).partition(":")
            target = rest.split(":")[0]
        if not source or not target:
            continue
        if str(source).startswith((".", "/", "~")):
            binds[str(target)] = str((base_dir / Path(str(source)).expanduser()).resolve())
        else:
            volumes[str(source)] = str(target)
    replicas = _expect(raw.get("deploy") or {}, dict, f"{name}.deploy").get("replicas", 1)
    return ServiceDef(
        name=name,
        command=[str(part) for part in command],
        environment=_as_dict(raw.get("environment"), f"{name}.environment"),
        replicas=int(replicas),
        restart=str(raw.get("restart", "no")),
        depends_on={dep: (cond or {}).get("condition", "service_started") if isinstance(cond, dict)
                    else "service_started" for dep, cond in depends.items()},
        volumes=volumes,
        binds=binds,
        labels=_as_dict(raw.get("labels"), f"{name}.labels"),
    )  # fmt: skip


def load_compose_dict(path: Path) -> dict[str, Any]:
    """The YAML document of a compose file (anchors and merge keys resolved)."""
    try:
        document = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as exc:
        raise ComposeError(f"cannot read compose file {path}: {exc}") from None
    if not isinstance(document, dict) or not isinstance(document.get("services"), dict):
        raise ComposeError(f"{path} has no services mapping")
    return document


def load_services(path: Path, env: Mapping[str, str] | None = None) -> dict[str, ServiceDef]:
    """The services of a compose file, variables substituted from ``env`` (default: os.environ)."""
    document = _interpolate_tree(load_compose_dict(path), os.environ if env is None else env)
    return {
        name: _service(name, raw or {}, path.resolve().parent)
        for name, raw in document["services"].items()
        if not str(name).startswith("x-")
    }
