"""The transition schema is declared once (common/messages/transition.py): a variant of it,
with one field's dtype changed and one field added, is followed by every piece that handles
transitions: the adder's packing, the insert validation, the table's signature, the stored
record and its JSON Schema, the table's sample, and the DDPG batch decoding. Real code paths
throughout (a real bus for the adder); the default schema refuses the variant's batches and the
variant refuses the default's, so nothing that follows it can be another list of fields."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from gymnasium import spaces
from processes import wait_until
from replay_helpers import transition_arrays

from seasnake.common.codec import FrameError, decode, encode
from seasnake.common.keys import Keys
from seasnake.common.messages.replay import TransitionBatch, TransitionRequest
from seasnake.common.messages.transition import TRANSITION, TransitionField
from seasnake.services.actors.replay_adder import ReplayAdder
from seasnake.services.actors.settings import BusClientSettings
from seasnake.services.learner.ddpg import BadBatch, check_batch
from seasnake.services.replay.rate_limiter import MinSize
from seasnake.services.replay.records import (
    TransitionBlock,
    decode_record,
    encode_record,
    transitions_json_schema,
)
from seasnake.services.replay.signature import Signature
from seasnake.services.replay.tables import Table
from seasnake.services.replay.validation import validate_batch

#: The variant: rewards travel as float64, and every transition carries a discount.
VARIANT = TRANSITION.changed("reward", dtypes=("<f8",)).plus(TransitionField("discount", ("<f4",)))
OBSERVATIONS = spaces.Box(-10.0, 10.0, (3,), np.float32)
ACTIONS = spaces.Box(-2.0, 2.0, (1,), np.float32)
LIMITS = {"max_bytes": 1 << 20, "max_batch": 1024, "max_obs_elements": 64}


def variant_arrays(count: int) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(count)
    return {
        "obs": rng.uniform(-1, 1, (count, 3)).astype(np.float32),
        "action": rng.uniform(-2, 2, (count, 1)).astype(np.float32),
        "reward": np.arange(count, dtype=np.float64) / 7,  # not representable as float32
        "next_obs": rng.uniform(-1, 1, (count, 3)).astype(np.float32),
        "terminated": np.zeros(count, bool),
        "truncated": np.zeros(count, bool),
        "discount": np.full(count, 0.5, np.float32),
    }


def reason(payload: bytes, **schema) -> str:
    with pytest.raises(FrameError) as caught:
        validate_batch(payload, **LIMITS, **schema)
    return caught.value.reason


def test_the_variant_is_the_default_but_for_its_two_changes() -> None:
    assert VARIANT.names == (*TRANSITION.names, "discount")
    assert VARIANT.field("reward").dtypes == ("<f8",) and TRANSITION.field("reward").dtypes == (
        "<f4",
    )
    with pytest.raises(KeyError, match="no field 'rewards'"):
        TRANSITION.changed("rewards", dtypes=("<f8",))


def test_the_adder_packs_what_the_schema_declares(bus_session, namespace: str) -> None:
    keys = Keys(namespace)
    adder = ReplayAdder(
        bus_session, keys, "a1", "env", "Variant-v0",
        BusClientSettings(transition_batch=4), schema=VARIANT,
    )  # fmt: skip
    frames: list[bytes] = []
    sub = bus_session.declare_subscriber(
        keys.replay_stream, lambda s: frames.append(s.payload.to_bytes())
    )
    try:
        wait_until(adder.replay_present, 10, what="the test's subscriber")
        for i in range(4):  # python numbers: the schema says what they become
            adder.append(np.full(3, i), [0.5], i / 7, np.full(3, i + 1), False, i == 3, 0.5)
        wait_until(lambda: len(frames) == 1, 10, what="the variant batch")
    finally:
        sub.undeclare()
        adder.close()
    _, arrays = decode(frames[0], TransitionBatch)
    assert list(arrays) == list(VARIANT.names)
    assert {name: a.dtype.str for name, a in arrays.items()} == {
        "obs": "<f4", "action": "<f4", "reward": "<f8", "next_obs": "<f4",
        "terminated": "|b1", "truncated": "|b1", "discount": "<f4",
    }  # fmt: skip
    np.testing.assert_array_equal(arrays["reward"], np.arange(4) / 7)  # float64 kept exactly
    # the variant's frame is a valid insert of the variant, and of nothing else
    block = validate_batch(frames[0], **LIMITS, schema=VARIANT)
    assert block.count == 4 and block.arrays["discount"].tolist() == [0.5] * 4
    assert reason(frames[0]) == "bad_array"  # the default schema has no discount


def test_validation_follows_the_schema() -> None:
    variant = encode(TransitionBatch(actor_id="a", seq=0), variant_arrays(8))
    assert validate_batch(variant, **LIMITS, schema=VARIANT).arrays["reward"].dtype == np.float64
    default = encode(TransitionBatch(actor_id="a", seq=0), transition_arrays(8))
    validate_batch(default, **LIMITS)
    assert reason(default, schema=VARIANT) == "bad_dtype"  # its rewards are float32
    assert reason(variant) == "bad_array"  # the default has no discount
    no_discount = {k: v for k, v in variant_arrays(8).items() if k != "discount"}
    assert reason(encode(TransitionBatch(actor_id="a", seq=0), no_discount), schema=VARIANT) == (
        "bad_array"
    )
    wide = {**variant_arrays(8), "discount": np.zeros((8, 2), np.float32)}
    assert reason(encode(TransitionBatch(actor_id="a", seq=0), wide), schema=VARIANT) == (
        "bad_shape"
    )  # a field of no space is one number per transition


def test_the_signature_records_table_and_learner_batch_follow_the_schema() -> None:
    signature = Signature.from_spaces(OBSERVATIONS, ACTIONS, VARIANT)
    assert list(signature.fields) == list(VARIANT.names)
    assert signature.fields["reward"].dtype == "<f8" and signature.fields["discount"].shape == ()
    assert signature.fields["next_obs"].shape == (3,)
    assert signature.fields["action"].high.tolist() == [2.0]
    assert Signature.from_arrays(variant_arrays(2), VARIANT).fields == {
        name: type(spec)(spec.dtype, spec.shape) for name, spec in signature.fields.items()
    }
    assert "discount" not in Signature.from_spaces(OBSERVATIONS, ACTIONS).fields

    # the stored record and its published JSON Schema
    block = TransitionBlock("a", "env", "Variant-v0", 3, variant_arrays(16))
    back = decode_record(encode_record(block, VARIANT), VARIANT)
    assert list(back.arrays) == list(VARIANT.names)
    for name, values in block.arrays.items():
        np.testing.assert_array_equal(back.arrays[name], values)
        assert back.arrays[name].dtype == values.dtype
    arrays_schema = transitions_json_schema(VARIANT)["properties"]["arrays"]
    assert arrays_schema["required"] == list(VARIANT.names)
    assert "discount" not in transitions_json_schema()["properties"]["arrays"]["properties"]

    # a table of the variant checks, keeps and samples every field as declared
    table = Table.transitions(
        "Variant-v0", signature, max_size=100, max_bytes=1 << 20, rate_limiter=MinSize(1)
    )
    table.check(back)
    with pytest.raises(FrameError) as caught:
        table.check(TransitionBlock("a", "env", "Variant-v0", 4, transition_arrays(4, obs_dim=3)))
    assert caught.value.reason == "bad_array"
    assert table.insert([back]) == 16
    header, sampled = table.sample(TransitionRequest(count=32), np.random.default_rng(0))
    assert not header.error and sampled["reward"].dtype == np.float64
    assert set(sampled["discount"].tolist()) == {0.5}

    # the learner's batch: the variant's dtypes are the ones it takes
    low, high = ACTIONS.low, ACTIONS.high
    batch = check_batch(sampled, 3, low, high, schema=VARIANT)
    assert batch.reward.dtype == torch.float32 and len(batch) == 32
    assert set(batch.reward.tolist()) <= {np.float32(r) for r in np.arange(16) / 7}
    with pytest.raises(BadBatch) as refused:
        check_batch(sampled, 3, low, high)  # the default schema's reward is float32
    assert refused.value.reason == "wrong_shape" and "dtype" in refused.value.detail
    renamed = TRANSITION.changed("reward", name="rewards")
    with pytest.raises(BadBatch) as missing:
        check_batch(sampled, 3, low, high, schema=renamed)
    assert missing.value.reason == "missing" and "reward" in missing.value.detail
