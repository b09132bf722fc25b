"""Bad inserts are rejected with a reason label, never with a crash (hypothesis fuzzing)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from replay_helpers import transition_arrays

from seasnake.common.codec import FRAME_REASONS, FrameError, encode
from seasnake.common.messages.replay import EpisodeRequest, TransitionBatch
from seasnake.services.replay.validation import validate_batch

LIMITS = {"max_bytes": 1 << 20, "max_batch": 1024, "max_obs_elements": 64}
REASONS = set(FRAME_REASONS)


def frame(arrays, **header):
    header = {"actor_id": "a", "seq": 0, **header}
    return encode(TransitionBatch(**header), arrays)


def reason_of(payload: bytes) -> str:
    with pytest.raises(FrameError) as caught:
        validate_batch(payload, **LIMITS)
    return caught.value.reason


def test_a_valid_batch_is_accepted_as_a_copy():
    arrays = transition_arrays(8)
    block = validate_batch(frame(arrays, seq=4, env_id="e"), **LIMITS)
    assert block.key == ("a", 4) and block.count == 8 and block.env_id == "e"
    assert block.arrays["obs"].flags.writeable
    np.testing.assert_array_equal(block.arrays["obs"], arrays["obs"])


def with_change(name, value):
    arrays = transition_arrays(8)
    arrays[name] = value
    return frame(arrays)


@pytest.mark.parametrize(
    ("payload", "reason"),
    [
        (b"", "bad_frame"),
        (b"SSNK\x01\xff\xff\xff\xff", "too_large"),  # a 4 GiB header length: past the bound
        (b"SSNK\x09" + b"\x00" * 8, "unknown_version"),
        (encode(EpisodeRequest()), "wrong_type"),
        (with_change("obs", np.zeros((8, 7), np.float64)), "bad_dtype"),
        (with_change("reward", np.zeros(7, np.float32)), "bad_shape"),
        (with_change("next_obs", np.zeros((8, 6), np.float32)), "bad_shape"),
        (with_change("action", np.zeros(8, np.int32)), "bad_dtype"),
        (with_change("action", np.full(8, np.inf, np.float32)), "non_finite"),
        (with_change("obs", np.full((8, 7), np.nan, np.float32)), "non_finite"),
        (with_change("terminated", np.zeros(8, np.uint8)), "bad_dtype"),
        (frame({k: v for k, v in transition_arrays(8).items() if k != "reward"}), "bad_array"),
        (frame({**transition_arrays(8), "extra": np.zeros(8)}), "bad_array"),
        (frame(transition_arrays(2000)), "too_large"),
        (frame(transition_arrays(4, obs_dim=100)), "too_large"),
        (frame(transition_arrays(0)), "bad_shape"),
    ],
)
def test_each_kind_of_bad_batch_has_its_reason(payload, reason):
    assert reason_of(payload) == reason


def test_unknown_schema_version_is_rejected():
    payload = frame(transition_arrays(4))
    patched = payload.replace(b'"version":1', b'"version":7', 1)
    assert reason_of(patched) == "unknown_version"


def test_oversize_frames_are_rejected_before_decoding():
    payload = frame(transition_arrays(1000, obs_dim=160))
    assert len(payload) > LIMITS["max_bytes"]
    assert reason_of(payload) == "too_large"


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.binary(max_size=400))
def test_random_bytes_never_crash(payload):
    assert reason_of(payload) in REASONS


@settings(max_examples=200, deadline=None)
@given(
    data=st.data(),
    cut=st.integers(min_value=0, max_value=5000),
    flip=st.integers(min_value=0, max_value=5000),
)
def test_mutated_valid_frames_are_accepted_or_rejected_cleanly(data, cut, flip):
    payload = bytearray(frame(transition_arrays(data.draw(st.integers(1, 16)))))
    if flip < len(payload):
        payload[flip] ^= data.draw(st.integers(1, 255))
    payload = bytes(payload[: max(cut, 0)]) if cut < len(payload) else bytes(payload)
    try:
        block = validate_batch(payload, **LIMITS)
    except FrameError as exc:
        assert exc.reason in REASONS
    else:
        assert all(np.isfinite(block.arrays[n]).all() for n in ("obs", "next_obs", "reward"))
