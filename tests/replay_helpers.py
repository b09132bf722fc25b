"""Shared helpers of the replay tests: batches of transitions and a server process."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import processes

from seasnake.common.keys import Keys
from seasnake.services.replay.client import ReplayClient


def transition_arrays(count: int = 256, obs_dim: int = 7, tag: float = 0.0) -> dict:
    """A valid batch; ``tag`` is written into every reward so a batch can be recognised."""
    rng = np.random.default_rng(int(tag * 1000) % 2**32)
    return {
        "obs": rng.standard_normal((count, obs_dim)).astype(np.float32),
        "action": rng.integers(0, 9, size=count).astype(np.int64),
        "reward": np.full(count, tag, dtype=np.float32),
        "next_obs": rng.standard_normal((count, obs_dim)).astype(np.float32),
        "terminated": np.zeros(count, dtype=bool),
        "truncated": np.zeros(count, dtype=bool),
    }


def server_args(data_dir: Path, *extra: str) -> list[str]:
    return ["-m", "seasnake.services.replay", "--data-dir", str(data_dir), *extra]


def start_server(bus_env: dict, data_dir: Path, *extra: str):
    """Start ``python -m seasnake.services.replay`` on ``data_dir`` (the caller stops it)."""
    return processes.start(server_args(data_dir, *extra), env=bus_env)


@contextlib.contextmanager
def running_server(bus_env: dict, data_dir: Path, *extra: str, expect_exit: int = 0) -> Iterator:
    """A replay server process around a block; the test fails if it crashed (an exit other
    than ``expect_exit``, 0 being a clean stop on SIGTERM), at shutdown too."""
    with processes.service(server_args(data_dir, *extra), bus_env, expect_exit=expect_exit) as proc:
        yield proc


def client(bus_session, namespace: str) -> ReplayClient:
    """A replay client on the test's namespace (10 s per request)."""
    return ReplayClient(bus_session, Keys(namespace), timeout=10.0)


def wait_status(replay: ReplayClient, condition, what: str, deadline_s: float = 30.0) -> dict:
    """Poll the replay status until ``condition(status)`` holds; return that status."""
    return processes.wait_status(replay.status, condition, what, deadline_s)
