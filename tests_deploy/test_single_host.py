"""``docker compose up`` of deploy/compose.yaml on this machine, from the project's own image:
healthy services, ``seasnake status`` from the host, scaling, a killed learner resuming from its
checkpoint volume, the paper profile training on the shipped trial database, and a clean
``docker compose down`` that loses nothing in the volumes. Runs with compose v2; compose v1
(bookworm's docker-compose 1.29) validates the file and runs a shorter up/status/down."""

from __future__ import annotations

import time

import pytest

from tests_deploy.conftest import free_port
from tests_deploy.engine import run, wait_for
from tests_deploy.stack import COMPOSE_FILE, Stack, exit_codes, phase

CORE = ["router", "learner", "replay", "actor"]
SIGKILLED = 137


@pytest.fixture
def stack(compose: list[str], image: str):
    project = Stack(compose, "deploy-t1", free_port(), SEASNAKE_IMAGE=image,
                    SEASNAKE_LEARNER_CHECKPOINT_EVERY_S="5")  # fmt: skip
    project.down()
    try:
        yield project
    finally:
        project.down()


def _env_actor_ids(stack: Stack) -> set[str]:
    return {a["id"] for a in stack.alive_actors("env")}


@pytest.mark.timeout(3000)
def test_compose_stack_runs_scales_recovers_and_stops_cleanly(stack: Stack) -> None:
    with phase("compose config"):
        stack("config", "-q")

    with phase("up -d: every service healthy"):
        stack("up", "-d")
        stack.wait_healthy(CORE, deadline_s=900)
        assert len(stack.containers("actor")) == 2
        assert not stack.containers("offline")  # the paper profile is not started by default

    with phase("seasnake status from the host shows learner, replay and actors"):
        found = wait_for("2 env actors alive in status", lambda: len(_env_actor_ids(stack)) >= 2
                         and stack.status(), deadline_s=600)  # fmt: skip
        assert found["learner"]["namespace"] == "default"
        assert found["replay"]["trials"] == 16  # the shipped trial database, ingested
        wait_for("the learner applies gradients", lambda: (stack.status()["learner"]
                 ["gradients"]["applied"] or 0) > 0, deadline_s=600)  # fmt: skip

    with phase("--scale actor=4: new actors in status"):
        before = _env_actor_ids(stack)
        stack("up", "-d", "--scale", "actor=4")
        started = time.monotonic()
        ids = wait_for("4 env actors alive", lambda: (ids := _env_actor_ids(stack)) >= before
                       and len(ids) >= 4 and ids, deadline_s=600)  # fmt: skip
        print(
            f"[deploy] 4 actors in status {time.monotonic() - started:.1f} s after up "
            f"--scale returned (goal 30 s)",
            flush=True,
        )
        assert len(stack.containers("actor")) == 4 and len(ids) == 4

    with phase("learner killed: resumes from its checkpoint volume"):
        checkpointed = wait_for("a checkpoint", lambda: (stack.status()["learner"]["checkpoint"]
                                ["version"] or 0) > 0, deadline_s=600)  # fmt: skip
        learner = stack.container("learner")
        uptime = stack.status()["learner"]["uptime_s"]
        run(["docker", "kill", learner["Id"]])
        assert exit_codes([learner])[learner["Name"].lstrip("/")] == SIGKILLED
        stack("up", "-d", "--scale", "actor=4")
        stack.wait_healthy(["learner"], deadline_s=900)
        resumed = stack.status()["learner"]
        assert resumed["uptime_s"] < uptime  # a fresh process ...
        assert resumed["checkpoint"]["version"] >= checkpointed  # ... from the saved weights
        assert resumed["version"] >= resumed["checkpoint"]["version"] > 0
        assert stack.container("learner")["Id"] == learner["Id"]  # same container, same volume

    with phase("paper profile: offline workers train on the shipped database"):
        stack("--profile", "paper", "up", "-d", "--scale", "actor=1")
        stack.wait_healthy(["offline", "recorder"], deadline_s=900)

        def offline_applied() -> int:
            offline = stack.alive_actors("offline")
            return len(offline) >= 2 and sum(a["applied"] for a in offline) > 0

        wait_for("offline workers' gradients applied", offline_applied, deadline_s=900)
        replay = stack.status()["replay"]
        assert replay["trials"] >= 16 and replay["episodes_sampled"] > 0

    with phase("down within 15 s, nothing lost in the volumes"):
        final = stack.status()
        running = stack.containers()
        started = time.monotonic()
        stack("--profile", "paper", "stop")
        stopped = time.monotonic() - started
        codes = exit_codes(running)
        stack("--profile", "paper", "down")
        took = time.monotonic() - started
        assert not stack.containers(running_only=False), "containers left after down"
        # the learner (final checkpoint) and replay (flushed segments) stopped on SIGTERM; an
        # actor killed at the grace period loses at most its gradient in flight
        keepers = {n: c for n, c in codes.items() if "-learner-" in n or "-replay-" in n}
        assert set(keepers.values()) == {0}, codes
        print(
            f"[deploy] {len(running)} containers stopped in {stopped:.1f} s, down complete in "
            f"{took:.1f} s (goal 15 s); exit codes {codes}",
            flush=True,
        )
        stopped_at = final["learner"]["version"]
        stack("up", "-d", "--no-deps", "router", "learner", "replay")
        stack.wait_healthy(["router", "learner", "replay"], deadline_s=900)
        again = stack.status()
        assert again["learner"]["checkpoint"]["version"] >= stopped_at  # the final checkpoint
        assert again["replay"]["trials"] >= final["replay"]["trials"]
        assert again["replay"]["transitions"] >= final["replay"]["transitions"]


@pytest.mark.timeout(1800)
def test_compose_v1_runs_the_same_file(compose_legacy: list[str], image: str) -> None:
    """Bookworm's docker-compose 1.29 reads the file and runs it: the router, learner and replay
    become healthy and answer ``seasnake status`` from the host; they stop on SIGTERM."""
    stack = Stack(compose_legacy, "deploy-v1", free_port(), SEASNAKE_IMAGE=image)
    stack.down()
    try:
        with phase("compose v1: config, up -d, healthy, status, down"):
            assert "services:" in stack("config")
            stack("up", "-d", "router", "learner", "replay")
            stack.wait_healthy(["router", "learner", "replay"], deadline_s=900)
            found = stack.status()
            assert found["learner"]["version"] >= 0 and found["replay"]["trials"] == 16
            running = stack.containers()
            stack("stop")
            codes = exit_codes(running)
            print(f"[deploy] compose v1 stop: exit codes {codes}", flush=True)
            assert {c for n, c in codes.items() if "_learner_" in n or "_replay_" in n} == {0}
            stack("down")
    finally:
        stack.down()
    assert COMPOSE_FILE.is_file()
