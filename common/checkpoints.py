"""Learner checkpoints: atomic, ``torch.load(weights_only=True)``-safe files of plain values.

A checkpoint holds the model's spec (as a dict) and state dict, the optimizer's state dict, the
weights version and the learner's counters, so a restarted learner continues exactly where the
last checkpoint left it. Files are written to a temporary name, fsynced and renamed over the
target, so a crash (even ``kill -9``) leaves either the old file or the new one, never half a
file. Nothing is pickled beyond what ``weights_only`` loading accepts (tensors, numbers,
strings, lists, tuples and dicts), so loading a checkpoint never runs code.

Files are named ``learner-<version>.pt`` (zero-padded) so the newest is the highest version.
"""

from __future__ import annotations

import contextlib
import logging
import os
import pickle
import re
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import torch

from seasnake.common.deterministic_actor import DeterministicActor, build_policy
from seasnake.common.model import ActorCritic, ModelSpec

FORMAT = "seasnake-learner-checkpoint"
FORMAT_VERSION = 1
_NAME = re.compile(r"^learner-(\d+)\.pt$")
log = logging.getLogger(__name__)


class CheckpointError(ValueError):
    """A file that is not a loadable seasnake checkpoint (the message says which and why)."""


def checkpoint_name(version: int) -> str:
    """File name of the checkpoint of ``version`` (sorts by version)."""
    return f"learner-{version:012d}.pt"


def save_checkpoint(
    path: str | Path,
    *,
    model: ActorCritic,
    optimizer: torch.optim.Optimizer | Mapping[str, Any] | None,
    version: int,
    counters: Mapping[str, Any] | None = None,
) -> Path:
    """Write a checkpoint to ``path`` atomically (tmp file, fsync, rename); return ``path``.

    ``optimizer`` may be an optimizer or an already taken ``state_dict()``; ``counters`` must
    hold only plain values (numbers, strings, lists, dicts) so the file stays weights-only.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if isinstance(optimizer, torch.optim.Optimizer):
        optimizer_state: Mapping[str, Any] | None = optimizer.state_dict()
    else:
        optimizer_state = optimizer
    payload = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "version": int(version),
        "saved_at": time.time(),
        "model_spec": model.spec.model_dump(mode="json"),
        "model_state": {name: t.detach().clone() for name, t in model.state_dict().items()},
        "optimizer_state": dict(optimizer_state) if optimizer_state is not None else {},
        "counters": dict(counters or {}),
    }
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        with open(tmp, "wb") as handle:
            torch.save(payload, handle)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, path)
    finally:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
    _fsync_directory(path.parent)
    return path


def _fsync_directory(directory: Path) -> None:
    """Make the rename itself durable (a no-op where directories cannot be opened)."""
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError as exc:  # the file is complete; only its rename may not survive a power cut
        log.warning("fsync of checkpoint directory %s failed: %s", directory, exc)
    finally:
        os.close(fd)


def load_checkpoint(path: str | Path) -> dict[str, Any]:
    """Load and check a checkpoint (``weights_only=True``); raise :class:`CheckpointError`."""
    path = Path(path)
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except FileNotFoundError:
        raise CheckpointError(f"{path}: no such checkpoint") from None
    except (
        pickle.UnpicklingError,
        RuntimeError,
        OSError,
        EOFError,
        ValueError,
        KeyError,
        IndexError,  # the weights-only unpickler on a pickle stream that pops an empty stack
        TypeError,
        AttributeError,
    ) as exc:
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise CheckpointError(f"{path}: not a loadable checkpoint ({first})") from None
    if not isinstance(payload, dict) or payload.get("format") != FORMAT:
        raise CheckpointError(f"{path}: not a seasnake learner checkpoint")
    if payload.get("format_version") != FORMAT_VERSION:
        raise CheckpointError(
            f"{path}: checkpoint format version {payload.get('format_version')!r} "
            f"(this seasnake reads {FORMAT_VERSION})"
        )
    missing = [
        key
        for key in ("version", "model_spec", "model_state", "optimizer_state", "counters")
        if key not in payload
    ]
    if missing:
        raise CheckpointError(f"{path}: checkpoint lacks {', '.join(missing)}")
    return payload


def list_checkpoints(directory: str | Path) -> list[Path]:
    """Checkpoint files in ``directory``, oldest (lowest version) first."""
    directory = Path(directory)
    if not directory.is_dir():
        return []
    found = [(int(m.group(1)), p) for p in directory.iterdir() if (m := _NAME.match(p.name))]
    return [p for _, p in sorted(found)]


def latest_checkpoint(directory: str | Path) -> Path | None:
    """The newest checkpoint in ``directory`` (highest version), or ``None``."""
    files = list_checkpoints(directory)
    return files[-1] if files else None


def prune_checkpoints(directory: str | Path, keep: int) -> list[Path]:
    """Delete all but the newest ``keep`` checkpoints; return the deleted files."""
    files = list_checkpoints(directory)
    doomed = files[: max(0, len(files) - max(1, keep))]
    for path in doomed:
        with contextlib.suppress(FileNotFoundError):
            path.unlink()
    return doomed


def model_from_checkpoint(payload: Mapping[str, Any]) -> ActorCritic | DeterministicActor:
    """Rebuild the network stored in a loaded checkpoint (the replay learner's: its
    deterministic actor)."""
    try:
        model = build_policy(ModelSpec.model_validate(payload["model_spec"]))
        model.load_state_dict(payload["model_state"])
    except (ValueError, RuntimeError, KeyError, TypeError) as exc:
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise CheckpointError(f"checkpoint model does not load: {first}") from None
    model.eval()
    return model


def load_policy(path: str | Path) -> ActorCritic | DeterministicActor:
    """The trained network of a checkpoint file (or of the newest one in a directory); for a
    replay-learner (DDPG/TD3) checkpoint, its deterministic actor (``policy.act(obs)``).

    ``policy.act(obs, greedy=...)``: ``greedy=False`` (the default) *samples* from the policy,
    as the training actors do; ``greedy=True`` takes the most probable action (the mean for
    continuous actions), as ``seasnake eval`` (unless ``--sample``), the closing evaluation of
    ``seasnake up`` and ``seasnake export``'s ``action`` output do. Pass it explicitly."""
    path = Path(path)
    if path.is_dir():
        newest = latest_checkpoint(path)
        if newest is None:
            raise CheckpointError(f"{path}: no learner-*.pt checkpoint in this directory")
        path = newest
    return model_from_checkpoint(load_checkpoint(path))
