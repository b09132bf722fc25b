"""Helpers for the session tests: a bus view of a running session and an orphan check."""

from __future__ import annotations

import contextlib
import socket
import threading
from pathlib import Path

import zenoh

from seasnake.common.codec import FrameError, decode
from seasnake.common.messages.learner import GradientPacket


def processes_with_env(name: str, value: str) -> list[int]:
    """Pids of live processes whose environment has ``name=value`` (our orphan detector)."""
    needle = f"{name}={value}".encode()
    found = []
    for proc in Path("/proc").iterdir():
        if not proc.name.isdigit():
            continue
        with contextlib.suppress(OSError):
            if needle in (proc / "environ").read_bytes().split(b"\0"):
                stat = (proc / "stat").read_text()
                if stat.rsplit(")", 1)[1].split()[0] != "Z":
                    found.append(int(proc.name))
    return found


def port_open(endpoint: str) -> bool:
    host, port = endpoint.removeprefix("tcp/").rsplit(":", 1)
    with socket.socket() as sock:
        sock.settimeout(0.2)
        return sock.connect_ex((host, int(port))) == 0


class GradientLog:
    """Every gradient packet header of a namespace: env steps and episode returns over time."""

    def __init__(self, session: zenoh.Session, key: str) -> None:
        self._lock = threading.Lock()
        self.env_steps = 0
        self.returns: list[float] = []
        self.steps_at_episode: list[int] = []
        self.actors: set[str] = set()
        self._sub = session.declare_subscriber(key, self._on)

    def _on(self, sample: zenoh.Sample) -> None:
        try:
            packet, _ = decode(sample.payload.to_bytes(), GradientPacket)
        except FrameError:
            return
        with self._lock:
            self.env_steps += packet.env_steps
            self.actors.add(packet.actor_id)
            for value in packet.episode_returns:
                self.returns.append(value)
                self.steps_at_episode.append(self.env_steps)

    def first_reaching(self, mean_return: float, window: int = 20) -> int | None:
        """Env steps when the mean of ``window`` consecutive episodes first reached the goal."""
        with self._lock:
            for end in range(window, len(self.returns) + 1):
                if sum(self.returns[end - window : end]) / window >= mean_return:
                    return self.steps_at_episode[end - 1]
        return None

    def close(self) -> None:
        self._sub.undeclare()
