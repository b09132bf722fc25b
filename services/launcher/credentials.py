"""Throwaway credentials for one ``seasnake up`` session (secure by default).

Every planned process gets its own identity (its certificate's common name) and role, and the
folder ``<run-dir>/credentials/<identity>`` through ``SEASNAKE_CREDENTIALS``; the embedded
router is built from ``<run-dir>/credentials/router`` (TLS + the ACL of
``common/access_policy.py``). A few spare actor identities (``guest-1``, ...) let an extra actor
join from another shell: ``seasnake actor env --connect tls/... --credentials
<run-dir>/credentials/guest-1``; ``reader`` is for ``seasnake status``, ``operator`` for
``seasnake replay ingest``.
"""

from __future__ import annotations

from pathlib import Path

from seasnake.common.credentials import Manifest, make_credentials
from seasnake.services.launcher.compose import ComposeError, ServiceDef
from seasnake.services.launcher.plan import CONNECT_ENV, CREDENTIALS_ENV, ProcessSpec

ROLE_LABEL = "org.seasnake.role"
CREDENTIALS_DIR = "credentials"
READER = "reader"
OPERATOR = "operator"


def role_of(service: ServiceDef) -> str:
    """A service's role: its ``org.seasnake.role`` label, else by name (``learner`` or
    ``*-learner``, ``replay``), else ``actor``."""
    label = service.labels.get(ROLE_LABEL)
    if label:
        if label not in ("learner", "replay", "actor"):
            raise ComposeError(
                f"service {service.name!r}: {ROLE_LABEL} must be learner, replay or actor"
            )
        return label
    if service.name == "learner" or service.name.endswith("-learner"):
        return "learner"
    if service.name == "replay":
        return "replay"
    return "actor"


def identity_of(spec: ProcessSpec) -> str:
    """The identity of one planned process: its name with replica dots as dashes
    (``actor.2`` -> ``actor-2``), a valid key chunk."""
    return spec.name.replace(".", "-")


def guest_names(count: int) -> list[str]:
    return [f"guest-{i + 1}" for i in range(count)]


def with_credentials(plan: list[ProcessSpec], root: Path, endpoint: str) -> list[ProcessSpec]:
    """The plan with each process's ``SEASNAKE_CREDENTIALS`` and the router's TLS endpoint."""
    out = []
    for spec in plan:
        env = {
            **spec.env,
            CREDENTIALS_ENV: str(root / identity_of(spec)),
            CONNECT_ENV: endpoint,
        }
        out.append(spec.model_copy(update={"env": env}))
    return out


def without_credentials(plan: list[ProcessSpec]) -> list[ProcessSpec]:
    """``--insecure``: processes must not pick up credentials from the launcher's environment."""
    return [spec.model_copy(update={"env": {**spec.env, CREDENTIALS_ENV: ""}}) for spec in plan]


def session_credentials(
    plan: list[ProcessSpec],
    root: Path,
    roles: dict[str, str],
    guests: int = 2,
) -> Manifest:
    """Make the session's authority and identities under ``root`` (``roles``: service ->
    role, from :func:`role_of`)."""
    by_role: dict[str, list[str]] = {"learner": [], "replay": [], "actor": []}
    for spec in plan:
        by_role[roles.get(spec.service, "actor")].append(identity_of(spec))
    return make_credentials(
        root,
        actors=[*by_role["actor"], *guest_names(guests)],
        learners=tuple(by_role["learner"]),
        replays=tuple(by_role["replay"]),
        readers=(READER,),
        operators=(OPERATOR,),
        days=30,
    )
