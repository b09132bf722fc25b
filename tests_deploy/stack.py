"""One compose project of the deployment tests: its commands, containers, health and the
``seasnake status`` of its learner as seen from the host through the published router port."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from tests_deploy.engine import run, wait_for

REPO = Path(__file__).resolve().parents[1]
COMPOSE_FILE = REPO / "deploy" / "compose.yaml"
PHASES: list[tuple[str, float]] = []


@contextmanager
def phase(name: str):
    """Time one phase of a deployment test; printed now and in the closing summary."""
    print(f"\n[deploy] {name} ...", flush=True)
    start = time.monotonic()
    try:
        yield
    finally:
        took = time.monotonic() - start
        PHASES.append((name, took))
        print(f"[deploy] {name}: {took:.1f} s", flush=True)


class Stack:
    """``docker compose -p PROJECT -f deploy/compose.yaml ...`` with a fixed environment."""

    def __init__(self, compose: list[str], project: str, port: int, **env: str) -> None:
        self.compose, self.project, self.port = compose, project, port
        self.env = {**os.environ, "SEASNAKE_ROUTER_ADDRESS": "127.0.0.1",
                    "SEASNAKE_ROUTER_PORT": str(port), **env}  # fmt: skip

    def __call__(self, *args: str, timeout: float = 600) -> str:
        return run([*self.compose, "-p", self.project, "-f", str(COMPOSE_FILE), *args],
                   timeout=timeout, env=self.env)  # fmt: skip

    def containers(self, service: str | None = None, running_only: bool = True) -> list[dict]:
        """``docker inspect`` of the project's containers (of one service)."""
        filters = ["--filter", f"label=com.docker.compose.project={self.project}"]
        if service:
            filters += ["--filter", f"label=com.docker.compose.service={service}"]
        ids = run(["docker", "ps", "-q", *([] if running_only else ["-a"]), *filters]).split()
        return json.loads(run(["docker", "inspect", *ids])) if ids else []

    def container(self, service: str) -> dict:
        (found,) = self.containers(service)
        return found

    def healthy(self, services: list[str]) -> bool:
        """Every container of ``services`` runs, and is healthy where it has a health check."""
        for service in services:
            found = self.containers(service)
            if not found:
                return False
            for info in found:
                state = info["State"]
                if not state["Running"] or state.get("Health", {}).get("Status", "healthy") != (
                    "healthy"
                ):
                    return False
        return True

    def status(self, timeout: float = 5.0) -> dict[str, Any]:
        """``seasnake status --json`` on the host, through the published router port."""
        result = subprocess.run(
            [sys.executable, "-m", "seasnake.cli.app", "status", "--json", "--timeout",
             str(timeout), "--connect", f"tcp/127.0.0.1:{self.port}"],
            capture_output=True, text=True, timeout=timeout + 60,
            env={**os.environ, "SEASNAKE_NAMESPACE": self.env.get("SEASNAKE_NAMESPACE", "default")},
        )  # fmt: skip
        if result.returncode != 0:
            raise RuntimeError(f"seasnake status: {result.stderr.strip()[-500:]}")
        return json.loads(result.stdout)

    def alive_actors(self, kind: str | None = None) -> list[dict]:
        learner = self.status().get("learner") or {}
        return [a for a in learner.get("actors") or []
                if a.get("alive") and (kind is None or a.get("kind") == kind)]  # fmt: skip

    def wait_healthy(self, services: list[str], deadline_s: float = 900) -> None:
        wait_for(f"{self.project}: {', '.join(services)} healthy",
                 lambda: self.healthy(services), deadline_s, every_s=2)  # fmt: skip

    def down(self) -> None:
        """Remove everything of the project (containers, networks, volumes), whatever state."""
        subprocess.run(
            [*self.compose, "-p", self.project, "-f", str(COMPOSE_FILE), "--profile", "paper",
             "--profile", "windows", "down", "-v", "--remove-orphans", "-t", "5"],
            capture_output=True, text=True, timeout=300, env=self.env,
        )  # fmt: skip


def exit_codes(containers: list[dict]) -> dict[str, int]:
    """Container name -> exit code, re-read after the containers stopped."""
    ids = [c["Id"] for c in containers]
    if not ids:
        return {}
    return {info["Name"].lstrip("/"): info["State"]["ExitCode"]
            for info in json.loads(run(["docker", "inspect", *ids]))}  # fmt: skip
