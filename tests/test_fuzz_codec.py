"""The codec's bounds: hostile headers (deep nesting, huge, NaN tokens, too many arrays) are
rejected with a reason, never a RecursionError or a crash; property-based over headers, arrays
and JSON of any shape (bounded examples, no deadline)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from seasnake.common.codec import (
    FRAME_REASONS,
    MAX_ARRAYS,
    MAX_HEADER_BYTES,
    MAX_JSON_DEPTH,
    FrameError,
    decode,
    encode,
    json_depth,
    load_json,
    peek_type,
)
from seasnake.common.messages.learner import GradientPacket, WeightsMessage

PROPERTY = settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def _frame_with_header(header: bytes, body: bytes = b"") -> bytes:
    return b"SSNK\x01" + len(header).to_bytes(4, "little") + header + body


def _reason(frame: bytes, message_type=GradientPacket) -> str:
    with pytest.raises(FrameError) as info:
        decode(frame, message_type)
    assert info.value.reason in FRAME_REASONS
    return info.value.reason


def test_a_header_of_100000_nested_brackets_is_too_deep_not_a_recursion_error() -> None:
    """The attack of issue 11: it crashed every actor (RecursionError escaped the codec)."""
    for header in (b"[" * 100_000, b'{"a":[' * 50_000):
        frame = _frame_with_header(header)
        assert _reason(frame, WeightsMessage) == "too_deep"
        with pytest.raises(FrameError) as info:
            peek_type(frame)
        assert info.value.reason == "too_deep"
    # nesting hidden inside the fields of an otherwise valid envelope
    fields = "[" * 5000 + "]" * 5000
    header = f'{{"type":"gradient","version":1,"fields":{{"x":{fields}}},"arrays":[]}}'.encode()
    assert _reason(_frame_with_header(header)) == "too_deep"


def test_depth_scan_skips_strings_and_counts_both_bracket_kinds() -> None:
    assert json_depth(b'{"a": [1, {"b": "[[[[\\"{{{{"}]}') == 3
    assert json_depth(b"") == 0
    assert json_depth(b"]]]]") == 0
    deep = json.dumps(json.loads("[" * MAX_JSON_DEPTH + "]" * MAX_JSON_DEPTH)).encode()
    assert load_json(deep) is not None  # exactly at the limit is fine
    with pytest.raises(FrameError) as info:
        load_json(b"[" + deep + b"]")
    assert info.value.reason == "too_deep"


def test_header_size_nan_tokens_and_array_count_are_bounded() -> None:
    assert _reason(b"SSNK\x01" + (MAX_HEADER_BYTES + 1).to_bytes(4, "little")) == "too_large"
    with pytest.raises(FrameError) as info:
        load_json(b"[" + b"1," * MAX_HEADER_BYTES + b"1]")
    assert info.value.reason == "too_large"
    for token in (b"NaN", b"Infinity", b"-Infinity"):
        header = b'{"type":"gradient","version":1,"fields":{"x":' + token + b'},"arrays":[]}'
        assert _reason(_frame_with_header(header)) == "bad_header"
    assert _reason(_frame_with_header(b'{"n": ' + b"9" * 5000 + b"}")) == "bad_header"
    spec = {"name": "a", "dtype": "|u1", "shape": [0]}
    header = json.dumps(
        {"type": "gradient", "version": 1, "fields": {}, "arrays": [spec] * (MAX_ARRAYS + 1)}
    ).encode()
    assert _reason(_frame_with_header(header)) == "bad_array"
    assert _reason(_frame_with_header(b"\xff\xfe not utf-8")) == "bad_header"


_json = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats(allow_nan=False) | st.text(max_size=8),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=4), inner),
    max_leaves=40,
)


@PROPERTY
@given(_json)
def test_any_json_header_is_accepted_or_rejected_with_a_reason(value) -> None:
    frame = _frame_with_header(json.dumps(value).encode())
    try:
        decode(frame, GradientPacket)
    except FrameError as exc:
        assert exc.reason in FRAME_REASONS


@PROPERTY
@given(
    st.dictionaries(
        st.sampled_from(["type", "version", "fields", "arrays"]),
        _json,
    ),
    st.binary(max_size=256),
)
def test_envelopes_with_hostile_values_never_escape_as_other_exceptions(env, body) -> None:
    frame = _frame_with_header(json.dumps(env).encode(), body)
    try:
        decode(frame, GradientPacket)
    except FrameError as exc:
        assert exc.reason in FRAME_REASONS


@PROPERTY
@given(
    st.integers(0, 2**31),
    st.lists(st.floats(-1e6, 1e6, width=32), max_size=64),
    st.sampled_from(["<f4", "<f8", "<i8", "|u1", "|b1"]),
)
def test_valid_frames_round_trip_bit_for_bit(seq: int, values: list[float], dtype: str) -> None:
    array = np.asarray(values, dtype=np.float32).astype(dtype)
    packet = GradientPacket(actor_id="fuzz", seq=seq, weights_version=1)
    header, arrays = decode(encode(packet, {"grad": array}), GradientPacket)
    assert header == packet
    assert arrays["grad"].tobytes() == array.tobytes() and arrays["grad"].dtype == array.dtype


@PROPERTY
@given(st.binary(min_size=1, max_size=64), st.integers(0, 400))
def test_flipped_bytes_in_a_valid_frame_are_rejected_or_decode(noise: bytes, at: int) -> None:
    frame = bytearray(encode(GradientPacket(actor_id="a", seq=1, weights_version=2),
                             {"grad": np.arange(8, dtype=np.float32)}))  # fmt: skip
    at = at % len(frame)
    frame[at : at + len(noise)] = noise
    try:
        decode(bytes(frame), GradientPacket)
    except FrameError as exc:
        assert exc.reason in FRAME_REASONS
