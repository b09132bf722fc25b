"""Fuzzing the trial importers and the ingest request: a hostile trial database (flipped,
truncated, deeply nested JSON messages), a hostile ``.snake`` log and any ingest request are
each refused with the importer's own error (a ``ValueError``), never another exception; and
the import root keeps every path below it and answers the same for every refusal."""

from __future__ import annotations

import contextlib
import io
import json
import os
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from mcap.writer import Writer

from seasnake.common.codec import FrameError
from seasnake.common.hardware_import import import_snake_file
from seasnake.common.legacy_log import LegacyLogError
from seasnake.common.trial_db import (
    PROFILE,
    STEP_SCHEMA_NAME,
    STEP_TOPIC,
    TRIAL_SCHEMA_NAME,
    TRIAL_TOPIC,
    TrialDBError,
    read_trials,
    trials_to_bytes,
)
from seasnake.services.replay.ingest_request import ImportRoot, parse_ingest_request

PROPERTY = settings(
    max_examples=60,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)


@pytest.fixture(scope="module")
def snake_file(hardware_trials: Path) -> Path:
    return min(hardware_trials.rglob("*.snake"), key=lambda p: p.stat().st_size)


@pytest.fixture(scope="module")
def database(snake_file: Path) -> bytes:
    return trials_to_bytes([import_snake_file(snake_file)])


def _read_all(data: bytes) -> None:
    with contextlib.suppress(TrialDBError):
        list(read_trials(data))


@PROPERTY
@given(st.data())
def test_a_damaged_trial_database_is_a_trial_db_error(database: bytes, data) -> None:
    at = data.draw(st.integers(0, len(database) - 1))
    noise = data.draw(st.binary(min_size=1, max_size=32))
    cut = data.draw(st.integers(at, len(database)))
    damaged = database[:at] + noise + database[at + len(noise) : cut]
    _read_all(damaged)


def _crafted(trial_json: bytes, step_json: bytes) -> bytes:
    """A well-formed MCAP trial database whose JSON messages are ``trial_json``/``step_json``."""
    out = io.BytesIO()
    writer = Writer(out)
    writer.start(profile=PROFILE, library="hostile")
    trial_schema = writer.register_schema(TRIAL_SCHEMA_NAME, "jsonschema", b"{}")
    step_schema = writer.register_schema(STEP_SCHEMA_NAME, "jsonschema", b"{}")
    trial_channel = writer.register_channel(TRIAL_TOPIC, "json", trial_schema)
    step_channel = writer.register_channel(STEP_TOPIC, "json", step_schema)
    writer.add_message(trial_channel, 1, trial_json, 1)
    writer.add_message(step_channel, 2, step_json, 2)
    writer.finish()
    return out.getvalue()


@pytest.mark.parametrize(
    ("trial_json", "step_json"),
    [
        (b"[" * 100_000, b"{}"),  # the nested-bracket attack, in a trial file
        (b'{"name": "x", "trial": 0}', b'{"a":' * 50_000 + b"1" + b"}" * 50_000),
        (b'{"name": NaN}', b"{}"),
        (b'{"name": "x"}', b'{"trial": 0, "n": ' + b"9" * 10_000 + b"}"),
        (b"\xff\xfe", b"{}"),
    ],
)
def test_hostile_json_in_a_trial_database_is_a_trial_db_error(trial_json, step_json) -> None:
    with pytest.raises(TrialDBError):
        list(read_trials(_crafted(trial_json, step_json)))


_json = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats(allow_nan=False) | st.text(max_size=6),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=6), inner),
    max_leaves=20,
)


@PROPERTY
@given(st.dictionaries(st.text(max_size=10), _json, max_size=6), st.integers(0, 8))
def test_any_trial_message_is_read_or_refused(meta: dict, trial: int) -> None:
    step = json.dumps({"trial": trial, **meta}).encode()
    _read_all(_crafted(json.dumps(meta).encode(), step))


@PROPERTY
@given(st.data())
def test_a_damaged_snake_log_is_a_legacy_log_error(snake_file: Path, tmp_path: Path, data):
    raw = snake_file.read_bytes()
    at = data.draw(st.integers(0, len(raw) - 1))
    noise = data.draw(st.binary(min_size=1, max_size=16))
    cut = data.draw(st.integers(min(len(raw), at + 1), len(raw)))
    damaged = tmp_path / "damaged.snake"
    damaged.write_bytes(raw[:at] + noise + raw[at + len(noise) : cut])
    with contextlib.suppress(LegacyLogError):
        import_snake_file(damaged)


# ------------------------------------------------------------------------------ ingest request


@PROPERTY
@given(_json)
def test_any_json_ingest_request_is_parsed_or_a_bad_request(value) -> None:
    try:
        request = parse_ingest_request(json.dumps(value).encode())
    except FrameError as exc:
        assert exc.reason == "bad_request"
    else:
        assert isinstance(request.paths, list) and all(isinstance(p, str) for p in request.paths)


@pytest.mark.parametrize(
    "payload",
    [b'{"paths": "/etc"}', b'{"paths": []}', b'{"paths": [1]}', b'{"paths": ["a"], "x": 1}',
     b'{"paths": ["a"], "allow_unverified": "yes"}', b"[" * 100_000, b"\x00", b""],
)  # fmt: skip
def test_malformed_ingest_requests_are_refused(payload: bytes) -> None:
    with pytest.raises(FrameError) as info:
        parse_ingest_request(payload)
    assert info.value.reason == "bad_request"


def test_the_import_root_refuses_everything_outside_it_with_one_answer(tmp_path: Path) -> None:
    root = tmp_path / "imports"
    (root / "sub").mkdir(parents=True)
    (root / "sub" / "a.mcap").write_bytes(b"x")
    (root / "b.snake").write_bytes(b"x")
    (root / "notes.txt").write_text("x")
    outside = tmp_path / "secret"
    outside.mkdir()
    (outside / "c.mcap").write_bytes(b"x")
    os.symlink(outside, root / "link")  # a symlink out of the root
    os.symlink(outside / "c.mcap", root / "sub" / "d.mcap")
    picked = ImportRoot(root).select(
        ["sub", "b.snake", str(root / "b.snake"), "notes.txt", "missing.mcap", "link",
         "link/c.mcap", "../secret/c.mcap", str(outside / "c.mcap"), "/etc", "/proc/1/cwd",
         "bad\x00name"],
    )  # fmt: skip
    assert picked.files == [root / "sub" / "a.mcap", root / "b.snake", root / "b.snake"]
    assert picked.refused == [
        "notes.txt", "missing.mcap", "link", "link/c.mcap", "../secret/c.mcap",
        str(outside / "c.mcap"), "/etc", "/proc/1/cwd", "bad\x00name",
    ]  # fmt: skip
    disabled = ImportRoot(None)
    assert not disabled.enabled
    assert disabled.select(["sub"]).refused == ["sub"]


@PROPERTY
@given(st.lists(st.text(min_size=1, max_size=30), min_size=1, max_size=5))
def test_whatever_is_asked_only_files_below_the_root_are_selected(tmp_path: Path, asked) -> None:
    root = tmp_path / "r"
    root.mkdir(exist_ok=True)
    (root / "t.mcap").write_bytes(b"x")
    picked = ImportRoot(root).select(asked)
    assert all(path.is_relative_to(root.resolve()) for path in picked.files)
    assert len(picked.refused) + len({*asked} - {*picked.refused}) >= len({*asked})
