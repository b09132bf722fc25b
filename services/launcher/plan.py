"""From compose services (+ preset, + ``--scale``) to the exact local processes to start.

The plan keeps each service's command, environment and replica count, and rewrites only what a
local run must: the router endpoint (the launcher's embedded router), the namespace, named
volumes (a folder under the run directory), and the ``seasnake`` / ``python`` executables (this
interpreter, so the session runs from the same virtualenv). ``--print-plan`` shows it.
"""

from __future__ import annotations

import fnmatch
import os
import sys
from collections.abc import Mapping
from pathlib import Path

from pydantic import BaseModel, Field

from seasnake.common.bus_settings import BusSettings
from seasnake.common.settings import RUN_DIR_ENV, env_var
from seasnake.services.actors.settings import WindowActorSettings
from seasnake.services.launcher.compose import ComposeError, ServiceDef
from seasnake.services.launcher.presets import Preset

#: the variables the launcher sets on its processes, named by the settings classes that read them
CONNECT_ENV = env_var(BusSettings, "zenoh_connect")  # SEASNAKE_ZENOH_CONNECT
NAMESPACE_ENV = env_var(BusSettings, "namespace")  # SEASNAKE_NAMESPACE
CREDENTIALS_ENV = env_var(BusSettings, "credentials")  # SEASNAKE_CREDENTIALS
REPLICA_ENV = env_var(WindowActorSettings, "replica")  # SEASNAKE_REPLICA


class ProcessSpec(BaseModel):
    """One local process of the session."""

    name: str = Field(description="service, or service.N for replicas")
    service: str
    replica: int = 0
    argv: list[str]
    env: dict[str, str] = Field(description="variables set on top of the launcher's environment")
    restart: str = "no"
    status_key: str | None = None
    stop_order: int = 0
    depends_on: dict[str, str] = Field(default_factory=dict)


def resolve_executable(command: list[str]) -> list[str]:
    """``seasnake ...`` and ``python ...`` run with this interpreter (same virtualenv)."""
    if not command:
        raise ComposeError("a service has an empty command")
    head, rest = command[0], command[1:]
    if head == "seasnake":
        return [sys.executable, "-m", "seasnake.cli.app", *rest]
    if head in ("python", "python3"):
        return [sys.executable, *rest]
    return list(command)


def _is_option(token: str) -> bool:
    return token.startswith("--") and len(token) > 2


def _option_name(token: str) -> str:
    return token.split("=", 1)[0]


def _option_groups(args: list[str]) -> list[list[str]]:
    """``args`` cut before each ``--option``: an option with the values that follow it (a
    leading group may hold bare values)."""
    groups: list[list[str]] = []
    for token in args:
        if _is_option(token) or not groups:
            groups.append([token])
        else:
            groups[-1].append(token)
    return groups


def merge_options(command: list[str], args: list[str]) -> list[str]:
    """``command`` with a preset's ``args`` merged in: an option the command already has is
    replaced (at its place, with as many values as the preset gives it), the rest appended.

    Appending alone gave ``--seconds 15 --seconds 10``, where the last one only wins if the
    program's parser happens to let it, and the plan shows both.
    """
    merged = list(command)
    appended: list[str] = []
    for group in _option_groups(args):
        head = group[0]
        if not _is_option(head):
            appended += group
            continue
        name, arity = _option_name(head), len(group) - 1 + ("=" in head)
        positions = [i for i, token in enumerate(merged) if _option_name(token) == name]
        if not positions:
            appended += group
            continue
        for at in reversed(positions):
            end = at + 1
            if "=" not in merged[at]:
                while end < len(merged) and end - at - 1 < arity and not _is_option(merged[end]):
                    end += 1
            merged[at:end] = group if at == positions[0] else []
    return merged + appended


def _map_mounts(value: str, mounts: Mapping[str, Path]) -> str:
    """Replace a container path under a mount target with the local folder behind it."""
    for target, local in mounts.items():
        root = target.rstrip("/")
        if value == root or value.startswith(root + "/"):
            return str(local) + value[len(root) :]
    return value


def selected(services: Mapping[str, ServiceDef], preset: Preset) -> list[ServiceDef]:
    """The services the preset runs (all non-router services when it names none)."""
    chosen = []
    for service in services.values():
        if service.is_router:
            continue
        if preset.services is None or any(
            fnmatch.fnmatchcase(service.name, pattern) for pattern in preset.services
        ):
            chosen.append(service)
    if preset.services is not None:
        for pattern in preset.services:
            if not any(fnmatch.fnmatchcase(name, pattern) for name in services):
                raise ComposeError(f"preset {preset.name!r} names no such service {pattern!r}")
    return chosen


def build_plan(
    services: Mapping[str, ServiceDef],
    preset: Preset,
    *,
    router_endpoint: str,
    run_dir: Path,
    namespace: str | None = None,
    scale: Mapping[str, int] | None = None,
) -> list[ProcessSpec]:
    """Every process to start, in start order (dependencies first)."""
    scale = dict(scale or {})
    for name in scale:
        if name not in services:
            raise ComposeError(f"--scale names no such service {name!r}")
    for name in preset.overrides:
        if name not in services:
            raise ComposeError(f"preset {preset.name!r} overrides no such service {name!r}")
    chosen = selected(services, preset)
    names = {service.name for service in chosen}
    plan: list[ProcessSpec] = []
    for service in _dependency_order(chosen, services):
        override = preset.overrides.get(service.name)
        replicas = service.replicas
        command = list(service.command)
        env = dict(service.environment)
        if override is not None:
            replicas = override.replicas if override.replicas is not None else replicas
            command = list(override.command) if override.command is not None else command
            command = merge_options(command, override.args)
            env.update(override.environment)
        replicas = scale.get(service.name, replicas)
        mounts = {target: run_dir / volume for volume, target in service.volumes.items()}
        mounts.update({target: Path(host) for target, host in service.binds.items()})
        argv = [_map_mounts(arg, mounts) for arg in resolve_executable(command)]
        env = {key: _map_mounts(value, mounts) for key, value in env.items()}
        env[CONNECT_ENV] = router_endpoint
        env["PYTHONUNBUFFERED"] = "1"
        env[RUN_DIR_ENV] = str(run_dir)  # where each process records its settings
        if namespace:
            env[NAMESPACE_ENV] = namespace
        for replica in range(replicas):
            plan.append(
                ProcessSpec(
                    name=service.name if replicas == 1 else f"{service.name}.{replica + 1}",
                    service=service.name,
                    replica=replica,
                    argv=argv,
                    env={**env, REPLICA_ENV: str(replica)},
                    restart=service.restart,
                    status_key=service.status_key,
                    stop_order=service.stop_order,
                    depends_on={
                        dep: cond for dep, cond in service.depends_on.items() if dep in names
                    },
                )
            )
    return plan


def _dependency_order(
    chosen: list[ServiceDef], services: Mapping[str, ServiceDef]
) -> list[ServiceDef]:
    names = {service.name for service in chosen}
    done: list[ServiceDef] = []
    visiting: set[str] = set()

    def visit(service: ServiceDef) -> None:
        if service in done:
            return
        if service.name in visiting:
            raise ComposeError(f"dependency cycle through {service.name!r}")
        visiting.add(service.name)
        for dep in service.depends_on:
            if dep in names:
                visit(services[dep])
        visiting.discard(service.name)
        done.append(service)

    for service in chosen:
        visit(service)
    return done


def local_env(spec: ProcessSpec) -> dict[str, str]:
    """The full environment of a process: the launcher's, then the plan's variables."""
    return {**os.environ, **spec.env}
