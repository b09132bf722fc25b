"""The learner-kind seam: a kind that is not A3C runs behind the unchanged learner wiring (bus,
weights publication, status, checkpoints), and the setting selects kinds by name."""

from __future__ import annotations

import threading
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch
from processes import wait_until

from seasnake.common.bus import query_bytes, query_json
from seasnake.common.codec import decode
from seasnake.common.keys import Keys
from seasnake.common.messages.learner import WeightsMessage
from seasnake.common.model import ActorCritic, window_policy_spec
from seasnake.services.learner.kind import (
    LearnerKind,
    LearnerState,
    ModelMismatchError,
    kind_class,
    kind_names,
    register_kind,
)
from seasnake.services.learner.service import LearnerService
from seasnake.services.learner.settings import LearnerSettings


@register_kind
class CountingLearner(LearnerKind):
    """A self-driven kind: each update adds 1 to every weight (a stand-in for DDPG or Q-learning
    sampling replay), at most ``limit`` updates."""

    name = "counting-test"
    limit = 6

    def __init__(self, settings: LearnerSettings) -> None:
        self.spec = settings.model_spec()
        torch.manual_seed(settings.seed)
        self.model = ActorCritic(self.spec)
        self.theta = self.model.flat_params().copy()
        self.num_params = self.theta.size
        self.version = 0
        self.connected = False

    def weights(self) -> np.ndarray:
        return self.theta

    def connect(self, session, keys: Keys) -> None:
        self.connected = True

    def update(self, stop: threading.Event) -> int:
        if self.version >= self.limit:
            stop.wait(0.05)
            return 0
        self.theta = self.theta + 1.0
        self.version += 1
        return 1

    def state(self) -> LearnerState:
        self.model.load_flat_params(self.theta)
        return LearnerState(model=self.model, optimizer_state={"steps": self.version})

    def restore(self, payload: Mapping[str, Any]) -> None:
        if payload["model_spec"] != self.spec.model_dump(mode="json"):
            raise ModelMismatchError("another network")
        self.model.load_state_dict(payload["model_state"])
        self.theta = self.model.flat_params().copy()
        self.version = int(payload["optimizer_state"]["steps"])

    def status(self) -> dict[str, Any]:
        return {"connected": self.connected}


def test_the_kind_setting_selects_registered_kinds_and_names_the_known_ones() -> None:
    assert LearnerSettings().kind == "a3c"
    assert kind_class("a3c").takes_gradients and kind_class("counting-test") is CountingLearner
    assert {"a3c", "counting-test"} <= set(kind_names())
    with pytest.raises(ValueError, match="unknown learner kind 'nope'; known: a3c"):
        LearnerSettings(kind="nope")


def test_a_self_driven_kind_runs_behind_the_same_wiring(
    bus_settings, bus_session, namespace: str, tmp_path: Path
) -> None:
    keys = Keys(namespace)
    settings = LearnerSettings(kind="counting-test", checkpoint_dir=tmp_path, seed=3)
    service = LearnerService(settings, bus_settings)
    thread = threading.Thread(target=service.run, daemon=True)
    thread.start()
    try:
        status = wait_until(
            lambda: (s := query_json(bus_session, keys.learner_status, 1.0))
            and s["version"] == CountingLearner.limit and s,
            30, what="the kind's updates",
        )  # fmt: skip
        assert status["kind"] == "counting-test" and status["learner"] == {"connected": True}
        assert status["updates"] == CountingLearner.limit
        assert status["gradients"]["received"] == 0  # no gradient subscription for this kind
        frames = wait_until(
            lambda: (f := query_bytes(bus_session, keys.learner_weights, timeout=2.0))
            and decode(f[0], WeightsMessage)[0].version == CountingLearner.limit and f,
            30, what="the newest weights",
        )  # fmt: skip
        header, arrays = decode(frames[0], WeightsMessage)
        torch.manual_seed(3)
        expected = ActorCritic(window_policy_spec()).flat_params()
        for _ in range(CountingLearner.limit):
            expected = expected + 1.0  # float32, as the kind adds
        assert header.model == window_policy_spec()
        assert np.array_equal(arrays["params"], expected)
    finally:
        service.stop()
        thread.join(timeout=30)
    assert not thread.is_alive()
    resumed = LearnerService(settings, bus_settings)
    assert resumed.resume() is not None and resumed.algorithm.version == CountingLearner.limit
    assert np.array_equal(resumed.algorithm.weights(), expected)
