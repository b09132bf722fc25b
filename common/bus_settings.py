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
#: gradient frames per second one actor identity may send through one router link (RouterSettings)
DEFAULT_MAX_GRADIENT_RATE = 1000.0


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
    """``seasnake router`` (``deploy/compose.yaml``'s ``router`` service): where it listens,
    which other hosts' routers it joins and how fast an identity may send it gradients
    (``SEASNAKE_ROUTER_*``; the router ``seasnake up`` runs reads ``max_gradient_rate`` from
    the environment too). Its credentials folder is the bus's ``SEASNAKE_CREDENTIALS``
    (:class:`BusSettings`).

    ``max_gradient_rate`` (issue 25): a holder of actor credentials can put thousands of
    gradient frames a second on its own key; the learner serves identities fairly, but every
    frame first costs the router's TLS re-encryption and a Python callback in the learner. The
    router's ingress downsampling (``common/access_policy.py``'s :func:`gradient_rate_limits`)
    drops an identity's frame arriving less than 1/rate s after the last one it let through on
    that link, before either cost. Honest senders are far slower, one identity per process:
    an offline worker about 120 gradients/s on the quiet 2-core machine (``make up``: 243
    updates/s from two, docs/results.md), a CartPole env actor 55/s on 0.38 of a core
    (docs/benchmarks.md); at 1000/s their frames need to be 1 ms apart, about a tenth of their
    own spacing. What the filter costs them (two frames the router handles within 1 ms: a
    burst, a backlog after a stall) shows as ``missing`` in the learner's status. Only with
    credentials (the rules are per identity); 0 turns it off.
    """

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
    max_gradient_rate: float = Field(
        default=DEFAULT_MAX_GRADIENT_RATE,
        ge=0,
        description="Gradient frames per second an actor identity may send through one router "
        "link: the router drops a frame that comes less than 1/rate s after the last one it let "
        "through (0: no limit; with credentials only).",
    )
