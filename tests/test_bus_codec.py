"""The codec round-trips arrays exactly and rejects bad frames with a reason; the bus connects."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from seasnake.common.bus import query_json
from seasnake.common.bus_settings import BusSettings
from seasnake.common.codec import FRAME_REASONS, FrameError, decode, encode, require
from seasnake.common.keys import Keys
from seasnake.common.messages.learner import GradientPacket


def _packet() -> GradientPacket:
    return GradientPacket(actor_id="a", seq=3, weights_version=7, episode_returns=[1.5])


def test_round_trip_is_exact() -> None:
    grad = np.random.default_rng(0).standard_normal(1000).astype(np.float32)
    header, arrays = decode(encode(_packet(), {"grad": grad, "m": np.eye(3)}), GradientPacket)
    assert header == _packet()
    assert np.array_equal(arrays["grad"], grad)
    assert arrays["m"].dtype == np.float64 and np.array_equal(arrays["m"], np.eye(3))


@pytest.mark.parametrize(
    ("mutate", "reason"),
    [
        (lambda f: b"XXXX" + f[4:], "bad_frame"),
        (lambda f: f[:-1], "bad_array"),
        (lambda f: f + b"\x00", "bad_frame"),
        (lambda f: f[:4] + b"\x09" + f[5:], "unknown_version"),
        (lambda f: f[:9] + b"[" + f[10:], "bad_header"),
    ],
)
def test_bad_frames_are_rejected_with_reason(mutate, reason: str) -> None:
    frame = encode(_packet(), {"grad": np.zeros(4, np.float32)})
    with pytest.raises(FrameError) as info:
        decode(mutate(frame), GradientPacket)
    assert info.value.reason == reason


def _with_array_shape(frame: bytes, shape: list[int]) -> bytes:
    """``frame`` with its one array's declared shape replaced (the data left as it is)."""
    header_len = int.from_bytes(frame[5:9], "little")
    header = json.loads(frame[9 : 9 + header_len])
    header["arrays"][0]["shape"] = shape
    raw = json.dumps(header).encode()
    return frame[:5] + len(raw).to_bytes(4, "little") + raw + frame[9 + header_len :]


@pytest.mark.parametrize(
    "shape",
    [[2**32, 2**32], [2**62, 4], [10**20], [0, 2**62], [1] * 40, [-1, -4]],
)
def test_hostile_array_shapes_are_rejected_with_reason(shape: list[int]) -> None:
    """Shapes whose element count overflows int64 or that numpy cannot build are refused."""
    frame = _with_array_shape(encode(_packet(), {"grad": np.zeros(4, np.float32)}), shape)
    with pytest.raises(FrameError) as info:
        decode(frame, GradientPacket)
    assert info.value.reason == "bad_array"
    header, arrays = decode(_with_array_shape(frame, [2, 2]), GradientPacket)
    assert arrays["grad"].shape == (2, 2) and header == _packet()


def test_size_limit_and_checks() -> None:
    frame = encode(_packet(), {"grad": np.full(4, np.nan, np.float32)})
    with pytest.raises(FrameError) as info:
        decode(frame, GradientPacket, max_bytes=len(frame) - 1)
    assert info.value.reason == "too_large"
    _, arrays = decode(frame, GradientPacket)
    with pytest.raises(FrameError) as info:
        require(arrays, "grad", dtype="<f4", shape=(4,), finite=True)
    assert info.value.reason == "non_finite"
    with pytest.raises(FrameError) as info:
        require(arrays, "grad", shape=(5,))
    assert info.value.reason == "bad_shape"


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=512))
def test_random_bytes_never_crash(data: bytes) -> None:
    try:
        decode(data, GradientPacket)
    except FrameError as exc:
        assert exc.reason in FRAME_REASONS


def test_settings_from_environment(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("SEASNAKE_ZENOH_CONNECT", "tcp/10.0.0.1:7447, tcp/10.0.0.2:7447")
    monkeypatch.setenv("SEASNAKE_NAMESPACE", "exp1")
    settings = BusSettings()
    assert settings.zenoh_connect == ["tcp/10.0.0.1:7447", "tcp/10.0.0.2:7447"]
    assert Keys(settings.namespace).learner_status == "seasnake/exp1/learner/status"


def test_query_through_real_router(bus_session, bus_settings) -> None:
    key = Keys(bus_settings.namespace).learner_status
    queryable = bus_session.declare_queryable(key, lambda q: q.reply(q.key_expr, b'{"v": 1}'))
    try:
        assert query_json(bus_session, key, timeout=3.0) == {"v": 1}
    finally:
        queryable.undeclare()
