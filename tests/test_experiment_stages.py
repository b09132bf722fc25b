"""Resumable stages: an output folder is only ever resumed from the source it was made from."""

from __future__ import annotations

from pathlib import Path

import pytest

from seasnake.services.experiments.stages import StageRunner, bind_source, sha256_of, write_json


def test_an_output_folder_is_resumed_only_from_its_own_source(tmp_path: Path) -> None:
    out = tmp_path / "ablations"
    source = {"run": "/runs/a", "sim_db_sha256": "00ff", "episodes_per_worker": 10_000}
    bind_source(out, source)
    bind_source(out, dict(source))  # the same run again: resumed
    with pytest.raises(ValueError, match="another source"):
        bind_source(out, {**source, "sim_db_sha256": "11ee"})  # another database
    with pytest.raises(ValueError, match="another source"):
        bind_source(out, {**source, "episodes_per_worker": 5_000})  # another length


def test_a_folder_made_before_the_record_is_refused(tmp_path: Path) -> None:
    """The session-4 leftover this guards against: a variant's training folder, no record."""
    out = tmp_path / "ablations"
    (out / "both" / "training").mkdir(parents=True)
    with pytest.raises(ValueError, match="records no source"):
        bind_source(out, {"run": "/runs/a"})
    assert not (out / "source.json").exists()


def test_stages_run_once_and_hashes_are_of_the_content(tmp_path: Path) -> None:
    calls = []
    runner = StageRunner(tmp_path)
    for _ in range(2):
        runner.run(
            "one",
            tmp_path / "one.json",
            lambda: (calls.append(1), write_json(tmp_path / "one.json", {"x": 1})),
        )
    assert calls == [1]
    (tmp_path / "a").write_bytes(b"abc")
    (tmp_path / "b").write_bytes(b"abc")
    assert sha256_of(tmp_path / "a") == sha256_of(tmp_path / "b")
    assert sha256_of(tmp_path / "a") == (
        "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"
    )
