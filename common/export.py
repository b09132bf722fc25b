"""Export a trained policy to ONNX or TorchScript, for tools and robots without seasnake.

The exported graph is the whole network's own forward path (:class:`ExportedPolicy` calls the
model, never one of its parts), so whatever the model does to an observation before its layers
(input standardisation, for example) is in the file too. Input ``obs``: float32 ``(batch,
obs_dim)``; for a per-row policy (the snake's windows) one row per window state, so the 6 rows of
an observation are a batch of 6. Outputs:

- discrete actions (``ActorCritic``): ``probs`` ``(batch, n_actions)`` (the policy's softmax),
  ``logits`` (the normalised log-probabilities) and ``action`` (int64, the greedy argmax);
- continuous actions (``ActorCritic``): ``action``, the Gaussian's mean clipped to the action
  bounds; the replay learner's deterministic actor: ``action``, its output.

``action`` is the *greedy* action: what ``seasnake eval`` and the end-of-session summary of
``seasnake up`` use (``policy.act(obs, greedy=True)``). Training actors sample from ``probs``
instead (``policy.act(obs)``, ``greedy=False``); to sample from the export, draw from ``probs``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Literal

import torch
from torch import nn

from seasnake.common.deterministic_actor import DeterministicActor
from seasnake.common.model import ActorCritic

Format = Literal["onnx", "torchscript"]
FORMATS: tuple[str, ...] = ("onnx", "torchscript")
#: ONNX opset of the export (onnxruntime >= 1.17 runs it).
OPSET = 17


class ExportedPolicy(nn.Module):
    """The greedy view of a trained network: ``obs -> (probs, logits, action)`` for discrete
    actions, ``obs -> action`` for continuous ones (see the module docstring)."""

    low: torch.Tensor  # buffers (register_buffer)
    high: torch.Tensor

    def __init__(self, model: ActorCritic | DeterministicActor) -> None:
        super().__init__()
        self.model = model
        spec = model.spec
        self.discrete = isinstance(model, ActorCritic) and spec.action_kind == "discrete"
        low, high = spec.action_low, spec.action_high
        self.register_buffer("low", torch.tensor(low or [], dtype=torch.float32))
        self.register_buffer("high", torch.tensor(high or [], dtype=torch.float32))
        self.bounded = bool(low)

    def output_names(self) -> list[str]:
        return ["probs", "logits", "action"] if self.discrete else ["action"]

    def forward(self, obs: torch.Tensor) -> tuple[torch.Tensor, ...]:
        if isinstance(self.model, DeterministicActor):
            return (self.model(obs),)
        dist, _ = self.model(obs)  # the model's whole forward path, whatever it does
        if self.discrete:
            probs = dist.probs
            return probs, dist.logits, probs.argmax(-1)
        action = dist.mean
        if self.bounded:
            action = torch.minimum(torch.maximum(action, self.low), self.high)
        return (action,)


def _validation_off() -> bool:
    """Distribution argument checks are Python branches on tensor values; a trace must not hold
    them. Returns the previous default so it can be restored."""
    previous = torch.distributions.Distribution._validate_args
    torch.distributions.Distribution.set_default_validate_args(False)
    return previous


def export_policy(
    model: ActorCritic | DeterministicActor, out: Path | str, fmt: Format = "onnx"
) -> list[str]:
    """Write ``model``'s :class:`ExportedPolicy` to ``out``; returns its output names."""
    if fmt not in FORMATS:
        raise ValueError(f"format must be one of {', '.join(FORMATS)}, got {fmt!r}")
    out = Path(out)
    model.eval()
    wrapper = ExportedPolicy(model).eval()
    example = torch.zeros(2, model.spec.obs_dim, dtype=torch.float32)
    previous = _validation_off()
    try:
        with torch.no_grad():
            if fmt == "torchscript":
                traced = torch.jit.trace(wrapper, example, check_trace=False)
                traced.save(str(out))
            else:
                torch.onnx.export(
                    wrapper, (example,), str(out), input_names=["obs"],
                    output_names=wrapper.output_names(), opset_version=OPSET,
                    dynamic_axes={"obs": {0: "batch"}, **{n: {0: "batch"} for n in
                                  wrapper.output_names()}},
                    dynamo=False,
                )  # fmt: skip
    finally:
        torch.distributions.Distribution.set_default_validate_args(previous)
    return wrapper.output_names()
