"""The ``qlearning`` actor and ``seasnake experiment qlearning`` on a real router, replay server
and actor processes."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import processes
from replay_helpers import client, running_server, wait_status

from seasnake.services.actors.qlearning.trial import TrialRecord, load_record
from seasnake.services.experiments.qlearning import (
    QLearningExperiment,
    analyse,
    run_experiment,
)


def test_actor_learns_on_board_and_streams_every_transition_to_replay(
    bus_env: dict, bus_session, namespace: str, tmp_path: Path
) -> None:
    with running_server(bus_env, tmp_path / "replay"):
        replay = client(bus_session, namespace)
        wait_status(replay, lambda s: True, "the replay status")
        proc = processes.start(
            ["-m", "seasnake.services.actors", "qlearning", "--out", str(tmp_path / "trials"),
             "--trial", "tabular:0:300", "--trial", "ifdd:1:200:2", "--checkpoint-every", "100"],
            env=bus_env,
        )  # fmt: skip
        out, _ = proc.communicate(timeout=240)
        assert proc.returncode == 0, out
        counters = json.loads(out.decode().strip().splitlines()[-1])
        assert counters["trials"] == {"tabular-3j-seed0": 300, "ifdd-2j-seed1": 200}
        assert counters["sent_transitions"] == 500 and counters["dropped_batches"] == 0
        status = wait_status(
            replay, lambda s: s["transitions_stored"] == 500, "500 transitions stored", 120
        )
        assert status["duplicates"] == 0 and not status["rejected"]
    tabular = load_record(tmp_path / "trials" / "tabular-3j-seed0.npz")
    assert tabular.completed == 300 and tabular.n_joints == 3


def test_a_bad_trial_spec_is_a_clear_error(bus_env: dict, tmp_path: Path) -> None:
    result = subprocess.run(
        [sys.executable, "-m", "seasnake.services.actors", "qlearning", "--out", str(tmp_path),
         "--trial", "sarsa:0"],
        env=bus_env, capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert result.returncode == 2
    assert "POLICY:SEED" in result.stderr


def test_experiment_runs_its_trials_as_actors_and_writes_tables_and_figure(
    tmp_path: Path,
) -> None:
    config = QLearningExperiment(
        trials_per_policy=2, budgets=(100, 200), two_joint_iterations=100, checkpoint_every=50
    )
    results = run_experiment(config, tmp_path)
    assert set(results["three_joint"]) == {"100", "200"}
    row = results["three_joint"]["200"]
    for key in ("p_tabular_vs_random", "p_ifdd_vs_random", "p_ifdd_vs_tabular"):
        assert 0.0 <= row[key] <= 1.0
    assert len(row["distance_per_iteration"]["ifdd"]) == 2
    assert results["two_vs_three_joint"]["iterations"] == 100
    assert results["compute_time_3j"]["ifdd"]["iterations"] == 400
    assert (tmp_path / "qlearning.png").stat().st_size > 10_000
    assert json.loads((tmp_path / "results.json").read_text())["stopped_early"] is False


def fake(policy: str, seed: int, mean: float) -> TrialRecord:
    rewards = np.random.default_rng(seed).normal(mean, 0.01, 1000).astype(np.float32)
    return TrialRecord(policy, 3, seed, 1000, rewards, np.zeros(1000, np.float32), completed=1000)


def test_the_one_tailed_tests_point_the_right_way() -> None:
    records = [fake("random", s, 0.0) for s in range(6)]
    records += [fake("tabular", 10 + s, 0.002) for s in range(6)]
    records += [fake("ifdd", 20 + s, -0.002) for s in range(6)]
    row = analyse(records, QLearningExperiment(budgets=(1000,)))["three_joint"]["1000"]
    assert row["p_tabular_vs_random"] < 0.01  # tabular clearly further than random
    assert row["p_ifdd_vs_random"] > 0.99  # iFDD clearly behind: the one-tailed p is near 1
    assert row["p_ifdd_vs_tabular"] > 0.99
