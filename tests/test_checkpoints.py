"""Checkpoints are atomic, weights-only loadable, found newest-first and pruned."""

from __future__ import annotations

import pickle
from pathlib import Path

import numpy as np
import pytest
import torch

from seasnake.common.checkpoints import (
    CheckpointError,
    checkpoint_name,
    latest_checkpoint,
    list_checkpoints,
    load_checkpoint,
    load_policy,
    prune_checkpoints,
    save_checkpoint,
)
from seasnake.common.model import ActorCritic, window_policy_spec


def _trained() -> tuple[ActorCritic, torch.optim.Adam]:
    torch.manual_seed(3)
    model = ActorCritic(window_policy_spec())
    optimizer = torch.optim.Adam(model.parameters(), lr=1e-4)
    dist, value = model(torch.randn(16, 7))
    (-dist.entropy().mean() + value.pow(2).mean()).backward()
    optimizer.step()
    return model, optimizer


def test_round_trip_is_weights_only_and_exact(tmp_path: Path) -> None:
    model, optimizer = _trained()
    path = save_checkpoint(
        tmp_path / checkpoint_name(7),
        model=model,
        optimizer=optimizer,
        version=7,
        counters={"applied": 7, "rejected": {"stale": 2}, "seen_sequences": {"a": [3, [5]]}},
    )
    raw = torch.load(path, weights_only=True)  # the contract: plain values only
    assert raw["version"] == 7 and raw["model_spec"]["obs_dim"] == 7
    payload = load_checkpoint(path)
    assert payload["counters"]["rejected"] == {"stale": 2}
    restored = load_policy(path)
    assert np.array_equal(restored.flat_params(), model.flat_params())
    fresh = torch.optim.Adam(ActorCritic(window_policy_spec()).parameters(), lr=1e-4)
    fresh.load_state_dict(payload["optimizer_state"])
    assert torch.equal(
        fresh.state_dict()["state"][0]["exp_avg"],
        optimizer.state[next(iter(model.parameters()))]["exp_avg"],
    )
    assert [p.name for p in tmp_path.iterdir()] == [path.name]  # no temporary file left


def test_latest_prune_and_directory_policy(tmp_path: Path) -> None:
    model, optimizer = _trained()
    for version in (3, 12, 100, 40):
        save_checkpoint(
            tmp_path / checkpoint_name(version), model=model, optimizer=optimizer, version=version
        )
    (tmp_path / "notes.txt").write_text("not a checkpoint")
    assert latest_checkpoint(tmp_path) == tmp_path / checkpoint_name(100)
    assert prune_checkpoints(tmp_path, keep=2) == [
        tmp_path / checkpoint_name(3),
        tmp_path / checkpoint_name(12),
    ]
    assert [load_checkpoint(p)["version"] for p in list_checkpoints(tmp_path)] == [40, 100]
    assert np.array_equal(load_policy(tmp_path).flat_params(), model.flat_params())
    assert latest_checkpoint(tmp_path / "missing") is None


@pytest.mark.parametrize(
    ("content", "message"),
    [
        (b"", "not a loadable checkpoint"),
        (b"garbage bytes", "not a loadable checkpoint"),
        (b"\x80\x02.", "not a loadable checkpoint"),  # a pickle stream that ends at once
        (
            pickle.dumps({"format": "seasnake-learner-checkpoint", "obj": object}, protocol=2),
            "loadable",
        ),
    ],
    ids=["empty", "garbage", "empty-pickle", "pickled-object"],
)
def test_bad_files_raise_a_clear_error(tmp_path: Path, content: bytes, message: str) -> None:
    path = tmp_path / checkpoint_name(1)
    path.write_bytes(content)
    with pytest.raises(CheckpointError, match=message) as info:
        load_checkpoint(path)
    assert str(path) in str(info.value)


def test_foreign_torch_file_and_empty_directory(tmp_path: Path) -> None:
    torch.save({"weights": torch.zeros(3)}, tmp_path / "other.pt")
    with pytest.raises(CheckpointError, match="not a seasnake learner checkpoint"):
        load_checkpoint(tmp_path / "other.pt")
    with pytest.raises(CheckpointError, match="no learner-"):
        load_policy(tmp_path)
    with pytest.raises(CheckpointError, match="no such checkpoint"):
        load_checkpoint(tmp_path / "absent.pt")
