"""`seasnake up` end to end on the cartpole preset: CartPole-v1 env actors learn to a mean return
of 195 within a fixed env-step budget, an extra actor joins from "another shell" and shows in
status, and the session stops cleanly with a checkpoint and an evaluation, leaving no process.

The session is the default, secure one (TLS + access control): this test reads the bus with the
session's ``reader`` credentials and the extra actor joins with its ``guest-1`` identity."""

from __future__ import annotations

import os
import signal
from pathlib import Path

from conftest import free_port
from processes import start, stop, wait_until
from session_helpers import GradientLog, port_open, processes_with_env

from seasnake.common.bus import open_session, query_json
from seasnake.common.bus_settings import BusSettings
from seasnake.common.keys import Keys

ENV_STEP_BUDGET = 200_000  # CartPole steps (all actors) to reach a mean return of 195
GOAL = 195.0
JOINER = "guest-1"  # the spare identity `seasnake up` makes for an actor joining


def _replica_pids(namespace: str, replica: str) -> list[int]:
    """Pids of the session's compose actor of this replica index (``SEASNAKE_REPLICA``)."""
    ours = set(processes_with_env("SEASNAKE_NAMESPACE", namespace))
    actors = set(processes_with_env("SEASNAKE_ENV_ID", "CartPole-v1"))
    return sorted(ours & actors & set(processes_with_env("SEASNAKE_REPLICA", replica)))


def _alive(status: dict | None) -> set[str]:
    if not status:
        return set()
    return {a["id"] for a in status.get("actors", []) if a.get("alive")}


def test_cartpole_session_learns_lets_an_actor_join_and_stops_cleanly(
    tmp_path: Path, namespace: str
) -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    env = {**os.environ, "SEASNAKE_NAMESPACE": namespace}
    up = start(
        ["-m", "seasnake.cli.app", "up", "-p", "cartpole", "--listen", endpoint, "--run-dir",
         str(tmp_path), "--duration", "600"],
        env=env,
    )  # fmt: skip
    joined = None
    try:
        wait_until(lambda: port_open(endpoint) or up.poll() is not None, 60, what="router")
        assert up.poll() is None, stop(up)
        credentials = tmp_path / "credentials"
        bus = BusSettings(
            zenoh_connect=[endpoint], namespace=namespace, credentials=credentials / "reader"
        )
        session = open_session(bus)
        keys = Keys(namespace)
        log = GradientLog(session, keys.learner_gradients)
        try:
            status = wait_until(
                lambda: (s := query_json(session, keys.learner_status, 1.0)) and
                len(_alive(s)) == 2 and s,
                90, interval_s=0.3, what="the learner listing the 2 compose actors",
            )  # fmt: skip
            reached = wait_until(
                lambda: log.first_reaching(GOAL) or log.env_steps > ENV_STEP_BUDGET,
                240, interval_s=0.5, what="a mean return of 195",
            )  # fmt: skip
            assert log.first_reaching(GOAL) is not None, (
                f"no 20-episode mean of {GOAL} within {log.env_steps} steps; last returns "
                f"{log.returns[-20:]}"
            )
            assert reached <= ENV_STEP_BUDGET
            version_before = status["version"]

            # an extra actor joins from another shell and shows in status within seconds
            joined = start(
                ["-m", "seasnake.cli.app", "actor", "env", "--env", "CartPole-v1", "--connect",
                 endpoint, "--namespace", namespace, "--credentials",
                 str(credentials / "guest-1")],
            )  # fmt: skip
            wait_until(
                lambda: JOINER in _alive(query_json(session, keys.learner_status, 1.0)),
                60, interval_s=0.3, what="the joining actor in status",
            )  # fmt: skip
            wait_until(lambda: JOINER in log.actors, 30, what="the joiner's gradients")
            assert stop(joined) and joined.returncode == 0
            wait_until(
                lambda: JOINER not in _alive(query_json(session, keys.learner_status, 1.0)),
                30, interval_s=0.3, what="the joiner leaving status",
            )  # fmt: skip
            # the session goes on without it
            after = query_json(session, keys.learner_status, 2.0)
            assert after is not None and after["version"] > version_before
            assert len(_alive(after)) == 2
            replay = query_json(session, keys.replay_status, 2.0)
            assert replay is not None

            # a compose actor that dies is restarted (restart: unless-stopped)
            victim = _replica_pids(namespace, "1")
            assert len(victim) == 1
            os.kill(victim[0], signal.SIGKILL)
            wait_until(
                lambda: (pids := _replica_pids(namespace, "1")) and pids != victim
                and len(_alive(query_json(session, keys.learner_status, 1.0))) == 2,
                60, interval_s=0.3, what="the killed actor restarted by the launcher",
            )  # fmt: skip
            assert up.poll() is None
        finally:
            log.close()
            session.close()
        output = stop(up, sig=signal.SIGTERM, timeout=90)
    finally:
        if joined is not None and joined.poll() is None:
            stop(joined)
        if up.poll() is None:
            stop(up, sig=signal.SIGKILL)
    assert up.returncode == 0, output
    assert "stopping (SIGTERM)" in output
    checkpoints = sorted((tmp_path / "checkpoints").glob("*.pt"))
    assert checkpoints, output
    assert f"checkpoint: {checkpoints[-1]}" in output
    assert "evaluation: CartPole-v1, 5 greedy episodes" in output
    assert list((tmp_path / "replay-data").rglob("*.mcap")), "no transitions reached replay"
    assert processes_with_env("SEASNAKE_NAMESPACE", namespace) == []


def test_killing_the_launcher_leaves_no_orphans(tmp_path: Path, namespace: str) -> None:
    """Even a SIGKILLed launcher takes its processes with it (PR_SET_PDEATHSIG)."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    preset = tmp_path / "replay-only.yaml"
    preset.write_text("duration: 300\nservices: [replay]\n")
    up = start(
        ["-m", "seasnake.cli.app", "up", "--preset", str(preset), "--listen", endpoint,
         "--run-dir", str(tmp_path), "--namespace", namespace],
    )  # fmt: skip
    try:
        wait_until(
            lambda: processes_with_env("SEASNAKE_NAMESPACE", namespace), 60, what="replay started"
        )
        os.kill(up.pid, signal.SIGKILL)
        up.wait(timeout=10)
        wait_until(
            lambda: not processes_with_env("SEASNAKE_NAMESPACE", namespace),
            20, what="the children to die with the launcher",
        )  # fmt: skip
    finally:
        stop(up, sig=signal.SIGKILL)
