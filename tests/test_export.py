"""``seasnake export``: the ONNX and TorchScript files give the same probabilities and greedy
actions as the checkpoint loaded by ``load_policy``, on 1,000 states."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import onnxruntime
import pytest
import torch

from seasnake.common.checkpoints import checkpoint_name, load_policy, save_checkpoint
from seasnake.common.model import ActorCritic, window_policy_spec


def _checkpoint(folder: Path) -> Path:
    torch.manual_seed(11)
    model = ActorCritic(window_policy_spec())
    with torch.no_grad():  # sharper than a fresh network's near-uniform softmax
        for parameter in model.parameters():
            parameter.mul_(3.0)
    return save_checkpoint(
        folder / checkpoint_name(1234), model=model, optimizer=None, version=1234
    )


def _states() -> np.ndarray:
    return np.random.default_rng(5).normal(0.0, 2.0, size=(1000, 7)).astype(np.float32)


def _export(checkpoint: Path, fmt: str, out: Path) -> str:
    result = subprocess.run(
        [sys.executable, "-m", "seasnake.cli.app", "export", str(checkpoint.parent),
         "--format", fmt, "--out", str(out)],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    assert out.is_file()
    return result.stdout


@pytest.mark.parametrize("fmt", ["onnx", "torchscript"])
def test_export_gives_load_policys_probabilities_and_greedy_actions(
    tmp_path: Path, fmt: str
) -> None:
    checkpoint = _checkpoint(tmp_path / "checkpoints")
    out = tmp_path / f"policy.{fmt}"
    shown = _export(checkpoint, fmt, out)
    assert "outputs probs, logits, action" in shown and "(batch, 7)" in shown
    policy = load_policy(checkpoint)
    states = _states()
    with torch.no_grad():
        dist, _ = policy(torch.as_tensor(states))
    expected_probs, expected_logits = dist.probs.numpy(), dist.logits.numpy()
    expected_actions = policy.act(states, greedy=True)  # what seasnake eval runs
    if fmt == "onnx":
        session = onnxruntime.InferenceSession(str(out), providers=["CPUExecutionProvider"])
        assert [i.name for i in session.get_inputs()] == ["obs"]
        probs, logits, actions = session.run(None, {"obs": states})
    else:
        module = torch.jit.load(str(out))
        with torch.no_grad():
            probs, logits, actions = (t.numpy() for t in module(torch.as_tensor(states)))
    assert probs.shape == (1000, 9) and actions.shape == (1000,)
    # float32 through two runtimes: onnxruntime 1.32 differs from torch by up to 3e-6 in a
    # probability (fused kernels, another summation order); far below any action's margin
    np.testing.assert_allclose(probs, expected_probs, rtol=0, atol=1e-5)
    np.testing.assert_allclose(logits, expected_logits, rtol=1e-5, atol=1e-5)
    np.testing.assert_array_equal(actions, expected_actions)
    assert len(set(actions.tolist())) > 1  # the states reach more than one action
    # One observation of the snake is a batch of its 6 window rows.
    window_obs = states[:6]
    if fmt == "onnx":
        (row_actions,) = session.run(["action"], {"obs": window_obs})
    else:
        row_actions = module(torch.as_tensor(window_obs))[2].numpy()
    np.testing.assert_array_equal(row_actions, policy.act(window_obs, greedy=True))


def test_export_refuses_a_missing_checkpoint_and_a_bad_format(tmp_path: Path) -> None:
    for args, message in (
        ([str(tmp_path / "nope.pt")], "no such checkpoint"),
        ([str(tmp_path), "--format", "tflite"], "choose onnx or torchscript"),
        ([str(tmp_path)], "no learner-*.pt checkpoint"),
    ):
        result = subprocess.run(
            [sys.executable, "-m", "seasnake.cli.app", "export", *args],
            capture_output=True, text=True, timeout=60,
        )  # fmt: skip
        assert result.returncode == 2, args
        assert message in result.stderr, (args, result.stderr)


def test_continuous_policies_export_their_greedy_action(tmp_path: Path) -> None:
    """A Gaussian ActorCritic exports its clipped mean, a DDPG/TD3 actor its output: the
    actions ``act(obs, greedy=True)`` gives, on 1,000 states."""
    from gymnasium import spaces

    from seasnake.common.deterministic_actor import DeterministicActor, deterministic_spec
    from seasnake.common.export import export_policy
    from seasnake.common.model import ModelSpec

    observation = spaces.Box(-10, 10, shape=(5,))
    action = spaces.Box(-0.5, 0.5, shape=(2,))
    torch.manual_seed(4)
    networks = [
        ActorCritic(ModelSpec.from_spaces(observation, action)),
        DeterministicActor(deterministic_spec(observation, action, (32, 32))),
    ]
    with torch.no_grad():  # a mean that goes past the bounds, so the clip is exercised
        for parameter in networks[0].actor.parameters():
            parameter.mul_(4.0)
    states = np.random.default_rng(6).normal(0.0, 3.0, size=(1000, 5)).astype(np.float32)
    for k, network in enumerate(networks):
        network.eval()
        expected = np.stack([network.act(s, greedy=True) for s in states])
        out = tmp_path / f"net{k}.onnx"
        assert export_policy(network, out, "onnx") == ["action"]
        session = onnxruntime.InferenceSession(str(out), providers=["CPUExecutionProvider"])
        (actions,) = session.run(None, {"obs": states})
        np.testing.assert_allclose(actions, expected, rtol=0, atol=1e-5)  # float32 sums
        assert actions.min() >= -0.5 and actions.max() <= 0.5
        if k == 0:
            assert (np.abs(actions) == 0.5).any()  # the mean went past the bounds: clipped
