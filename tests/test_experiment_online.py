"""`seasnake experiment online` in miniature: a finished paper run made of real parts (the shipped
hardware database, a simulated trial, a learner checkpoint at version 37 scored on one array of
set A), then online learning from that checkpoint through real `seasnake up` processes (router,
learner, replay, body, 6 window workers, recorder), and the scores on set A."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest
from paper_run import EVAL_TRIALS, OFFLINE_VERSION, finished_paper_run
from processes import REPO, session_killed_after, sigterm_expect_130, wait_until

from seasnake.common.evaluation import evaluation_seeds
from seasnake.common.trial_db import trial_infos
from seasnake.services.experiments.online import RECORDER_SEED, STAGES, run_online


@pytest.mark.timeout(900)  # real processes on a busy 2-core machine
def test_online_learning_starts_from_the_offline_policy_learns_and_grows_the_database(
    tmp_path: Path,
) -> None:
    run = finished_paper_run(tmp_path / "paper")
    out = tmp_path / "online"
    lines: list[str] = []
    document = run_online(
        run, out, budget_s=20.0, checkpoint_every=20, recorder_seconds=1.0, status_every_s=2.0,
        echo=lines.append,
    )  # fmt: skip

    # the session ran the paper's online structure
    assert document["session"]["services"] == [
        "learner", "replay", "body", *(f"window-{w}" for w in range(6)), "recorder",
    ]  # fmt: skip
    assert document["session"]["recorder_seed"] == RECORDER_SEED == 2**31

    # it started from the offline checkpoint: the learner resumed the copied file, its first
    # version is the offline one plus the updates it had applied by then
    start = document["start"]
    assert start["version"] == OFFLINE_VERSION and start["same_file"]
    check = start["check"]
    assert check["resumed_from_offline"], check
    assert check["first_version"] - check["online_updates_at_first_look"] == OFFLINE_VERSION
    assert check["weights"]["equal"] in (True, None), check["weights"]
    if check["online_updates_at_first_look"] == 0:
        assert check["weights"]["equal"] is True  # served weights are the checkpoint's
    assert document["started_from_offline"] is True

    # the learner's version advanced through the window workers' gradients
    training = document["training"]
    assert training["stop_reason"] == "budget"
    assert training["version"] > OFFLINE_VERSION and training["online_updates"] > 0
    assert sorted(training["applied_by_worker"]) == [f"window-{w}" for w in range(6)]
    assert all(n > 0 for n in training["applied_by_worker"].values())
    assert training["gradients"]["rejected_total"] == 0
    assert training["train_s"] >= 20.0 and training["session_s"] > training["train_s"]

    # the recorder grew the trial database (hardware 16 + simulated 1 ingested)
    database = document["database"]
    ingested = len(trial_infos(run / "db" / "hardware.mcap")) + 1
    assert database["ingested_trials"] == ingested
    assert database["trials_added"] >= 1
    assert database["replay_trials_last"] > ingested
    recorded = _recorded_seeds(out)  # what replay stored from the recorder, by arena seed
    assert len(recorded) >= database["trials_added"]
    assert recorded == list(range(RECORDER_SEED, RECORDER_SEED + len(recorded)))
    heldout = evaluation_seeds(0, 15) + evaluation_seeds(20261215, 15) + evaluation_seeds(7, 3)
    assert not set(recorded) & set(heldout)  # never one of the evaluation arrays

    # scored on set A's array, beside the offline policy and the compliant controller
    for name in ("online", "offline", "compliant"):
        assert len(document[name]["trials"]) == EVAL_TRIALS
        assert all(math.isfinite(v) for v in document[name]["trials"]), name
    assert document["online"]["version"] >= training["version"]  # the checkpoint at the stop
    assert Path(document["online"]["checkpoint"]) == Path(training["final_checkpoint"])
    if document["midway"] is not None:
        assert OFFLINE_VERSION < document["midway"]["version"] < training["version"]
    vs_offline = document["verdict"]["vs_offline"]
    assert vs_offline["gain"] == pytest.approx(
        1 - document["online"]["mean"] / document["offline"]["mean"]
    )
    assert isinstance(document["verdict"]["vs_compliant"]["target"], bool)
    assert document["eval_s"] > 0
    assert (out / "online.png").read_bytes()[:4] == b"\x89PNG"
    rows = json.loads((out / "training.json").read_text())["rows"]
    assert all("replay_trials" in row for row in rows)
    assert json.loads((out / "online.json").read_text())["started_from_offline"] is True

    # resumable: a rerun skips every stage and leaves the numbers as they were
    lines.clear()
    again = run_online(run, out, budget_s=20.0, echo=lines.append)
    assert sum("skipped" in line for line in lines) == len(STAGES)
    assert again == document


def _recorded_seeds(out: Path) -> list[int]:
    """Arena seeds of the recorder's trials in replay's trial files, sorted."""
    files = sorted((out / "training" / "replay" / "trials").glob("*.mcap"))
    infos = [info for path in files for info in trial_infos(path)]
    return sorted(i["seed"] for i in infos if (i.get("seed") or 0) >= RECORDER_SEED)


def _rows_trials(out: Path) -> int:
    """The most trials replay reported in the session's status rows so far."""
    path = out / "training" / "status.jsonl"
    most = 0
    for line in path.read_text().splitlines() if path.is_file() else []:
        try:
            most = max(most, json.loads(line).get("replay_trials") or 0)
        except ValueError:
            continue  # the line being written
    return most


def _online_versions(out: Path) -> list[int]:
    folder = out / "training" / "checkpoints"
    versions = [int(p.stem.rsplit("-", 1)[-1]) for p in folder.glob("learner-*.pt")]
    return [v for v in versions if v > OFFLINE_VERSION]


@pytest.mark.timeout(900)
def test_sigterm_during_the_session_exits_130_after_cleanup_and_a_rerun_resumes(
    tmp_path: Path,
) -> None:
    """SIGTERM takes the Ctrl-C path: the session is stopped (the learner's checkpoint kept),
    no process is left, the command exits 130; the next run resumes the training stage from
    the newest online checkpoint and still knows the session started from the offline one."""
    run = finished_paper_run(tmp_path / "paper")
    out = tmp_path / "online"
    log = tmp_path / "online.log"
    with log.open("w") as sink:
        command = subprocess.Popen(
            [sys.executable, "-m", "seasnake.cli.app", "experiment", "online", "--run", str(run),
             "--out", str(out), "--budget", "15", "--checkpoint-every", "20",
             "--recorder-seconds", "1"],
            cwd=REPO, stdout=sink, stderr=subprocess.STDOUT, start_new_session=True,
        )  # fmt: skip
    with session_killed_after(command):
        wait_until(lambda: _online_versions(out), 300, 0.2, "an online checkpoint")
        ingested = len(trial_infos(run / "db" / "hardware.mcap")) + 1
        wait_until(lambda: _rows_trials(out) > ingested, 300, 0.2, "a recorded trial in status")
        sigterm_expect_130(command, log, timeout=300)
    stages = json.loads((out / "stages.json").read_text())
    assert list(stages) == ["start"] and not (out / "training.json").exists()
    stopped_at = max(_online_versions(out))

    document = run_online(run, out, budget_s=15.0, checkpoint_every=20, recorder_seconds=1.0,
                          status_every_s=2.0, echo=lambda line: None)  # fmt: skip
    assert document["started_from_offline"] is True  # the first session's check, kept
    assert document["online"]["version"] > stopped_at  # resumed, then trained further
    assert document["training"]["train_s"] >= 15.0
    assert document["database"]["trials_added"] >= 1
    (recorder,) = (w for w in _plan(out)["services"] if w["name"] == "recorder")
    assert int(recorder["options"]["--seed"][0]) > RECORDER_SEED  # continued, not repeated
    recorded = _recorded_seeds(out)
    assert recorded == list(range(RECORDER_SEED, RECORDER_SEED + len(recorded)))


def _plan(out: Path) -> dict:
    """The plan the (last) training session ran."""
    return json.loads((out / "training.json").read_text())["plan"]


def test_cli_offers_run_out_budget_and_workers() -> None:
    result = subprocess.run(
        [sys.executable, "-m", "seasnake.cli.app", "experiment", "online", "--help"],
        cwd=REPO, capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    for option in ("--run", "--out", "--budget", "--workers"):
        assert option in result.stdout


def test_a_folder_without_a_finished_paper_run_is_refused(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match="experiment paper"):
        run_online(tmp_path, tmp_path / "online")
