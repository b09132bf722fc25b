"""A window session over a real router: one `body` (a simulated snake) and its 6 `window`
workers, with the learner and the replay server. Every window's gradients are applied (none
rejected, the learner's env-step count is exactly the windows' rollouts, its weights moved),
transitions reach replay, status lists the 7 actors, and killing one window does not stop the
session: the body gives the missing window "no change" and counts it, and a new window can take
its place."""

from __future__ import annotations

import json
import signal
from pathlib import Path

import numpy as np
import torch
from processes import start, stop, wait_until

from seasnake.common.bus import query_bytes, query_json
from seasnake.common.codec import decode
from seasnake.common.keys import Keys
from seasnake.common.messages.learner import WeightsMessage
from seasnake.common.model import ActorCritic, window_policy_spec


def _alive(status: dict | None) -> dict[str, str]:
    if not status:
        return {}
    return {a["id"]: a.get("kind", "") for a in status.get("actors", []) if a.get("alive")}


def _record(status: dict, actor_id: str) -> dict:
    return next(a for a in status["actors"] if a["id"] == actor_id)


def _status(session, keys: Keys) -> dict:
    """The learner's status, or ``{}`` while it does not answer (so conditions retry)."""
    return query_json(session, keys.learner_status, 1.0) or {}


def _window(index: int, bus_env: dict[str, str]) -> object:
    return start(
        [
            "-m",
            "seasnake.services.actors",
            "window",
            "--window",
            str(index),
            "--actor-id",
            f"w{index}",
        ],
        env=bus_env,
    )


def test_window_session_learns_streams_and_survives_a_lost_window(
    tmp_path: Path, bus_env: dict[str, str], bus_session, namespace: str
) -> None:
    keys = Keys(namespace)
    procs = {
        "learner": start(
            ["-m", "seasnake.cli.app", "learner", "--checkpoint-dir", str(tmp_path / "ck")],
            env=bus_env,
        ),
        "replay": start(
            ["-m", "seasnake.cli.app", "replay", "--data-dir", str(tmp_path / "rp")], env=bus_env
        ),
    }
    try:
        wait_until(lambda: query_json(bus_session, keys.learner_status, 1.0), 60, what="learner")
        wait_until(lambda: query_json(bus_session, keys.replay_status, 1.0), 60, what="replay")
        procs["body"] = start(
            ["-m", "seasnake.services.actors", "body", "--actor-id", "body", "--seed", "3",
             "--deadline", "0.2"],
            env=bus_env,
        )  # fmt: skip
        for j in range(6):
            procs[f"w{j}"] = _window(j, bus_env)
        status = wait_until(
            lambda: (s := query_json(bus_session, keys.learner_status, 1.0))
            and len(_alive(s)) == 7 and s,
            90, interval_s=0.3, what="7 actors in status",
        )  # fmt: skip
        assert sorted(_alive(status)) == ["body", "w0", "w1", "w2", "w3", "w4", "w5"]
        windows = [f"w{j}" for j in range(6)]
        first = wait_until(
            lambda: (s := _status(bus_session, keys))
            and all(_record(s, w)["applied"] >= 2 for w in windows) and s,
            180, interval_s=0.3, what="two gradients of every window applied",
        )  # fmt: skip
        # applied correctly: no window's gradient refused, every applied rollout counted once
        # (each carries its own steps), and the weights moved from their seed-0 start
        assert all(_record(first, w)["rejected"] == 0 for w in windows), first["actors"]
        assert first["gradients"]["rejected_total"] == 0, first["gradients"]
        assert first["env_steps"] == sum(_record(first, w)["env_steps"] for w in windows)
        assert first["staleness"]["own_lag"]["max"] <= 2, first["staleness"]
        frames = query_bytes(bus_session, keys.learner_weights, timeout=3.0)
        header, arrays = decode(frames[0], WeightsMessage)
        torch.manual_seed(0)
        initial = ActorCritic(window_policy_spec()).flat_params()
        assert header.version >= 12 and np.isfinite(arrays["params"]).all()
        assert np.abs(arrays["params"] - initial).max() > 0
        wait_until(
            lambda: (r := query_json(bus_session, keys.replay_status, 1.0))
            and r["transitions_stored"] > 0,
            60, interval_s=0.3, what="the body's transitions in replay",
        )  # fmt: skip

        # one window dies: the body and the other windows go on, the window leaves status
        procs["w3"].kill()
        procs["w3"].wait(timeout=10)
        after = wait_until(
            lambda: (s := query_json(bus_session, keys.learner_status, 1.0))
            and "w3" not in _alive(s) and s,
            30, interval_s=0.3, what="w3 leaving status",
        )  # fmt: skip
        assert len(_alive(after)) == 6
        wait_until(
            lambda: _status(bus_session, keys).get("version", -1) >= after["version"] + 5,
            90, interval_s=0.3, what="learning to go on without w3",
        )  # fmt: skip
        assert procs["body"].poll() is None

        # a window joins again at any time (same id: its packets must not look like repeats)
        applied_before = _record(_status(bus_session, keys), "w3")
        procs["w3"] = _window(3, bus_env)
        wait_until(
            lambda: "w3" in _alive(_status(bus_session, keys)),
            60, interval_s=0.3, what="the new w3 in status",
        )  # fmt: skip
        final = wait_until(
            lambda: (s := _status(bus_session, keys))
            and _record(s, "w3")["applied"] > applied_before["applied"] and s,
            60, interval_s=0.3, what="the new w3's gradients applied",
        )  # fmt: skip
        assert _record(final, "w3")["rejected"] == applied_before["rejected"]
        assert first["version"] < final["version"]
    finally:
        outputs = {name: stop(proc) for name, proc in procs.items()}
    counters = [line for line in outputs["body"].splitlines() if line.startswith('{"steps"')]
    body = json.loads(counters[-1])  # what the body printed when it stopped
    assert body["steps"] > 89
    assert body["missed"].get("3", 0) > 0, body  # the dead window was counted
    for name, proc in procs.items():
        assert proc.returncode in (0, -signal.SIGKILL), (name, outputs[name][-2000:])
