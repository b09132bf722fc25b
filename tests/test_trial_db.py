"""The MCAP trial database: exact round trip, Foxglove-readable schemas, clear errors."""

from __future__ import annotations

import io
import json
from pathlib import Path

import jsonschema
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp
from mcap.reader import make_reader

from seasnake.common.shape_params import ShapeParams
from seasnake.common.trial_db import (
    STEP_SCHEMA,
    TRIAL_SCHEMA,
    Trial,
    TrialDBError,
    TrialWriter,
    merge_trials,
    read_trials,
    trial_infos,
    trials_to_bytes,
    write_trials,
)


def make_trial(name: str = "t0", n: int = 40, seed: int = 0, learned: bool = False) -> Trial:
    rng = np.random.default_rng(seed)
    params = ShapeParams().with_diagonals(K=[5.0] * 6 + [1.0] * 6)
    position = rng.normal(size=(n, 3))
    position[3:6] = np.nan
    position[n - 1, 1] = np.nan  # one missing coordinate makes the whole row missing
    return Trial(
        name=name,
        source="hardware" if learned else "sim",
        controller="learned" if learned else "compliant",
        params=params,
        tau_ext=rng.normal(size=(n, 16)),
        shape_force=rng.normal(size=(n, 12)),
        angles=rng.normal(size=(n, 16)),
        phase=np.arange(n) * 0.035,
        position=position,
        desired_shape=rng.normal(size=(n, 12)) * 1e-300,  # tiny values must survive too
        initial_shape=rng.normal(size=12),
        window_states=rng.normal(size=(n, 6, 7)),
        logged_actions=rng.integers(0, 9, size=(n, 6)) if learned else None,
        original_file=f"/data/{name}.snake",
        reproduction_error=None if learned else 1.5e-14,
        verified=not learned,
        seed=None if learned else seed,
        extra={"peg_density": 0.4},
    )


def assert_same(a: Trial, b: Trial) -> None:
    for name in ("name", "source", "controller", "params", "original_file", "seed", "extra"):
        assert getattr(a, name) == getattr(b, name), name
    assert a.reproduction_error == b.reproduction_error and a.verified == b.verified
    for name in (
        "tau_ext",
        "shape_force",
        "angles",
        "phase",
        "position",
        "desired_shape",
        "initial_shape",
        "window_states",
    ):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    if a.logged_actions is None:
        assert b.logged_actions is None
    else:
        np.testing.assert_array_equal(a.logged_actions, b.logged_actions)
        assert b.logged_actions.dtype == np.int64
    assert a.content_digest() == b.content_digest()


def test_round_trip_is_exact_through_path_bytes_and_stream(tmp_path: Path) -> None:
    trials = [make_trial("a", seed=1), make_trial("b", n=7, seed=2, learned=True)]
    path = tmp_path / "db.mcap"
    assert write_trials(path, trials) == 2
    assert not list(tmp_path.glob(".*tmp"))  # written atomically
    for source in (path, str(path), path.read_bytes(), io.BytesIO(path.read_bytes())):
        back = list(read_trials(source))
        assert len(back) == 2
        for a, b in zip(trials, back, strict=True):
            assert_same(a, b)
    assert trials_to_bytes(trials) == path.read_bytes()
    assert np.isnan(back[0].position[-1]).all()
    assert back[0].steps == 40


def test_infos_are_metadata_only() -> None:
    data = trials_to_bytes([make_trial("a"), make_trial("b", n=5, learned=True)])
    infos = trial_infos(data)
    assert [i["name"] for i in infos] == ["a", "b"]
    assert [i["steps"] for i in infos] == [40, 5]
    assert infos[0]["reproduction_error"] == 1.5e-14 and infos[1]["reproduction_error"] is None
    assert infos[1]["controller"] == "learned" and infos[0]["source"] == "sim"


def test_read_only_named_trials() -> None:
    data = trials_to_bytes([make_trial("a"), make_trial("b", n=5, seed=3), make_trial("c")])
    (only,) = read_trials(data, names=["b"])
    assert_same(only, make_trial("b", n=5, seed=3))
    assert list(read_trials(data, names=[])) == []


def test_digest_tells_trials_apart() -> None:
    assert make_trial(seed=1).content_digest() == make_trial(seed=1).content_digest()
    assert make_trial(seed=1).content_digest() != make_trial(seed=2).content_digest()


def test_every_channel_has_a_foxglove_schema_and_messages_validate() -> None:
    data = trials_to_bytes([make_trial("a", n=5), make_trial("b", n=3, learned=True)])
    reader = make_reader(io.BytesIO(data))
    assert reader.get_header().profile == "seasnake.trials"
    summary = reader.get_summary()
    assert {c.topic for c in summary.channels.values()} == {"/trial", "/step"}
    for channel in summary.channels.values():
        assert channel.message_encoding == "json"
        assert summary.schemas[channel.schema_id].encoding == "jsonschema"
    counts = {"/trial": 0, "/step": 0}
    for schema, channel, message in reader.iter_messages():
        body = json.loads(message.data)
        jsonschema.validate(body, json.loads(schema.data))
        counts[channel.topic] += 1
    assert counts == {"/trial": 2, "/step": 8}
    jsonschema.Draft202012Validator.check_schema(TRIAL_SCHEMA)
    jsonschema.Draft202012Validator.check_schema(STEP_SCHEMA)


@pytest.mark.parametrize(
    "mangle",
    [
        lambda b: b[: len(b) // 2],
        lambda b: b[:20],
        lambda b: b"",
        lambda b: b"garbage!" * 100,
        lambda b: b[:200] + bytes(len(b) - 200),
    ],
    ids=["half", "header-only", "empty", "garbage", "zeroed"],
)
def test_corrupt_databases_raise_trial_db_error(mangle) -> None:
    data = trials_to_bytes([make_trial("a", n=30)])
    with pytest.raises(TrialDBError, match="bytes>"):
        list(read_trials(mangle(data)))


def test_a_flipped_byte_is_an_error_or_harmless() -> None:
    """Every byte of a database flipped in turn: the read fails with TrialDBError or gives the
    very same trials (chunk CRCs are checked), never silently different data."""
    data = trials_to_bytes([make_trial("a", n=30), make_trial("b", n=20, learned=True)])
    expected = [t.content_digest() for t in read_trials(data)]
    refused = 0
    for position in range(0, len(data), max(1, len(data) // 400)):
        flipped = data[:position] + bytes([data[position] ^ 0x5A]) + data[position + 1 :]
        try:
            digests = [t.content_digest() for t in read_trials(flipped)]
        except TrialDBError:
            refused += 1
            continue
        assert digests == expected, f"byte {position} changed the content silently"
    assert refused > 300


def test_other_mcap_files_are_refused(tmp_path: Path) -> None:
    from mcap.writer import Writer

    buffer = io.BytesIO()
    writer = Writer(buffer)
    writer.start(profile="ros2")
    writer.finish()
    with pytest.raises(TrialDBError, match="not a seasnake trial database"):
        list(read_trials(buffer.getvalue()))
    with pytest.raises(TrialDBError, match="cannot open"):
        list(read_trials(tmp_path / "missing.mcap"))


def test_a_decompression_bomb_is_refused_before_it_expands() -> None:
    """A few kB of zstd that declare 80 MB: refused from the chunk headers, never inflated."""
    from mcap.writer import CompressionType, Writer

    buffer = io.BytesIO()
    writer = Writer(buffer, compression=CompressionType.ZSTD, chunk_size=200 * 1024 * 1024)
    writer.start(profile="seasnake.trials")
    schema = writer.register_schema("seasnake.TrialStep", "jsonschema", b"{}")
    channel = writer.register_channel("/step", "json", schema)
    writer.add_message(channel, 0, b" " * (80 * 1024 * 1024), 0)
    writer.finish()
    data = buffer.getvalue()
    assert len(data) < 100_000
    with pytest.raises(TrialDBError, match="decompression bomb"):
        list(read_trials(data))


def test_invalid_trials_are_refused_before_writing(tmp_path: Path) -> None:
    good = make_trial()
    with pytest.raises(TrialDBError, match="shape_force has shape"):
        Trial(**{**good.__dict__, "shape_force": np.zeros((3, 12))})
    with pytest.raises(TrialDBError, match="source"):
        Trial(**{**good.__dict__, "source": "moon"})
    nan_force = good.shape_force.copy()
    nan_force[0, 0] = np.nan
    bad = Trial(**{**good.__dict__, "shape_force": nan_force})
    path = tmp_path / "db.mcap"
    with pytest.raises(TrialDBError, match="cannot be stored as JSON"), TrialWriter(path) as w:
        w.add(bad)
    assert list(tmp_path.iterdir()) == []  # no partial output


def test_empty_database_reads_as_no_trials() -> None:
    data = trials_to_bytes([])
    assert list(read_trials(data)) == [] and trial_infos(data) == []


@settings(max_examples=25, deadline=None)
@given(
    values=hnp.arrays(
        np.float64,
        (3, 16),
        elements=st.floats(allow_nan=False, allow_infinity=False, allow_subnormal=True),
    )
)
def test_any_finite_float64_round_trips_exactly(values: np.ndarray) -> None:
    trial = make_trial("h", n=3)
    trial = Trial(**{**trial.__dict__, "tau_ext": values, "angles": -values})
    (back,) = read_trials(trials_to_bytes([trial]))
    np.testing.assert_array_equal(back.tau_ext, values)
    assert np.signbit(back.angles).tolist() == np.signbit(-values).tolist()  # -0.0 survives


def test_the_standard_mcap_reader_sees_the_summary_clock_and_one_metadata_record_per_trial(
    tmp_path: Path,
) -> None:
    """What Foxglove and the ``mcap`` library show: a summary with statistics, one
    ``seasnake.trial`` record per trial (robot, controller, source file, date), the stated
    synthetic clock from 2000-01-01, and a real start where a trial knows it."""
    import dataclasses
    import datetime

    from mcap.reader import make_reader

    from seasnake.common.trial_db import SYNTHETIC_EPOCH, write_trials

    recorded_at = datetime.datetime(2026, 12, 18, 9, 30, tzinfo=datetime.UTC).timestamp()
    live = dataclasses.replace(
        make_trial("live", n=7, seed=5), extra={"recorded_unix_s": recorded_at}
    )
    trials = [make_trial("a", n=40), make_trial("b", n=5, learned=True), live]
    path = tmp_path / "db.mcap"
    write_trials(path, trials)
    with path.open("rb") as stream:
        reader = make_reader(stream)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        assert summary.statistics.message_count == sum(t.steps + 1 for t in trials)
        assert summary.statistics.metadata_count == 4
        assert len(summary.metadata_indexes) == 4
        records = [(m.name, m.metadata) for m in reader.iter_metadata()]
        starts = {
            json.loads(message.data)["name"]: message.log_time
            for _, channel, message in reader.iter_messages(topics=["/trial"])
        }
    assert [name for name, _ in records] == ["seasnake.trial"] * 3 + ["seasnake.clock"]
    first, second, third = (values for _, values in records[:3])
    assert first["name"] == "a" and first["controller"] == "compliant"
    assert first["robot"] == "SEA snake, 16 modules, 6 windows (PyBullet simulation)"
    assert first["source_file"] == "/data/a.snake" and first["date"] == "simulated (seed 0)"
    assert first["log_time_start"] == "2000-01-01T00:00:00.000Z" == records[3][1]["synthetic_epoch"]
    assert second["controller"] == "learned" and second["date"].startswith("unknown")
    assert third["clock"] == "recorded" and third["date"] == "2026-12-18T09:30:00.000Z"
    dt_ns = round(trials[0].params.dt * 1e9)
    assert starts["a"] == SYNTHETIC_EPOCH
    assert starts["b"] == SYNTHETIC_EPOCH + 41 * dt_ns + 1_000_000_000  # 1 s after a ends
    assert starts["live"] == round(recorded_at * 1e9)
    assert records[3][1]["trials"] == "3" and records[3][1]["trials_at_recorded_time"] == "1"
    assert [t.name for t in read_trials(path)] == ["a", "b", "live"]  # still reads back
    assert trials_to_bytes(trials) == path.read_bytes()  # same trials, same bytes


def test_merge_keeps_the_first_of_each_name_and_passes_over_a_torn_part_only_when_told(
    tmp_path: Path,
) -> None:
    into, more, torn = tmp_path / "db.mcap", tmp_path / "more.mcap", tmp_path / "torn.mcap"
    write_trials(into, [make_trial("a", seed=1), make_trial("b", seed=2)])
    write_trials(more, [make_trial("b", seed=9), make_trial("c", seed=3)])
    torn.write_bytes(trials_to_bytes([make_trial("d", seed=4)])[:200])
    with pytest.raises(TrialDBError):
        merge_trials(into, [more, torn])
    assert [t.name for t in read_trials(into)] == ["a", "b"]  # a failed merge changes nothing
    assert merge_trials(into, [more, torn], skip_torn=True) == 1
    merged = list(read_trials(into))
    assert [t.name for t in merged] == ["a", "b", "c"]
    assert_same(merged[1], make_trial("b", seed=2))  # the database's own "b", not the source's
    assert merge_trials(into, [tmp_path / "missing.mcap"]) == 0
    assert not into.with_name("db.mcap.merge").exists()
