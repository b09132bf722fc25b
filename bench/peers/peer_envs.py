"""What every framework of the peer comparison shares: the environments, the episode log, the
process-tree memory and the result record.

Every framework trains on the same gymnasium ids. ``seasnake/SnakeWindows-v0`` (obs ``(6, 7)``,
``MultiDiscrete([9] * 6)``) is flattened to one agent for all windows (obs ``(42,)``, the same
``MultiDiscrete``) for the libraries whose models expect a vector: seasnake's env actor applies
its window policy to every row instead. :class:`EpisodeLog` appends each finished episode (wall
time, return, length) to a JSON-lines file of its own, so the learning curves of SB3 (whose
environment copies may live in subprocesses) and RLlib (env runners in Ray workers) are read the
same way. Only the standard library and gymnasium here: the project's ``.venv`` (seasnake's run,
the tests) imports this module too.
"""

from __future__ import annotations

import argparse
import json
import os
import time
import uuid
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

ENV_IDS = {"cartpole": "CartPole-v1", "snake": "seasnake/SnakeWindows-v0"}
#: episodes in the running mean of a learning curve (seasnake's session monitor uses 20 too)
CURVE_WINDOW = 20


class EpisodeLog(gym.Wrapper):
    """Appends ``{"t", "return", "length"}`` of every finished episode to its own file."""

    def __init__(self, env: gym.Env, log_dir: str | Path) -> None:
        super().__init__(env)
        self._path = Path(log_dir) / f"{os.getpid()}-{uuid.uuid4().hex[:8]}.jsonl"
        self._return = 0.0
        self._length = 0

    def reset(self, **kwargs: Any) -> tuple[Any, dict[str, Any]]:
        self._return, self._length = 0.0, 0
        return self.env.reset(**kwargs)

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        self._return += float(reward)
        self._length += 1
        if terminated or truncated:
            line = {"t": time.time(), "return": self._return, "length": self._length}
            with self._path.open("a") as out:
                out.write(json.dumps(line) + "\n")
        return obs, reward, terminated, truncated, info


def add_run_arguments(parser: argparse.ArgumentParser, *, seed: bool = True) -> None:
    """The options every framework's training script takes, so the runner calls them alike."""
    parser.add_argument("--env", choices=["cartpole", "snake"], required=True)
    parser.add_argument("--steps", type=int, required=True)
    parser.add_argument("--max-seconds", type=float, default=None, help="training wall cap")
    if seed:
        parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", required=True)


def make_env(key: str, log_dir: str | Path | None = None, flatten: bool = True) -> gym.Env:
    """The comparison's environment ``key`` (cartpole, snake), flattened, logging episodes."""
    env_id = ENV_IDS[key]
    if env_id.startswith("seasnake/"):
        import seasnake  # noqa: F401 - registers seasnake/* (an installed seasnake needs no import)
    env = gym.make(env_id)
    if flatten and len(env.observation_space.shape or ()) > 1:
        env = gym.wrappers.FlattenObservation(env)
    if log_dir is not None:
        env = EpisodeLog(env, log_dir)
    return env


def read_episodes(log_dir: str | Path) -> list[dict[str, float]]:
    """Every episode the :class:`EpisodeLog` files of ``log_dir`` hold, by finishing time."""
    episodes = []
    for path in Path(log_dir).glob("*.jsonl"):
        for line in path.read_text().splitlines():
            if line.strip():
                episodes.append(json.loads(line))
    return sorted(episodes, key=lambda e: e["t"])


def curve(episodes: list[dict[str, float]], train_start: float) -> dict[str, list[float]]:
    """Learning curve: seconds since training began, env steps of the finished episodes so
    far, running mean return of the last :data:`CURVE_WINDOW` episodes."""
    seconds, steps, mean = [], [], []
    total, returns = 0, []
    for episode in episodes:
        total += int(episode["length"])
        returns.append(float(episode["return"]))
        seconds.append(float(episode["t"]) - train_start)
        steps.append(float(total))
        mean.append(float(np.mean(returns[-CURVE_WINDOW:])))
    return {"seconds": seconds, "steps": steps, "mean_return": mean}


# ----------------------------------------------------------------------- process-tree memory


def _children() -> dict[int, list[int]]:
    tree: dict[int, list[int]] = {}
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
        except OSError:
            continue
        ppid = int(stat.rsplit(")", 1)[1].split()[1])  # the name may hold spaces or ')'
        tree.setdefault(ppid, []).append(int(entry.name))
    return tree


def process_tree(pid: int) -> list[int]:
    """``pid`` and all its descendants (Ray's raylet, GCS and workers; SB3's subprocesses)."""
    tree, found, todo = _children(), [], [pid]
    while todo:
        current = todo.pop()
        found.append(current)
        todo.extend(tree.get(current, []))
    return found


def tree_memory(pid: int) -> dict[str, float]:
    """Resident memory of a process tree: RSS summed (counts shared libraries once per
    process) and PSS summed (shares them out: the tree's real footprint), in MiB."""
    rss = pss = 0.0
    count = 0
    for member in process_tree(pid):
        try:
            text = Path(f"/proc/{member}/smaps_rollup").read_text()
        except OSError:
            continue
        fields = {}
        for line in text.splitlines()[1:]:
            parts = line.split()
            if len(parts) >= 2 and parts[1].isdigit():
                fields[parts[0].rstrip(":")] = int(parts[1])
        rss += fields.get("Rss", 0) / 1024
        pss += fields.get("Pss", 0) / 1024
        count += 1
    return {"rss_mib": round(rss, 1), "pss_mib": round(pss, 1), "processes": count}


def process_age(pid: int | None = None) -> float:
    """Seconds since ``pid`` (default: this process) started: start-up time includes the
    interpreter and the imports."""
    pid = pid or os.getpid()
    ticks = os.sysconf("SC_CLK_TCK")
    started = int(Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[19]) / ticks
    uptime = float(Path("/proc/uptime").read_text().split()[0])
    return uptime - started


def write_result(path: str | Path, result: dict[str, Any]) -> None:
    Path(path).write_text(json.dumps(result, indent=1))
