"""The fault suite, window session: kill -9 of one window worker and of the body (the simulated
snake that steps all six windows), each restarted at once by the test (the launcher's job in
``seasnake up``). The session recovers: the restarted process's gradients are applied, the
others never stopped. Figures as ``FAULT {...}`` lines (see ``test_faults.py``)."""

from __future__ import annotations

import os
import signal
import time
from pathlib import Path

import pytest
from processes import start, stop, wait_until
from test_faults import report

from seasnake.common.bus import query_json
from seasnake.common.keys import Keys

WINDOWS = 6


def _window(index: int, env: dict[str, str]):
    return start(
        ["-m", "seasnake.services.actors", "window", "--window", str(index), "--actor-id",
         f"w{index}"],
        env=env,
    )  # fmt: skip


def _body(env: dict[str, str]):
    return start(
        ["-m", "seasnake.services.actors", "body", "--actor-id", "body", "--seed", "3",
         "--deadline", "0.2"],
        env=env,
    )  # fmt: skip


def _actors(status: dict | None) -> dict[str, dict]:
    return {a["id"]: a for a in (status or {}).get("actors", [])}


@pytest.mark.timeout(900)  # a loaded machine: slower, never a different outcome
def test_kill_9_of_a_window_worker_and_of_the_body(
    tmp_path: Path, bus_env: dict[str, str], bus_session, namespace: str
) -> None:
    keys = Keys(namespace)

    def status() -> dict | None:
        return query_json(bus_session, keys.learner_status, 1.0)

    def applied(actor: str) -> int:
        return _actors(status()).get(actor, {}).get("applied", 0)

    procs = {
        "learner": start(
            ["-m", "seasnake.services.learner", "--checkpoint-dir", str(tmp_path / "ck")],
            env=bus_env,
        ),
        "replay": start(
            ["-m", "seasnake.services.replay", "--data-dir", str(tmp_path / "rp")], env=bus_env
        ),
    }
    try:
        wait_until(status, 120, what="the learner")
        wait_until(lambda: query_json(bus_session, keys.replay_status, 1.0), 120, what="replay")
        procs["body"] = _body(bus_env)
        for j in range(WINDOWS):
            procs[f"w{j}"] = _window(j, bus_env)
        wait_until(
            lambda: all(applied(f"w{j}") > 0 for j in range(WINDOWS)),
            240, interval_s=0.3, what="every window's gradients applied",
        )  # fmt: skip

        # --- kill -9 of window 2, restarted at once
        before = applied("w2")
        os.killpg(procs["w2"].pid, signal.SIGKILL)
        killed = time.monotonic()
        stop(procs["w2"])
        others = {j: applied(f"w{j}") for j in range(WINDOWS) if j != 2}
        procs["w2"] = _window(2, bus_env)
        wait_until(
            lambda: applied("w2") > before, 240, interval_s=0.2, what="the new w2's gradients"
        )
        recovered = time.monotonic()
        moved = {j: applied(f"w{j}") - n for j, n in others.items()}
        report(
            "kill -9 window worker",
            recover_s=round(recovered - killed, 1),
            other_windows_applied_meanwhile=sum(moved.values()),
        )
        assert all(n > 0 for n in moved.values()), moved  # the others never stopped

        # --- kill -9 of the body, restarted at once
        version = status()["version"]
        counts = {j: applied(f"w{j}") for j in range(WINDOWS)}
        os.killpg(procs["body"].pid, signal.SIGKILL)
        killed = time.monotonic()
        stop(procs["body"])
        procs["body"] = _body(bus_env)
        wait_until(
            lambda: all(applied(f"w{j}") > counts[j] for j in range(WINDOWS)),
            240, interval_s=0.2, what="every window learning from the new body",
        )  # fmt: skip
        recovered = time.monotonic()
        after = status()
        report(
            "kill -9 body",
            recover_s=round(recovered - killed, 1),
            version_before=version,
            version_after=after["version"],
            windows_restarted=0,
        )
        for name, proc in procs.items():
            assert proc.poll() is None, (name, stop(proc, timeout=60)[-2000:])
    finally:
        outputs = {name: stop(proc, timeout=60) for name, proc in procs.items()}
    for name, proc in procs.items():
        assert proc.returncode in (0, -signal.SIGTERM), (name, outputs[name][-2000:])
