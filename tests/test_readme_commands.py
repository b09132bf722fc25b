"""README.md's "Using it" commands run as written on a fresh clone: the test reads the section's
first ``bash`` block and runs every line, from a directory that holds only what a clone after
``make setup`` has (``.venv`` and ``examples/``, linked), with no ``SEASNAKE_*`` variables set.

Only what trains or simulates is shortened (fewer and shorter simulated trials, a session that
stops early, its evaluation skipped with Ctrl-C as the session offers) and the session listens
on a free port instead of 7447; ``seasnake status`` and the joining actor run exactly as written
and find the session by themselves (``runs/latest-session.json``). After the session, the
learner's TensorBoard event files hold its scalars (``runs/<time>/tensorboard/learner``).
"""

from __future__ import annotations

import json
import math
import os
import re
import shlex
import signal
import subprocess
from pathlib import Path

import numpy as np
import pytest
from processes import REPO, free_port, wait_until

README = REPO / "README.md"
#: a command's short variant: option -> value replaced (or added)
SHORT = {
    ("trials", "generate"): {"--trials": "1", "--workers": "1", "--seconds": "1"},
    ("eval",): {"--trials": "1", "--seconds": "4"},
}


def using_it_commands() -> list[list[str]]:
    """The argv of each line of the "Using it" section's first bash block (comments dropped)."""
    text = README.read_text()
    section = text[text.index("\n## Using it") :]
    section = section[: section.index("\n## ", 4)]
    block = re.search(r"```bash\n(.*?)```", section, re.S)
    assert block, "README's Using it section has no bash block"
    return [shlex.split(line, comments=True) for line in block.group(1).splitlines() if line]


def shortened(argv: list[str]) -> list[str]:
    for prefix, options in SHORT.items():
        if tuple(argv[1 : 1 + len(prefix)]) == prefix:
            argv = list(argv)
            for option, value in options.items():
                if option in argv:
                    argv[argv.index(option) + 1] = value
                else:
                    argv += [option, value]
    return argv


class Clone:
    """A directory laid out as a fresh clone after ``make setup``, and commands run in it."""

    def __init__(self, root: Path) -> None:
        self.root = root
        root.mkdir(parents=True, exist_ok=True)
        (root / ".venv").symlink_to(REPO / ".venv", target_is_directory=True)
        (root / "examples").symlink_to(REPO / "examples", target_is_directory=True)
        self.env = {k: v for k, v in os.environ.items() if not k.startswith("SEASNAKE_")}
        self.env["PYTHONUNBUFFERED"] = "1"

    def run(self, argv: list[str], timeout: float = 240) -> subprocess.CompletedProcess[str]:
        return subprocess.run(
            argv, cwd=self.root, env=self.env, capture_output=True, text=True, timeout=timeout
        )

    def start(self, argv: list[str], log: Path) -> subprocess.Popen:
        with log.open("w") as out:
            return subprocess.Popen(
                argv, cwd=self.root, env=self.env, stdout=out, stderr=subprocess.STDOUT,
                start_new_session=True,
            )  # fmt: skip


def _ok(result: subprocess.CompletedProcess[str]) -> subprocess.CompletedProcess[str]:
    assert result.returncode == 0, f"{result.args}\n{result.stdout}\n{result.stderr}"
    return result


def _guest(status: dict | None) -> dict | None:
    learner = (status or {}).get("learner") or {}
    return next((a for a in learner.get("actors") or [] if a.get("id") == "guest-1"), None)


def _scalars(directory: Path) -> dict[str, list[tuple[int, float]]]:
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    accumulator = EventAccumulator(str(directory), size_guidance={"scalars": 0})
    accumulator.Reload()
    return {
        tag: [(e.step, e.value) for e in accumulator.Scalars(tag)]
        for tag in accumulator.Tags()["scalars"]
    }


def _stop(proc: subprocess.Popen, timeout: float = 30) -> int:
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGTERM)
    try:
        return proc.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        return proc.wait(timeout=10)


@pytest.mark.timeout(600)
def test_every_using_it_command_runs_as_written(tmp_path: Path, default_sim_database) -> None:
    commands = using_it_commands()
    assert [c[0] for c in commands] == [".venv/bin/seasnake"] * len(commands)
    names = [" ".join(c[1:3]) for c in commands]
    assert names[:6] == [
        "trials import", "trials info", "trials score", "trials episode", "trials generate",
        "eval --policy",
    ]  # fmt: skip
    assert names[6:] == ["up", "status", "actor env", "replay sample", "eval --policy"]
    clone = Clone(tmp_path / "clone")

    # the offline commands, one after the other
    imported = _ok(clone.run(commands[0]))
    assert "wrote 3 trials" in imported.stderr and (clone.root / "hw.mcap").is_file()
    info = json.loads(_ok(clone.run(commands[1])).stdout)["trials"]
    assert sorted(t["name"] for t in info) == ["forward-50445", "reverse-50639", "reverse-50640"]
    assert all(t["verified"] for t in info if t["controller"] == "compliant")
    score = json.loads(_ok(clone.run(commands[2])).stdout)
    assert len(score["trials"]) == 3 and math.isfinite(score["mean"])
    episode = json.loads(_ok(clone.run(commands[3])).stdout)
    assert [len(episode[k]) for k in ("states", "actions", "rewards")] == [89, 89, 89]
    _ok(clone.run(shortened(commands[4])))
    assert (clone.root / "sim.mcap").is_file()
    compliant = json.loads(_ok(clone.run(shortened(commands[5]))).stdout)["controllers"]
    assert len(compliant["compliant"]["trials"]) == 1
    assert (clone.root / "fig4.png").read_bytes()[:4] == b"\x89PNG"

    # a session, then status and one more actor from "other shells", as written
    port = free_port()
    up_log = tmp_path / "up.log"
    up = clone.start([*commands[6], "--duration", "240", "--listen", f"tls/127.0.0.1:{port}"],
                     up_log)  # fmt: skip
    actor = None
    try:
        latest = clone.root / "runs" / "latest-session.json"
        record = wait_until(
            lambda: latest.is_file() and json.loads(latest.read_text()), 120, 0.5,
            what="runs/latest-session.json",
        )  # fmt: skip
        assert record["endpoint"] == f"tls/127.0.0.1:{port}" and record["secure"] is True
        run_dir = Path(record["run_dir"])
        assert (run_dir / "session.json").is_file()

        def status_answers() -> subprocess.CompletedProcess[str] | None:
            result = clone.run(commands[7], timeout=60)
            answered = result.returncode == 0 and "Learner" in result.stdout
            return result if answered and "Replay" in result.stdout else None

        status = wait_until(status_answers, 120, 1.0, what="`seasnake status` as written")
        assert "using the session of" in status.stderr and "no answer" not in status.stdout
        actor = clone.start(commands[8], tmp_path / "actor.log")
        status_json = [*commands[7], "--json"]

        def guest_pushed() -> dict | None:
            result = clone.run(status_json, timeout=60)
            found = _guest(json.loads(result.stdout)) if result.returncode == 0 else None
            return found if found and found.get("packets", 0) >= 1 else None

        guest = wait_until(guest_pushed, 180, 1.0, what="the joining actor's gradients")
        assert guest["alive"] is True
        assert _stop(actor) == 0, (tmp_path / "actor.log").read_text()
        actor_log = (tmp_path / "actor.log").read_text()
        assert "using the session of" in actor_log and "guest-1: connected" in actor_log

        # the session's replay serves what `trials episode` cut from the local database, once
        # it has ingested the databases (after it starts serving: the command waits for that,
        # and so does the test, on a loaded machine longer than the command's default)
        def replay_holds_trials() -> int:
            result = clone.run(status_json, timeout=60)
            replay = json.loads(result.stdout).get("replay") if result.returncode == 0 else None
            return (replay or {}).get("trials", 0)

        wait_until(replay_holds_trials, 300, 1.0, what="replay's ingested trials")
        served = json.loads(_ok(clone.run(commands[9])).stdout)
        assert served["actions"] == episode["actions"]
        # the shipped database was imported on another machine: its forces may differ from a
        # fresh import's in the last bit (numpy's summation order), never more
        for key in ("states", "rewards"):
            np.testing.assert_allclose(served[key], episode[key], rtol=1e-12, atol=1e-12)

        # Ctrl-C ends the session; a second Ctrl-C skips the evaluation (the session says so)
        os.killpg(up.pid, signal.SIGINT)
        wait_until(lambda: "evaluating the final checkpoint" in up_log.read_text(), 120, 0.5,
                   what="the session stopped")  # fmt: skip
        os.killpg(up.pid, signal.SIGINT)
        assert up.wait(timeout=60) == 130
    finally:
        for proc in (actor, up):
            if proc is not None:
                _stop(proc)
    output = up_log.read_text()
    assert "stopping (SIGINT)" in output and "evaluation skipped" in output, output
    assert "processes that failed" not in output, output
    assert re.search(r"stopped: .*learner=0", output) and "replay=0" in output, output
    assert not latest.exists()  # the session removed its record when it ended

    # the learner's TensorBoard scalars
    scalars = _scalars(run_dir / "tensorboard" / "learner")
    for tag in ("learner/received", "learner/updates_per_s", "train/env_steps", "loss/policy"):
        assert scalars.get(tag), (tag, sorted(scalars))
        assert all(math.isfinite(value) for _, value in scalars[tag])
    assert max(value for _, value in scalars["learner/received"]) >= 1
    steps = [step for step, _ in scalars["learner/received"]]
    assert steps == sorted(steps) and steps[-1] >= 1  # the step is the learner's version

    # the last command evaluates the session's checkpoints (runs/<time> is that run directory)
    evaluate = [
        a.replace("runs/<time>", str(run_dir.relative_to(clone.root))) for a in commands[10]
    ]
    controllers = json.loads(_ok(clone.run(shortened(evaluate))).stdout)["controllers"]
    learned, other = sorted(controllers, key=lambda name: name == "compliant")
    assert other == "compliant" and re.fullmatch(r"learned v\d+", learned), controllers
    assert all(len(c["trials"]) == 1 and math.isfinite(c["mean"]) for c in controllers.values())
