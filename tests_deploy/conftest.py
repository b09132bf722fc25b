"""Fixtures of the deployment tests: the engine, the image, the compose implementations.

Run with ``make test-deploy``. Each phase's wall time is printed as it ends and again in the
closing summary. Everything a test creates (containers, networks, volumes, and the images when
they did not exist before) is removed at the end, also when a test fails; the engine is stopped
when these tests started it. ``SEASNAKE_KEEP_IMAGE=1`` keeps the images for a faster next run.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
from collections.abc import Iterator
from pathlib import Path

import pytest

from seasnake.common.bus import free_port  # noqa: F401 - the tests import it from here
from tests_deploy.engine import Engine, compose_v1, compose_v2, run
from tests_deploy.stack import PHASES, REPO, phase

IMAGE = os.environ.get("SEASNAKE_IMAGE", "seasnake:latest")
BASE_IMAGE = os.environ.get("SEASNAKE_BASE_IMAGE", "seasnake-base:bookworm")


@pytest.fixture(scope="session")
def workdir() -> Iterator[Path]:
    folder = Path(tempfile.mkdtemp(prefix="seasnake-deploy-test."))
    yield folder
    shutil.rmtree(folder, ignore_errors=True)


@pytest.fixture(scope="session")
def engine(workdir: Path) -> Iterator[Engine]:
    started = Engine(workdir)
    with phase("engine (install/start docker where missing)"):
        started.__enter__()
    try:
        yield started
    finally:
        started.__exit__(None, None, None)


def _image_exists(name: str) -> bool:
    return subprocess.run(["docker", "image", "inspect", name], capture_output=True).returncode == 0


@pytest.fixture(scope="session")
def image(engine: Engine) -> Iterator[str]:
    """The project's image, built by ``deploy/image.sh`` (what ``make image`` runs)."""
    existed = {name: _image_exists(name) for name in (IMAGE, BASE_IMAGE)}
    try:
        with phase("image build (deploy/image.sh)"):
            result = subprocess.run(
                ["bash", str(REPO / "deploy" / "image.sh")], cwd=REPO, text=True,
                capture_output=True, timeout=3600,
                env={**os.environ, "SEASNAKE_IMAGE": IMAGE, "SEASNAKE_BASE_IMAGE": BASE_IMAGE},
            )  # fmt: skip
            print(result.stderr.strip(), flush=True)
            assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
        size = int(run(["docker", "image", "inspect", "-f", "{{.Size}}", IMAGE]).strip())
        print(f"[deploy] image {IMAGE}: {size / 1e6:.0f} MB", flush=True)
        yield IMAGE
    finally:
        if os.environ.get("SEASNAKE_KEEP_IMAGE") != "1":
            for name, was_there in existed.items():
                if not was_there:
                    subprocess.run(["docker", "rmi", "-f", name], capture_output=True)
            subprocess.run(["docker", "image", "prune", "-f"], capture_output=True)


@pytest.fixture(scope="session")
def credentials(workdir: Path) -> Path:
    """The deployment's credentials, made by deploy/credentials.sh (what a user runs): host A's
    folder. Its router certificate also names ``router-a`` (host B's router joins it by that
    name); 16 actor identities, of which host B takes the last 6 (:func:`host_b_credentials`)."""
    folder = workdir / "credentials"
    with phase("credentials (deploy/credentials.sh: seasnake certs, 16 actor identities)"):
        script = str(REPO / "deploy" / "credentials.sh")
        env = {**os.environ, "PYTHON": sys.executable}
        run(["bash", script, str(folder), "--router-host", "router-a"], env=env)
    return folder


HOST_B_ACTORS = [f"actor-{i}" for i in range(11, 17)]


@pytest.fixture(scope="session")
def host_b_credentials(credentials: Path, workdir: Path) -> Path:
    """What deploy/multi-host.md tells a user to copy to host B: the router's folder and a share
    of the actor identities that host A then no longer uses (never the authority's key)."""
    folder = workdir / "host-b"
    (folder / "actors").mkdir(parents=True)
    run(["cp", "-a", str(credentials / "router"), str(folder / "router")])
    for name in HOST_B_ACTORS:
        shutil.move(str(credentials / "actors" / name), str(folder / "actors" / name))
    run(["chgrp", "10001", str(folder), str(folder / "actors")])
    run(["chmod", "0750", str(folder), str(folder / "actors")])
    return folder


@pytest.fixture(scope="session")
def compose(engine: Engine, workdir: Path) -> list[str]:
    """Compose v2 (``docker compose``), the one the deployment scenario runs with."""
    with phase("compose v2 (plugin, or Debian trixie's package)"):
        return compose_v2(workdir)


@pytest.fixture(scope="session")
def compose_legacy(engine: Engine) -> list[str]:
    """Compose v1 (Debian bookworm's docker-compose 1.29)."""
    with phase("compose v1 (Debian bookworm's docker-compose)"):
        return compose_v1()


def pytest_terminal_summary(terminalreporter, exitstatus, config) -> None:
    if not PHASES:
        return
    terminalreporter.section("deployment phases (wall time)")
    for name, took in PHASES:
        terminalreporter.write_line(f"{took:8.1f} s  {name}")
    terminalreporter.write_line(f"{sum(t for _, t in PHASES):8.1f} s  total")
