"""Bus settings shared by every service, read from the environment (``SEASNAKE_*``).

Every process of a session (learner, replay, actors, CLI) builds its Zenoh session from one
:class:`BusSettings`, so a deployment is configured the same way everywhere: by environment
variables in ``deploy/compose.yaml``, by flags on the command line, or by the defaults below
(the local embedded router on ``tcp/127.0.0.1:7447``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Literal

from pydantic import Field, field_validator
from pydantic_settings import BaseSettings, NoDecode, SettingsConfigDict

DEFAULT_ROUTER = "tcp/127.0.0.1:7447"
#: where ``seasnake router`` listens by default: every interface, the Zenoh port
DEFAULT_ROUTER_LISTEN = "tcp/0.0.0.0:7447"


def _split_endpoints(value: object) -> object:
    if isinstance(value, str):
        return [part.strip() for part in value.split(",") if part.strip()]
    return value


class BusSettings(BaseSettings):
    """Where to find the Zenoh router and which training namespace to use.

    ``SEASNAKE_ZENOH_CONNECT`` and ``SEASNAKE_ZENOH_LISTEN`` take comma-separated endpoints;
    ``SEASNAKE_NAMESPACE`` separates trainings that share one router. ``SEASNAKE_CREDENTIALS``
    is this process's credentials folder (``common/credentials.py``): with it the session
    authenticates to the router over mutual TLS (``tcp/`` endpoints are taken as ``tls/`` on the
    same address); without it the session is the open ``tcp`` bus of ``seasnake up --insecure``.
    """

    model_config = SettingsConfigDict(env_prefix="SEASNAKE_", extra="ignore")

    zenoh_connect: Annotated[list[str], NoDecode] = Field(default_factory=lambda: [DEFAULT_ROUTER])
    zenoh_listen: Annotated[list[str], NoDecode] = Field(default_factory=list)
    zenoh_mode: Literal["client", "peer"] = "client"
    namespace: str = Field(default="default", pattern=r"^[A-Za-z0-9_\-]+$")
    credentials: Path | None = None

    @field_validator("zenoh_connect", "zenoh_listen", mode="before")
    @classmethod
    def _comma_separated(cls, value: object) -> object:
        return _split_endpoints(value)

    @field_validator("credentials", mode="before")
    @classmethod
    def _empty_is_none(cls, value: object) -> object:
        return None if value == "" else value


class RouterSettings(BaseSettings):
    """``seasnake router`` (``deploy/compose.yaml``'s ``router`` service): where it listens and
    which other hosts' routers it joins (``SEASNAKE_ROUTER_*``). Its credentials folder is the
    bus's ``SEASNAKE_CREDENTIALS`` (:class:`BusSettings`)."""

    model_config = SettingsConfigDict(
        env_prefix="SEASNAKE_ROUTER_", extra="ignore", env_ignore_empty=True
    )

    listen: str = Field(
        default=DEFAULT_ROUTER_LISTEN, description="Endpoints to listen on (comma-separated)."
    )
    connect: str = Field(
        default="", description="Other hosts' routers to join (comma-separated; empty: none)."
    )
    insecure: bool = Field(
        default=False,
        description="Run an open tcp router without credentials (trusted networks only).",
    )
