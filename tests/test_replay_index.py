"""The sampling index (FIFO capacity, uniform filtered sampling) and the rate limiter."""

from __future__ import annotations

import threading

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from processes import wait_until
from replay_helpers import transition_arrays

from seasnake.services.replay.index import SampleError, TransitionIndex
from seasnake.services.replay.rate_limiter import MinSize, SampleToInsertRatio
from seasnake.services.replay.records import TransitionBlock
from seasnake.services.replay.seen_keys import SeenKeys


def block(seq: int, count: int, env_id: str = "e", kind: str = "env") -> TransitionBlock:
    return TransitionBlock("a", kind, env_id, seq, transition_arrays(count, tag=float(seq)))


def test_capacity_evicts_the_oldest_transitions_first():
    index = TransitionIndex(capacity=250)
    for seq in range(3):
        index.add(block(seq, 100))
    assert index.size == 250 and index.evicted == 50
    rewards = index.sample(5000, np.random.default_rng(0))["reward"]
    counts = {tag: int((rewards == tag).sum()) for tag in (0.0, 1.0, 2.0)}
    assert counts[0.0] == pytest.approx(5000 * 50 / 250, rel=0.15)
    assert counts[1.0] == pytest.approx(5000 * 100 / 250, rel=0.15)
    index.add(block(3, 400))
    assert index.size == 250 and set(
        np.unique(index.sample(100, np.random.default_rng(1))["reward"])
    ) == {3.0}


def test_filters_and_shapes():
    index = TransitionIndex(capacity=10_000)
    first = block(0, 30, env_id="e1")
    index.add(first)
    index.add(block(1, 30, env_id="e2", kind="recorder"))
    index.add(TransitionBlock("b", "env", "e3", 0, transition_arrays(30, obs_dim=4)))
    rng = np.random.default_rng(0)
    assert set(np.unique(index.sample(50, rng, env_id="e1")["reward"])) == {0.0}
    assert set(np.unique(index.sample(50, rng, actor_kind="recorder")["reward"])) == {1.0}
    assert index.sample(7, rng, env_id="e3")["obs"].shape == (7, 4)
    with pytest.raises(SampleError, match="filter by env_id"):
        index.sample(5, rng)
    with pytest.raises(SampleError, match="no transitions"):
        index.sample(5, rng, env_id="nope")
    sample = index.sample(64, np.random.default_rng(5), actor_kind="env", env_id="e1")
    row = int(np.flatnonzero(sample["reward"] == 0.0)[0])
    stored = first.arrays
    match = np.flatnonzero((stored["obs"] == sample["obs"][row]).all(axis=1))
    assert len(match) == 1 and (stored["next_obs"][match[0]] == sample["next_obs"][row]).all()


def test_rate_limiter_min_size_and_samples_per_insert():
    limiter = SampleToInsertRatio(samples_per_insert=2.0, min_size_to_sample=10, error_buffer=5)
    assert not limiter.try_acquire(1) and not limiter.acquire(1, timeout=0.01)
    assert limiter.limited == 1
    limiter.inserted_items(20, size=20)
    assert limiter.try_acquire(25)  # budget 2 * (20 - 10) + 5 = 25
    assert not limiter.try_acquire(1)
    assert "samples per insert" in limiter.reason(1)


def test_rate_limiters_refuse_arguments_that_could_never_sample():
    for bad in (
        lambda: MinSize(0),
        lambda: SampleToInsertRatio(0.0),
        lambda: SampleToInsertRatio(-1.0),
        lambda: SampleToInsertRatio(4.0, error_buffer=3.0),  # below max(1, spi)
        lambda: SampleToInsertRatio(0.5, error_buffer=0.5),  # below 1
        lambda: SampleToInsertRatio(1.0, min_size_to_sample=0),
    ):
        with pytest.raises(ValueError):
            bad()
    assert SampleToInsertRatio(4.0, error_buffer=4.0).samples_per_insert == 4.0


def test_a_waiting_sample_is_released_by_an_insert():
    limiter = MinSize(100)
    results = []
    waiter = threading.Thread(target=lambda: results.append(limiter.acquire(10, timeout=60)))
    waiter.start()
    wait_until(lambda: limiter.waiting == 1, 30, 0.01, what="the sampler to wait")
    assert results == [] and limiter.sampled == 0  # blocked: the table is below its min size
    limiter.inserted_items(100, size=100)
    waiter.join(timeout=60)
    assert results == [True] and limiter.sampled == 10 and limiter.waiting == 0
    assert limiter.limited == 0


def test_oversize_samples_are_refused():
    index = TransitionIndex(capacity=1000)
    index.add(block(0, 10))
    with pytest.raises(SampleError, match="exceed"):
        index.sample(1000, np.random.default_rng(0), max_bytes=1000)


@given(
    st.lists(
        st.tuples(st.sampled_from(["add", "discard"]), st.sampled_from("ab"), st.integers(0, 30)),
        max_size=200,
    )
)
def test_seen_keys_behave_like_a_set(operations):
    seen, reference = SeenKeys(), set()
    for operation, actor, seq in operations:
        getattr(seen, operation)((actor, seq))
        getattr(reference, operation)((actor, seq))
    assert len(seen) == len(reference)
    assert all(((a, q) in seen) == ((a, q) in reference) for a in "abc" for q in range(32))


def test_seen_keys_stay_compact_for_clock_based_seqs():
    """Actors start numbering at a clock reading: in-order inserts must stay one run."""
    seen, base = SeenKeys(), 1_797_158_296_563_467
    for seq in range(base, base + 5000):
        seen.add(("a", seq))
    assert seen.runs("a") == 1 and len(seen) == 5000
    assert ("a", base) in seen and ("a", base + 4999) in seen
    assert ("a", base - 1) not in seen and ("a", base + 5000) not in seen
    seen.discard(("a", base + 10))
    assert seen.runs("a") == 2 and ("a", base + 10) not in seen and len(seen) == 4999
    seen.add(("a", base + 10))
    assert seen.runs("a") == 1 and len(seen) == 5000


def test_groups_evict_in_global_order_and_idle_groups_are_freed():
    index = TransitionIndex(capacity=300)
    index.add(block(0, 200, env_id="old"))
    for seq in range(1, 5):
        index.add(block(seq, 100, env_id="new"))
    assert index.size == 300 and index.matching_size(env_id="old") == 0
    assert list(index._groups) == [("new", "env")]
    rewards = index.sample(3000, np.random.default_rng(2))["reward"]
    assert set(np.unique(rewards)) == {2.0, 3.0, 4.0}
    for tag in (2.0, 3.0, 4.0):
        assert (rewards == tag).sum() == pytest.approx(1000, rel=0.15)


@given(st.lists(st.integers(1, 700), min_size=1, max_size=30), st.integers(1, 1500))
def test_the_ring_holds_exactly_the_newest_rows(sizes, capacity):
    index = TransitionIndex(capacity=capacity)
    rows = []
    for seq, size in enumerate(sizes):
        arrays = transition_arrays(size, tag=float(seq))
        arrays["obs"][:, 0] = np.arange(len(rows), len(rows) + size)  # a global row number
        rows.extend(range(len(rows), len(rows) + size))
        index.add(TransitionBlock("a", "env", "e", seq, arrays))
    (group,) = index._groups.values()
    held = group.take(np.arange(group.size))["obs"][:, 0].astype(int).tolist()
    assert held == rows[-capacity:] and index.size == len(held)
    assert index.evicted == max(0, len(rows) - capacity)
