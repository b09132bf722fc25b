"""The simulated trial database: seeded compliant trials, generated in parallel, kept when
interrupted, in the hardware import's format."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from processes import REPO, start, stop, wait_until

from seasnake.common.shape_control import ShapeController
from seasnake.common.sim_trials import (
    TrialCancelled,
    generate_trials,
    parts_dir,
    randomized_params,
    run_compliant_trial,
)
from seasnake.common.trial_db import read_trials
from seasnake.common.window_mdp import cut_episode


def seasnake(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "seasnake.cli.app", *args],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=300,
    )


def digests(path: Path) -> dict[str, str]:
    return {t.name: t.content_digest() for t in read_trials(path)}


def test_trial_is_seeded_sim_data_in_the_database_format() -> None:
    trial = run_compliant_trial(5, seconds=0.6)
    again = run_compliant_trial(5, seconds=0.6)
    assert trial.content_digest() == again.content_digest()
    assert (trial.source, trial.controller, trial.seed, trial.steps) == ("sim", "compliant", 5, 31)
    for name in ("M", "B", "K"):
        values = np.array(getattr(trial.params, name))
        # The paper's 6 numbers: one amplitude and one frequency term per matrix, all windows.
        assert values.min() >= 0.5 and values.max() <= 5.0 and np.unique(values).size == 2
        assert np.unique(values[:6]).size == 1 and np.unique(values[6:]).size == 1
        spread = np.array(getattr(randomized_params(5, per_window=True), name))
        assert spread.min() >= 0.5 and spread.max() <= 5.0 and np.unique(spread).size == 12
    assert trial.params.tauD == randomized_params(5).tauD == (3.0,) * 6 + (0.0,) * 6
    # The stored controller state replays: same tau_ext in, same force and angles out.
    controller = ShapeController(trial.params)
    for k in range(trial.steps):
        np.testing.assert_array_equal(
            controller.window_states(trial.tau_ext[k]), trial.window_states[k]
        )
        np.testing.assert_array_equal(controller.step(trial.tau_ext[k]), trial.angles[k])
        np.testing.assert_array_equal(controller.x, trial.desired_shape[k])
    episode = cut_episode(trial, window=3, start=0, length=20)
    assert episode.states.shape == (20, 7) and np.isfinite(episode.rewards).all()
    other = run_compliant_trial(6, seconds=0.6, randomize_gains=False)
    assert other.params.M == (1.5,) * 6 + (2.0,) * 6


def test_a_cancelled_trial_stops_at_the_step_it_is_asked_to() -> None:
    """What lets a stopping recorder exit at once instead of finishing a 15-s trial."""
    asked = []

    def cancelled() -> bool:
        asked.append(True)
        return len(asked) > 5

    with pytest.raises(TrialCancelled, match="after 5 steps"):
        run_compliant_trial(3, seconds=10.0, cancelled=cancelled)
    assert len(asked) == 6  # checked before every step, and no step after the request
    never = run_compliant_trial(3, seconds=0.2, cancelled=lambda: False)
    assert never.steps == round(0.2 / never.params.dt)


def test_parallel_generation_equals_sequential(tmp_path: Path) -> None:
    generate_trials(3, 0.3, 2, seed=4, out=tmp_path / "two.mcap")
    generate_trials(3, 0.3, 1, seed=4, out=tmp_path / "one.mcap")
    assert digests(tmp_path / "two.mcap") == digests(tmp_path / "one.mcap")
    assert sorted(digests(tmp_path / "one.mcap")) == [f"sim-4-000{i}" for i in range(3)]
    assert not parts_dir(tmp_path / "two.mcap").exists()


def test_cli_generate_twice_identical_scored_and_progressing(tmp_path: Path) -> None:
    runs = []
    for name in ("a.mcap", "b.mcap"):
        out = tmp_path / name
        result = seasnake(
            "trials",
            "generate",
            "--trials",
            "4",
            "--seconds",
            "3.6",
            "--workers",
            "2",
            "--seed",
            "1",
            "--out",
            str(out),
        )
        assert result.returncode == 0, result.stderr
        assert "wrote 4 trials" in result.stderr
        progress = [line for line in result.stderr.splitlines() if line.startswith("simulating")]
        assert [line.split(",")[0] for line in progress] == [  # piped: one line per trial
            f"simulating: trial {i}/4" for i in range(1, 5)
        ]
        assert all(line.split(", ")[1].startswith("sim-1-000") for line in progress), progress
        runs.append(digests(out))
    assert runs[0] == runs[1] and len(runs[0]) == 4
    score = seasnake("trials", "score", str(tmp_path / "a.mcap"), "--json")
    assert score.returncode == 0, score.stderr
    scores = [t["cycles_per_m"] for t in json.loads(score.stdout)["trials"]]
    assert len(scores) == 4 and all(s is not None and 0 < s < 30 for s in scores)
    info = json.loads(seasnake("trials", "info", str(tmp_path / "a.mcap"), "--json").stdout)
    assert {t["source"] for t in info["trials"]} == {"sim"}
    advance = []
    for trial in read_trials(tmp_path / "a.mcap"):
        assert trial.steps == 183
        advance.append(np.linalg.norm(trial.position[-1, [0, 2]] - trial.position[0, [0, 2]]))
    assert min(advance) > 0.1  # forward progress in every trial (~1 gait cycle)


def _generation(out: Path) -> subprocess.Popen:
    return start(
        [
            "-m",
            "seasnake.cli.app",
            "trials",
            "generate",
            "--trials",
            "8",
            "--seconds",
            "1.5",
            "--workers",
            "1",
            "--seed",
            "2",
            "--out",
            str(out),
            "--quiet",
        ],
    )


def test_sigterm_keeps_the_finished_trials(tmp_path: Path) -> None:
    out = tmp_path / "db.mcap"
    proc = _generation(out)
    try:
        wait_until(lambda: len(list(parts_dir(out).glob("*.mcap"))) >= 2, 120, what="2 trials")
    finally:
        output = stop(proc, signal.SIGTERM)
    assert proc.returncode == 130, output
    kept = list(read_trials(out))
    assert 2 <= len(kept) < 8
    assert not parts_dir(out).exists()


def test_a_killed_run_leaves_readable_trials(tmp_path: Path) -> None:
    out = tmp_path / "db.mcap"
    proc = _generation(out)
    try:
        wait_until(lambda: len(list(parts_dir(out).glob("0*.mcap"))) >= 1, 120, what="a trial")
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        stop(proc)
    names = [t.name for part in sorted(parts_dir(out).glob("0*.mcap")) for t in read_trials(part)]
    assert names[0] == "sim-2-0000"


KILLED_DURING_SECOND_PART = """
import os, sys
import seasnake.common.sim_trials as sim_trials

real_write = sim_trials.write_trials
calls = []

def dying_write(target, trials):
    calls.append(target)
    if len(calls) == 1:
        return real_write(target, trials)
    with open(target, "wb") as half:  # the process dies halfway through the second part
        half.write(b"\\x89MCAP0\\r\\n partial")
    os._exit(9)

sim_trials.write_trials = dying_write
sim_trials.generate_trials(3, 0.1, 1, seed=2, out=sys.argv[1])
"""


def test_a_run_killed_while_writing_a_part_leaves_only_readable_parts(tmp_path: Path) -> None:
    """A part becomes visible under its name only once complete (written aside, then renamed),
    so a kill mid-write never leaves a truncated ``NNNNN.mcap`` among the kept trials."""
    out = tmp_path / "db.mcap"
    result = subprocess.run(
        [sys.executable, "-c", KILLED_DURING_SECOND_PART, str(out)],
        cwd=REPO, capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert result.returncode == 9, result.stderr
    parts = sorted(parts_dir(out).glob("*.mcap"))
    assert [p.name for p in parts] == ["00000.mcap"]
    assert [t.name for t in read_trials(parts[0])] == ["sim-2-0000"]
