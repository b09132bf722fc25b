"""Two Linux network namespaces joined by a veth pair, for cutting the network between an actor
and the router (the fault suite). Needs root and iproute2; everything is named ``secr...`` and
removed on exit, even when the test fails.

Only addresses inside the namespaces this creates are used (10.213.N.1 and .2 on the veth pair);
the host's own interfaces are not touched. The router's namespace also gets a Unix socket
endpoint, which is how processes of the host's namespace (the test, learner, replay) reach it.
"""

from __future__ import annotations

import contextlib
import os
import secrets
import signal
import subprocess
from collections.abc import Iterator
from dataclasses import dataclass


def _ip(*args: str) -> None:
    subprocess.run(["ip", *args], check=True, capture_output=True, timeout=30)


@dataclass(frozen=True)
class VethPair:
    router_ns: str
    actor_ns: str
    router_dev: str
    actor_dev: str
    router_ip: str
    actor_ip: str

    def exec_prefix(self, ns: str) -> list[str]:
        """Argv prefix that runs a command inside namespace ``ns``."""
        return ["ip", "netns", "exec", ns]

    def cut(self) -> None:
        """Take the actor's end of the link down: packets vanish, no reset reaches anyone."""
        _ip("-n", self.actor_ns, "link", "set", self.actor_dev, "down")

    def restore(self) -> None:
        _ip("-n", self.actor_ns, "link", "set", self.actor_dev, "up")


def _kill_namespace_processes(ns: str) -> None:
    found = subprocess.run(["ip", "netns", "pids", ns], capture_output=True, text=True, timeout=30)
    for pid in found.stdout.split():
        with contextlib.suppress(ProcessLookupError, ValueError):
            os.kill(int(pid), signal.SIGKILL)


@contextlib.contextmanager
def veth_pair() -> Iterator[VethPair]:
    tag = secrets.token_hex(3)
    subnet = int(tag[:2], 16)
    pair = VethPair(
        router_ns=f"secrR{tag}",
        actor_ns=f"secrA{tag}",
        router_dev=f"secr{tag}r",
        actor_dev=f"secr{tag}a",
        router_ip=f"10.213.{subnet}.1",
        actor_ip=f"10.213.{subnet}.2",
    )
    try:
        _ip("netns", "add", pair.router_ns)
        _ip("netns", "add", pair.actor_ns)
        _ip("link", "add", pair.router_dev, "type", "veth", "peer", "name", pair.actor_dev)
        for ns, dev, address in (
            (pair.router_ns, pair.router_dev, pair.router_ip),
            (pair.actor_ns, pair.actor_dev, pair.actor_ip),
        ):
            _ip("link", "set", dev, "netns", ns)
            _ip("-n", ns, "addr", "add", f"{address}/30", "dev", dev)
            _ip("-n", ns, "link", "set", dev, "up")
            _ip("-n", ns, "link", "set", "lo", "up")
        yield pair
    finally:
        for ns in (pair.actor_ns, pair.router_ns):
            _kill_namespace_processes(ns)
            with contextlib.suppress(subprocess.CalledProcessError):
                _ip("netns", "del", ns)  # takes its end of the veth pair (and so both) with it
        with contextlib.suppress(subprocess.CalledProcessError):
            _ip("link", "del", pair.router_dev)  # only if it never moved into a namespace
