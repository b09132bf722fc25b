"""Replay tables: signatures from gymnasium spaces, capacities in items and bytes, validated rate
limiters, and a replay server whose declared Box-action table is sampled through the client
subject to its samples-per-insert limiter (what an off-policy learner does)."""

from __future__ import annotations

import json

import gymnasium
import numpy as np
import pytest
from gymnasium import spaces
from replay_helpers import client, running_server, wait_status

from seasnake.common.codec import FrameError
from seasnake.common.messages.replay import TransitionRequest
from seasnake.common.settings import RUN_DIR_ENV, option_default_conflicts, read_effective_settings
from seasnake.services.replay.rate_limiter import MinSize, SampleToInsertRatio
from seasnake.services.replay.records import TransitionBlock
from seasnake.services.replay.signature import Signature
from seasnake.services.replay.tables import Table


def batch(count: int, obs_dim: int = 3, action=None, tag: float = 0.0) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(int(tag * 1000) % 2**32)
    action = rng.uniform(-2, 2, size=(count, 1)).astype(np.float32) if action is None else action
    return {
        "obs": rng.uniform(-1, 1, (count, obs_dim)).astype(np.float32),
        "action": action,
        "reward": np.full(count, tag, dtype=np.float32),
        "next_obs": rng.uniform(-1, 1, (count, obs_dim)).astype(np.float32),
        "terminated": np.zeros(count, dtype=bool),
        "truncated": np.zeros(count, dtype=bool),
    }


def block(arrays: dict, seq: int = 0, env_id: str = "Pendulum-v1") -> TransitionBlock:
    return TransitionBlock("a", "env", env_id, seq, arrays)


def pendulum_table(**limits) -> Table:
    env = gymnasium.make("Pendulum-v1")
    try:
        limits.setdefault("max_size", 10_000)
        limits.setdefault("max_bytes", 1 << 20)
        limits.setdefault("rate_limiter", MinSize(1))
        return Table.from_spaces("Pendulum-v1", env.observation_space, env.action_space, **limits)
    finally:
        env.close()


def reason(table: Table, arrays: dict) -> str:
    with pytest.raises(FrameError) as caught:
        table.check(block(arrays))
    return caught.value.reason


def test_a_box_action_table_checks_dtype_shape_finiteness_and_the_spaces_bounds():
    table = pendulum_table()
    fields = table.signature.fields
    assert fields["obs"].shape == (3,) and fields["action"].shape == (1,)
    assert fields["action"].dtype == "<f4" and fields["action"].high.tolist() == [2.0]
    assert fields["obs"].high.tolist() == [1.0, 1.0, 8.0]  # Pendulum's (cos, sin, omega)
    table.check(block(batch(8)))  # a valid batch passes
    wide = batch(8)
    wide["action"][5, 0] = 2.5
    assert reason(table, wide) == "out_of_bounds"
    fast = batch(8)
    fast["next_obs"][2, 2] = -8.5
    assert reason(table, fast) == "out_of_bounds"
    assert reason(table, batch(8, action=np.zeros((8, 1), np.int64))) == "bad_dtype"
    assert reason(table, batch(8, obs_dim=4)) == "bad_shape"
    assert reason(table, batch(8, action=np.zeros((8, 2), np.float32))) == "bad_shape"
    nan = batch(8)
    nan["reward"][0] = np.nan
    assert reason(table, nan) == "non_finite"
    assert table.rejected.snapshot() == {
        "out_of_bounds": 2, "bad_dtype": 1, "bad_shape": 2, "non_finite": 1,
    }  # fmt: skip
    described = table.status()["signature"]["fields"]["obs"]
    assert described == {"dtype": "<f4", "shape": [3], "low": [-1.0, -1.0, -8.0],
                         "high": [1.0, 1.0, 8.0]}  # fmt: skip


def test_discrete_spaces_bound_their_actions_and_infinite_bounds_are_not_checked():
    signature = Signature.from_spaces(
        spaces.Box(low=np.array([0.0, -np.inf]), high=np.array([1.0, np.inf]), dtype=np.float64),
        spaces.MultiDiscrete([9, 9, 9]),
    )
    obs = signature.fields["obs"]
    assert obs.low.tolist() == [0.0, -np.inf] and obs.describe()["high"] == [1.0, None]
    arrays = batch(4, obs_dim=2, action=np.full((4, 3), 8, np.int64))
    arrays["obs"][:, 0] = 0.5
    arrays["next_obs"][:, 0] = 0.5
    arrays["obs"][:, 1] = 1e30  # unbounded element
    assert signature.check(arrays) == 4
    arrays["action"][1, 2] = 9
    with pytest.raises(FrameError, match=r"action\[1, 2\]"):
        signature.check(arrays)
    discrete = Signature.from_spaces(spaces.Box(-1, 1, (2,)), spaces.Discrete(3, start=1))
    assert (discrete.fields["action"].low, discrete.fields["action"].high) == (1, 3)
    with pytest.raises(ValueError, match="Text"):
        Signature.from_spaces(spaces.Box(-1, 1, (2,)), spaces.Text(5))


def test_capacity_in_bytes_and_items_keeps_the_newest():
    row = pendulum_table().signature.item_bytes
    assert row == 3 * 4 * 2 + 4 + 4 + 2  # obs, next_obs, action, reward, two flags
    by_bytes = pendulum_table(max_size=1000, max_bytes=100 * row)
    by_items = pendulum_table(max_size=50, max_bytes=1 << 20)
    assert (by_bytes.capacity, by_items.capacity) == (100, 50)
    for seq in range(3):
        by_bytes.insert([block(batch(60, tag=seq), seq)])
        by_items.insert([block(batch(60, tag=seq), seq)])
    status = by_bytes.status()
    assert (status["size"], status["evicted"], status["bytes"]) == (100, 80, 100 * row)
    assert by_items.size == 50 and by_items.store.evicted == 130
    header, arrays = by_items.sample(TransitionRequest(count=500), np.random.default_rng(0))
    assert not header.error and set(np.unique(arrays["reward"])) == {2.0}


def test_tables_refuse_configurations_that_could_never_sample():
    with pytest.raises(ValueError, match="could never be sampled"):
        pendulum_table(max_size=100, rate_limiter=MinSize(101))
    with pytest.raises(ValueError, match="less than one item"):
        pendulum_table(max_bytes=10)
    with pytest.raises(ValueError, match="max_size"):
        pendulum_table(max_size=0)


def test_the_rate_limiter_gates_the_tables_samples():
    table = pendulum_table(
        rate_limiter=SampleToInsertRatio(2.0, min_size_to_sample=100, error_buffer=2.0)
    )
    limiter = table.rate_limiter
    table.insert([block(batch(99))])
    assert not limiter.try_acquire(1)  # below the minimum size
    table.insert([block(batch(101), seq=1)])
    budget = 2.0 * (200 - 100) + 2.0
    assert limiter.try_acquire(int(budget)) and not limiter.try_acquire(1)
    table.insert([block(batch(1), seq=2)])
    assert limiter.try_acquire(2) and not limiter.try_acquire(1)


def test_a_learner_samples_a_declared_box_action_table_at_its_samples_per_insert(
    bus_env, bus_session, namespace, tmp_path
):
    """A table declared in SEASNAKE_REPLAY_TABLES (signature from Pendulum-v1's spaces, two
    samples per inserted transition): streamed batches fill it, an out-of-bounds batch is
    refused and counted in the table, and a learner's uniform batches come through the client
    only as fast as the ratio allows."""
    tables = [{"name": "Pendulum-v1", "max_size": 5000, "min_size_to_sample": 200,
               "samples_per_insert": 2.0, "error_buffer": 64}]  # fmt: skip
    env = dict(bus_env, SEASNAKE_REPLAY_TABLES=json.dumps(tables),
               SEASNAKE_REPLAY_SAMPLE_TIMEOUT_S="0.2")  # fmt: skip
    env.pop(RUN_DIR_ENV, None)  # the settings record then goes into the data directory
    with running_server(env, tmp_path / "data"):
        replay = client(bus_session, namespace)
        status = wait_status(replay, lambda s: "Pendulum-v1" in s["tables"], "the declared table")
        record = read_effective_settings(tmp_path / "data", "replay")
        assert record["settings"]["ReplaySettings"]["tables"][0]["samples_per_insert"] == 2.0
        assert record["settings"]["BusSettings"]["namespace"] == namespace
        declared = status["tables"]["Pendulum-v1"]
        assert declared["signature"]["source"] == "env"
        assert declared["rate_limiter"]["kind"] == "SampleToInsertRatio"
        header, _ = replay.sample_transitions(count=32, env_id="Pendulum-v1")
        assert header.error.startswith("rate_limited") and "needs 200" in header.error

        stream = replay.transition_stream("actor-1", "env", "Pendulum-v1", first_seq=0)
        assert stream.wait_subscribed(30)
        for seq in range(4):
            stream.send(batch(100, tag=seq))
        wide = batch(100, tag=9)
        wide["action"][:, 0] = 3.0
        ack = replay.insert(wide, actor_id="actor-2", seq=0, env_id="Pendulum-v1")
        assert (ack.status, ack.reason) == ("rejected", "out_of_bounds")
        wait_status(replay, lambda s: s["tables"]["Pendulum-v1"]["size"] == 400, "the stream")

        sampled = 0
        while True:  # budget: 2 * (400 - 200) + 64 = 464 transitions
            header, arrays = replay.sample_transitions(count=64, env_id="Pendulum-v1")
            if header.error:
                assert "rate_limited: samples per insert" in header.error
                break
            assert arrays["action"].shape == (64, 1) and arrays["action"].dtype == np.float32
            assert np.abs(arrays["action"]).max() <= 2.0
            assert set(np.unique(arrays["reward"])) <= {0.0, 1.0, 2.0, 3.0}
            sampled += 64
        assert sampled == 448  # 7 batches of 64 fit in 464, the 8th does not

        stream.send(batch(100, tag=4))  # +100 inserted: +200 samples allowed
        header, arrays = replay.sample_transitions(count=64, env_id="Pendulum-v1", wait_s=30)
        assert header.error == "" and len(arrays["reward"]) == 64
        stream.close()
        table = replay.status()["tables"]["Pendulum-v1"]
        assert table["rejected"] == {"out_of_bounds": 1}
        assert table["inserted"] == 500 and table["sampled"] == 448 + 64
        assert table["rate_limiter"]["limited"] >= 1
        replay.close()


def test_an_impossible_table_configuration_stops_the_server_with_its_reason(bus_env, tmp_path):
    env = dict(
        bus_env, SEASNAKE_REPLAY_SAMPLES_PER_INSERT="8", SEASNAKE_REPLAY_SPI_ERROR_BUFFER="4"
    )
    with running_server(env, tmp_path / "data", expect_exit=2) as proc:
        proc.wait(timeout=120)
    assert "error_buffer (4.0) must be >= max(1, samples_per_insert" in proc.output


def test_the_replay_cli_takes_its_defaults_from_the_settings():
    from seasnake.cli.replay import serve_command
    from seasnake.services.replay.__main__ import main
    from seasnake.services.replay.settings import ReplaySettings

    for command in (serve_command, main):
        assert option_default_conflicts(command, ReplaySettings) == []
