"""The learner's core in-process: Adam on the flat vector, the packet checks, the registries."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from seasnake.common.messages.learner import GradientPacket
from seasnake.common.model import ActorCritic, window_policy_spec
from seasnake.services.learner.actor_registry import ActorRegistry
from seasnake.services.learner.apply import GradientApplier, ModelMismatchError, Rejected
from seasnake.services.learner.sequences import SeenSequences


def _packet(seq: int, version: int = 0, actor: str = "a") -> GradientPacket:
    return GradientPacket(actor_id=actor, seq=seq, weights_version=version)


def test_flat_adam_matches_adam_over_the_module() -> None:
    spec = window_policy_spec()
    applier = GradientApplier(spec, lr=1e-3, seed=5)
    torch.manual_seed(5)
    model = ActorCritic(spec)
    assert np.array_equal(model.flat_params(), applier.params())
    optimizer = torch.optim.Adam(model.parameters(), lr=1e-3)
    rng = np.random.default_rng(0)
    for seq in range(20):
        grad = rng.standard_normal(applier.num_params).astype(np.float32)
        applied = applier.apply(_packet(seq, version=seq), {"grad": grad})
        assert applied.version == seq + 1 and applied.lag == 0
        model.load_flat_grads(grad)
        optimizer.step()
    np.testing.assert_allclose(applier.params(), model.flat_params(), rtol=0, atol=1e-6)


def test_clipping_bounds_the_step() -> None:
    applier = GradientApplier(window_policy_spec(), lr=1.0, max_grad_norm=0.5)
    grad = np.full(applier.num_params, 10.0, np.float32)
    applied = applier.apply(_packet(0), {"grad": grad})
    assert applied.clipped and applied.grad_norm == pytest.approx(10.0 * applier.num_params**0.5)


def _state(applier: GradientApplier) -> bytes:
    state = applier.optimizer.state_dict()["state"]
    parts = [applier.params().tobytes(), str(applier.version).encode()]
    for entry in state.values():
        parts.extend(t.numpy().tobytes() for t in entry.values())
    return b"".join(parts)


def test_every_rejection_leaves_weights_and_adam_state_bit_identical() -> None:
    applier = GradientApplier(window_policy_spec(), max_staleness=2, max_own_lag=2)
    n = applier.num_params
    good = np.full(n, 0.1, np.float32)
    for seq in range(4):
        applier.apply(_packet(seq, version=seq), {"grad": good})
    nan = good.copy()
    nan[-1] = np.inf
    cases = [
        ("non_finite", _packet(10, 4), {"grad": nan}),
        ("bad_shape", _packet(11, 4), {"grad": good[:-1]}),
        ("bad_dtype", _packet(12, 4), {"grad": good.astype(np.float64)}),
        ("bad_array", _packet(13, 4), {}),
        ("bad_array", _packet(13, 4), {"grad": good, "extra": good}),
        ("grad_too_large", _packet(14, 4), {"grad": np.full(n, 3e38, np.float32)}),
        ("stale", _packet(15, 1), {"grad": good}),  # 3 versions and 3 own gradients ago
        ("future_version", _packet(16, 5), {"grad": good}),
        ("duplicate", _packet(2, 4), {"grad": good}),
    ]
    before = _state(applier)
    for reason, packet, arrays in cases:
        with pytest.raises(Rejected) as info:
            applier.apply(packet, arrays)
        assert info.value.reason == reason
        assert _state(applier) == before
    assert applier.apply(_packet(10, 2), {"grad": good}).lag == 2  # a fresh seq, lag at limit


def test_staleness_counts_in_the_actors_own_updates_not_in_versions() -> None:
    """The policy of services/learner/freshness.py: a slow actor whose every gradient lags 100
    versions (fast actors applied them meanwhile) is never stale, because it took new weights
    between its gradients; an actor stuck on old weights is refused once more than
    ``max_own_lag`` of its own gradients were applied since them."""
    applier = GradientApplier(window_policy_spec(), max_staleness=4, max_own_lag=2)
    good = np.full(applier.num_params, 0.01, np.float32)
    seqs = {"fast": 0, "slow": 0, "stuck": 0}

    def send(actor: str, version: int):
        seqs[actor] += 1
        return applier.apply(_packet(seqs[actor], version, actor), {"grad": good})

    slow_weights = 0
    for _ in range(5):
        for _ in range(100):
            send("fast", applier.version)
        applied = send("slow", slow_weights)
        assert applied.lag >= 100 and applied.own_lag == 0
        slow_weights = applier.version  # it takes the newest weights before its next rollout
    for own_lag in range(3):  # stuck on version 0: accepted while its own lag is <= 2 ...
        assert send("stuck", 0).own_lag == own_lag
    with pytest.raises(Rejected) as info:
        send("stuck", 0)  # ... then stale
    assert info.value.reason == "stale" and "3 > 2 of the actor's own" in info.value.detail
    assert send("stuck", applier.version - 4).lag == 4  # within max_staleness: always fine


def test_restore_refuses_another_network() -> None:
    applier = GradientApplier(window_policy_spec())
    other = GradientApplier(window_policy_spec(actor_hidden=(32, 32)))
    payload = {
        "model_spec": other.spec.model_dump(mode="json"),
        "model_state": other.synced_model().state_dict(),
        "version": 3,
        "counters": {},
    }
    with pytest.raises(ModelMismatchError, match="fresh --checkpoint-dir"):
        applier.restore(payload)


def test_seen_sequences_are_exact_and_bounded() -> None:
    seen = SeenSequences(window=8, max_actors=2)
    for seq in (0, 1, 2, 5, 7):
        seen.add("a", seq)
    assert [s for s in range(9) if seen.seen("a", s)] == [0, 1, 2, 5, 7]
    assert seen.high_watermark("a") == 7
    for seq in range(100, 120, 2):  # many gaps: the oldest fold into the floor
        seen.add("a", seq)
    assert seen.seen("a", 3) and not seen.seen("a", 119) and seen.seen("a", 118)
    assert len(seen._actors["a"].seen) <= 8
    restored = SeenSequences()
    restored.load_state_dict(seen.state_dict())
    assert restored.seen("a", 118) and not restored.seen("a", 121)
    seen.add("b", 0)
    seen.add("c", 0)
    assert len(seen) == 2 and not seen.seen("a", 118)  # least recently active forgotten


def test_actor_registry_counts_applied_packets_only() -> None:
    registry = ActorRegistry(max_actors=2)
    registry.joined("w0", now=10.0)
    packet = GradientPacket(
        actor_id="w0",
        actor_kind="window",
        seq=0,
        weights_version=0,
        env_steps=89,
        episodes=2,
        episode_returns=[1.0, float("nan"), 3.0],
    )
    registry.packet(packet, applied=True, now=11.0)
    registry.packet(packet, applied=False, now=12.0)
    registry.left("w0", now=13.0)
    (record,) = registry.snapshot()
    assert record == {
        "id": "w0",
        "kind": "window",
        "alive": False,
        "joined_at": 10.0,
        "left_at": 13.0,
        "last_seen": 12.0,
        "packets": 2,
        "applied": 1,
        "rejected": 1,
        "dropped": 0,
        "missing": 0,
        "renumbered": 0,
        "share": 1.0,
        "recent_share": 0.0,
        "env_steps": 89,
        "episodes": 2,
        "mean_return": 2.0,
    }
    registry.joined("w1")
    registry.joined("w2")
    assert [a["id"] for a in registry.snapshot()] == ["w1", "w2"]  # the departed one evicted


def test_env_flag_builds_the_model_from_the_env_spaces() -> None:
    from seasnake.services.learner.settings import LearnerSettings

    cartpole = LearnerSettings(env="CartPole-v1", actor_hidden=(16, 16)).model_spec()
    assert (cartpole.obs_dim, cartpole.n_actions, cartpole.rows) == (4, 2, 0)
    assert cartpole.actor_hidden == (16, 16)
    assert LearnerSettings(env="seasnake/SnakeWindows-v0").model_spec() == window_policy_spec()
    with pytest.raises(ValueError, match="cannot build environment"):
        LearnerSettings(env="NoSuchEnv-v9").model_spec()


def test_restore_keeps_adam_state_but_takes_the_new_learning_rate(tmp_path) -> None:
    from seasnake.common.checkpoints import load_checkpoint, save_checkpoint

    applier = GradientApplier(window_policy_spec(), lr=1e-4)
    grad = np.full(applier.num_params, 0.5, np.float32)
    applier.apply(_packet(0), {"grad": grad})
    path = save_checkpoint(
        tmp_path / "c.pt",
        model=applier.synced_model(),
        optimizer=applier.optimizer,
        version=applier.version,
        counters={"seen_sequences": applier.seen.state_dict()},
    )
    resumed = GradientApplier(window_policy_spec(), lr=1e-3)
    resumed.restore(load_checkpoint(path))
    assert resumed.version == 1 and np.array_equal(resumed.params(), applier.params())
    assert resumed.optimizer.param_groups[0]["lr"] == 1e-3
    assert resumed.seen.seen("a", 0)
    state = resumed.optimizer.state_dict()["state"][0]
    assert torch.equal(state["exp_avg"], applier.optimizer.state_dict()["state"][0]["exp_avg"])


def test_a_flood_is_counted_as_queue_full_not_buffered() -> None:
    from seasnake.common.codec import encode
    from seasnake.services.learner.service import LearnerService
    from seasnake.services.learner.settings import LearnerSettings

    service = LearnerService(LearnerSettings(queue_size=4))
    grad = np.zeros(service.algorithm.num_params, np.float32)
    frames = [encode(_packet(seq, version=seq), {"grad": grad}) for seq in range(10)]
    accepted = [service.submit(frame) for frame in frames]
    assert accepted == [True] * 4 + [False] * 6
    # Not running (no bus): the queued frames can still be applied in-process.
    assert service.process_pending() == 4
    doc = service.status()
    assert doc["gradients"]["received"] == 10 and doc["gradients"]["applied"] == 4
    assert doc["gradients"]["rejected"] == {"queue_full": 6} and doc["version"] == 4
    assert doc["gradients"]["queued"] == 0 and doc["gradients"]["queued_bytes"] == 0

    by_bytes = LearnerService(LearnerSettings(queue_max_bytes=3 * len(frames[0]) + 10))
    assert [by_bytes.submit(frame) for frame in frames[:5]] == [True] * 3 + [False] * 2
    assert by_bytes.status()["gradients"]["queued_bytes"] == 3 * len(frames[0])


def test_an_unusable_checkpoint_dir_is_counted_not_fatal(bus_settings, tmp_path) -> None:
    from seasnake.services.learner.service import LearnerService
    from seasnake.services.learner.settings import LearnerSettings

    not_a_dir = tmp_path / "file"
    not_a_dir.write_text("in the way")
    service = LearnerService(LearnerSettings(checkpoint_dir=not_a_dir), bus_settings)
    service.run(num_steps=2)  # ends with the shutdown checkpoint, which cannot be written
    checkpoint = service.status()["checkpoint"]
    assert checkpoint["failures"] == 1 and checkpoint["path"] is None
    assert str(not_a_dir) in checkpoint["last_error"]
