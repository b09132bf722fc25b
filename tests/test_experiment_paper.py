"""`seasnake experiment paper` in miniature: every stage with tiny trial counts and budgets, the
training through real `seasnake up` processes (router, learner, replay, 6 offline workers)."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from processes import REPO, session_killed_after, session_processes, sigterm_expect_130, wait_until

from seasnake.common.evaluation import evaluate
from seasnake.common.trial_db import read_trials
from seasnake.services.experiments.ablations import run_ablations
from seasnake.services.experiments.paper import run_paper
from seasnake.services.experiments.settings import PaperSettings

STAGES = ["hardware", "sim-db", "calibration", "training", "curves", "evaluation"]


def tiny(out: Path) -> PaperSettings:
    return PaperSettings(
        out=out, workers=1, sim_trials=2, sim_seconds=4.0, budget_s=12.0, checkpoint_every=200,
        max_validation_points=2, validation_trials=1, validation_seconds=4.0, eval_trials=2,
        eval_seconds=4.0,
    )  # fmt: skip


@pytest.mark.timeout(1200)  # six stages of real processes on a busy 2-core machine
def test_every_stage_writes_its_numbers_and_figures_and_a_rerun_skips_them(
    tmp_path: Path,
) -> None:
    out = tmp_path / "paper"
    lines: list[str] = []
    results = run_paper(tiny(out), echo=lines.append)

    for name in ("results", "hardware", "calibration", "training", "curves", "evaluation"):
        assert (out / f"{name}.json").is_file(), name
    for figure in ("fig4-hardware", "calibration", "curves", "fig4-set-a", "fig4-set-b"):
        assert (out / f"{figure}.png").read_bytes()[:4] == b"\x89PNG", figure
    assert list(results["stages"]) == STAGES
    assert all(results["stages"][s]["seconds"] > 0 for s in STAGES)

    # (d) the robot logs: 8 compliant and 8 learned trials of the shipped database, scored
    hardware = results["hardware"]
    assert len(hardware["compliant"]["trials"]) == 8 and len(hardware["learned"]["trials"]) == 8
    assert 2.0 < hardware["compliant"]["mean"] < 6.0

    # (a) the paper's randomization: 6 numbers per trial
    sim = list(read_trials(out / "db" / "sim.mcap"))
    assert [t.name for t in sim] == ["sim-1-0000", "sim-1-0001"]
    for trial in sim:
        for name in ("M", "B", "K"):
            values = np.array(getattr(trial.params, name))
            assert np.unique(values[:6]).size == 1 and np.unique(values[6:]).size == 1

    # (b) every window's worker trained through the service and left checkpoints
    training = results["training"]
    assert training["updates"] > 0 and training["checkpoints"] >= 1
    assert len(training["episodes_by_worker"]) == 6
    assert all(n > 0 for n in training["episodes_by_worker"].values())
    curves = json.loads((out / "curves.json").read_text())
    assert curves["scalars"]["loss/entropy"], "TensorBoard scalars read back"
    versions = [p["version"] for p in results["validation"]["points"]]
    assert versions == sorted(versions) and len(versions) >= 1
    assert list((out / "training" / "tensorboard" / "validation").iterdir())

    # (c) identical starts: the compliant scores are those of a plain evaluation on the seeds
    evaluation = results["evaluation"]
    set_a = evaluation["sets"]["set_a"]
    again = evaluate("compliant", trials=2, seed=0, seconds=4.0)
    assert set_a["compliant"]["trials"] == again.trials
    assert set_a["arena_seeds"] == again.arena_seeds
    assert evaluation["sets"]["set_b"]["arena_seeds"] != set_a["arena_seeds"]
    for entry in evaluation["sets"].values():
        assert all(math.isfinite(v) for v in entry["learned"]["trials"])
        assert isinstance(entry["verdict"]["target"], bool)

    # resumable: a second run skips every stage and leaves the numbers as they were
    lines.clear()
    again_results = run_paper(tiny(out), echo=lines.append)
    assert sum("skipped" in line for line in lines) == len(STAGES)
    assert again_results["evaluation"] == evaluation
    assert all(again_results["stages"][s]["runs"] == 1 for s in STAGES)

    # the ablations on this run: the paper's loss on both databases, scored on set A
    abl = tmp_path / "ablations"
    document = run_ablations(out, abl, variants=["both-paper-loss"], episodes_per_worker=30,
                             budget_s=12.0, echo=lines.append)  # fmt: skip
    variant = document["variants"]["both-paper-loss"]
    assert variant["databases"] == ["hardware", "sim"] and variant["updates"] > 0
    assert variant["stop_reason"] in ("episodes", "budget")
    assert len(variant["learned"]["trials"]) == 2  # set A's arrays
    assert document["compliant"]["trials"] == set_a["compliant"]["trials"]
    workers = [
        json.loads(p.read_text())
        for p in (abl / "both-paper-loss" / "training").rglob("settings/offline*.json")
    ]
    assert len(workers) == 6, "every window worker wrote its effective settings"
    assert {_find(w["settings"], "offline_policy_loss") for w in workers} == {"a3c"}
    assert (abl / "ablations.png").read_bytes()[:4] == b"\x89PNG"
    with pytest.raises(ValueError, match="unknown variant"):
        run_ablations(out, abl, variants=["nonsense"])


def _find(tree: object, key: str) -> object:
    """The first value of ``key`` anywhere in a nested JSON document."""
    if isinstance(tree, dict):
        if key in tree:
            return tree[key]
        for value in tree.values():
            if (found := _find(value, key)) is not None:
                return found
    return None


def test_cli_offers_quick_and_budget() -> None:
    result = subprocess.run(
        [sys.executable, "-m", "seasnake.cli.app", "experiment", "paper", "--help"],
        cwd=REPO, capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    for option in ("--out", "--quick", "--budget", "--sim-max-s"):
        assert option in result.stdout


@pytest.mark.timeout(600)
def test_sigterm_during_the_simulation_pool_stops_the_command_and_its_workers(
    tmp_path: Path,
) -> None:
    """SIGTERM takes the Ctrl-C path (exit 130 after cleanup): the pool's workers are stopped
    with the command, instead of the command dying at once (-15) and leaving them running."""
    out = tmp_path / "paper"
    log = tmp_path / "paper.log"
    with log.open("w") as sink:
        command = subprocess.Popen(
            [sys.executable, "-m", "seasnake.cli.app", "experiment", "paper", "--quick",
             "--workers", "2", "--out", str(out)],
            cwd=REPO, stdout=sink, stderr=subprocess.STDOUT, start_new_session=True,
        )  # fmt: skip
    with session_killed_after(command):
        wait_until(lambda: "to make" in log.read_text(), 300, 0.2, "the sim-db stage's pool")
        wait_until(lambda: len(session_processes(command.pid)) >= 4, 120, 0.2, "the workers")
        sigterm_expect_130(command, log, timeout=120)
    stages = json.loads((out / "stages.json").read_text())
    assert "hardware" in stages and "sim-db" not in stages  # finished stages kept, none faked
    assert not (out / "db" / "sim.json").exists()
