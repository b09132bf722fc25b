"""One online trial: prefixes, determinism, records on disk, the lockstep runner."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from seasnake.services.actors.qlearning.trial import (
    OnlineTrial,
    load_record,
    run_in_lockstep,
    run_trial,
    save_record,
)


def test_a_shorter_trial_is_the_prefix_of_a_longer_one_with_the_same_seed() -> None:
    short = run_trial("ifdd", 120, seed=4)
    long = run_trial("ifdd", 200, seed=4)
    assert np.array_equal(short.rewards, long.rewards[:120])
    assert short.distance_per_iteration(120) == long.distance_per_iteration(120)
    other = run_trial("ifdd", 120, seed=5)
    assert not np.array_equal(other.rewards, short.rewards)


def test_record_counts_compute_and_features() -> None:
    record = run_trial("ifdd", 300, seed=0, n_joints=2, feature_every=100)
    assert record.completed == 300
    assert np.all(record.compute_s >= 0) and record.compute_s.sum() > 0
    assert [it for it, _ in record.feature_counts] == [100, 200, 300]
    assert record.feature_counts[0][1] >= 44  # 2 x 7 + 3 x 10 initial features
    with pytest.raises(ValueError, match="ran 300"):
        record.distance_per_iteration(301)


def test_records_round_trip_through_npz_without_pickle(tmp_path: Path) -> None:
    record = run_trial("tabular", 150, seed=2, feature_every=50)
    path = save_record(record, tmp_path)
    assert path.name == "tabular-3j-seed2.npz"
    back = load_record(path)
    assert np.array_equal(back.rewards, record.rewards)
    assert back.feature_counts == record.feature_counts
    assert (back.policy, back.n_joints, back.seed, back.completed) == ("tabular", 3, 2, 150)


def test_lockstep_keeps_trials_level_and_stops_between_rounds() -> None:
    trials = [OnlineTrial("random", 1000, 0), OnlineTrial("tabular", 40, 1, n_joints=2)]
    rounds = iter(range(10**6))
    seen = []
    run_in_lockstep(
        trials,
        should_stop=lambda: next(rounds) >= 60,
        checkpoint_every=20,
        on_checkpoint=lambda ts: seen.append([t.record.completed for t in ts]),
    )
    for t in trials:
        t.close()
    assert seen == [[20, 20], [40, 40], [60, 40], [60, 40]]  # the short trial finished at 40
