"""Shared fixtures: the shipped robot logs, a real Zenoh router, service processes."""

from __future__ import annotations

import os
import signal
import uuid
from collections.abc import Iterator
from pathlib import Path

import pytest
from processes import free_port, router

# A background job of a non-interactive shell starts with SIGINT ignored, and every process the
# tests start would inherit that (an ignored signal stays ignored across exec): the Ctrl-C tests
# would then fail for a reason that is not theirs. A handler (not SIG_IGN) is reset to the
# default in each child.
if signal.getsignal(signal.SIGINT) == signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)

REPO = Path(__file__).resolve().parents[1]
#: the example raw logs that ship in the repository (3 of the robot's 16: compliant/reverse-50639,
#: learned/reverse-50640, learned/forward-50445); all 16 are in deploy/trials/hardware-trials.mcap
HARDWARE_TRIALS = REPO / "examples" / "hardware-trials"
#: the compose specification's JSON schema (a copy, tests/fixtures/README.md says where from)
COMPOSE_SCHEMA = REPO / "tests" / "fixtures" / "compose-spec.json"
#: an optional extra source of all 16 raw logs (CI lays it beside the clone); never required
SHARED_TRIALS = (
    Path(os.environ.get("SEASNAKE_SHARED", REPO.parent / "shared")) / "data" / "hardware-trials"
)


@pytest.fixture(scope="session")
def hardware_trials() -> Path:
    assert HARDWARE_TRIALS.is_dir(), f"the shipped robot logs are missing at {HARDWARE_TRIALS}"
    return HARDWARE_TRIALS


__all__ = ["free_port"]  # tests import it from here too


@pytest.fixture(scope="session")
def default_sim_database() -> Path:
    """The default preset's simulated trials, generated into the user's cache (where every
    ``seasnake up`` of the default preset looks, whatever its environment) before a test
    starts such a session, so a session's start-up is not timed against a first generation
    (about 70 s on a quiet 2-core machine, minutes on a loaded one)."""
    from seasnake.deploy import COMPOSE_FILE
    from seasnake.services.launcher.presets import load_preset
    from seasnake.services.launcher.sim_database import ensure_database

    spec = load_preset("default", COMPOSE_FILE).sim_database
    assert spec is not None, "the default preset has no simulated database"
    return ensure_database(spec, echo=lambda _line: None)


@pytest.fixture(scope="session")
def zenoh_router() -> Iterator[str]:
    """A real Zenoh router (in this process) on a free loopback port; yields its endpoint.

    Deliberately the open (``--insecure``) bus: service tests speak as any actor id they like.
    The secure default (TLS + ACL) is what every ``seasnake up`` test runs, and
    ``test_security_*.py`` test it directly (docs/security.md)."""
    with router() as endpoint:
        yield endpoint


@pytest.fixture
def namespace() -> str:
    """A fresh namespace per test, so tests sharing the router never see each other."""
    return f"t{uuid.uuid4().hex[:10]}"


@pytest.fixture
def bus_env(zenoh_router: str, namespace: str) -> dict[str, str]:
    """Environment for a service process connected to the test router and namespace."""
    env = dict(os.environ)
    env.update(SEASNAKE_ZENOH_CONNECT=zenoh_router, SEASNAKE_NAMESPACE=namespace)
    return env


@pytest.fixture
def bus_settings(zenoh_router: str, namespace: str):
    from seasnake.common.bus_settings import BusSettings

    return BusSettings(zenoh_connect=[zenoh_router], namespace=namespace)


@pytest.fixture
def bus_session(bus_settings):
    from seasnake.common.bus import open_session

    session = open_session(bus_settings)
    try:
        yield session
    finally:
        session.close()
