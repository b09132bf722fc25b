"""An insider of a secure session (issue 25): a holder of guest credentials pushing valid
gradients under its own identity. Shared by ``tests/test_security_insiders.py`` and
``bench/bench_insiders.py``."""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import time
import uuid
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import zenoh
from processes import free_port, start, stop, wait_until
from session_helpers import port_open

from seasnake.common.bus import open_session, query_bytes, query_json
from seasnake.common.bus_settings import BusSettings
from seasnake.common.codec import decode, encode
from seasnake.common.keys import Keys
from seasnake.common.messages.learner import GradientPacket, WeightsMessage

BLOCK = {"congestion_control": zenoh.CongestionControl.BLOCK}
DROP = {"congestion_control": zenoh.CongestionControl.DROP}
HONEST = ("actor-1", "actor-2")


@dataclass
class Session:
    """A running ``seasnake up`` session seen through the ``reader`` identity."""

    run: Path
    endpoint: str
    namespace: str
    keys: Keys
    credentials: Path
    up: subprocess.Popen
    reader: zenoh.Session

    def open_as(self, name: str) -> zenoh.Session:
        return open_session(
            BusSettings(
                zenoh_connect=[self.endpoint],
                namespace=self.namespace,
                credentials=self.credentials / name,
            )
        )

    def status(self) -> dict:
        return wait_until(
            lambda: query_json(self.reader, self.keys.learner_status, 2.0), 60, what="status"
        )

    def replay(self) -> dict:
        return wait_until(
            lambda: query_json(self.reader, self.keys.replay_status, 2.0), 60, what="replay"
        )

    def barrier(self, session: zenoh.Session) -> None:
        wait_until(
            lambda: query_bytes(session, self.keys.learner_status, timeout=5.0), 30, what="barrier"
        )

    def close(self) -> None:
        self.reader.close()
        stop(self.up, sig=signal.SIGTERM, timeout=90)
        if self.up.poll() is None:
            stop(self.up, sig=signal.SIGKILL)


def up_session(
    run: Path, output: Path, env: dict[str, str] | None = None, min_version: int = 50
) -> Session:
    """``seasnake up -p cartpole`` (secure default) in ``run``, once both actors train."""
    namespace = f"t{uuid.uuid4().hex[:10]}"
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    with output.open("wb") as out:
        up = start(
            ["-m", "seasnake.cli.app", "up", "-p", "cartpole", "--listen", endpoint,
             "--run-dir", str(run), "--duration", "3000", "--namespace", namespace],
            stdout=out, env={**os.environ, **(env or {})},
        )  # fmt: skip
    reader = None
    try:
        wait_until(lambda: port_open(endpoint) or up.poll() is not None, 120, what="the router")
        assert up.poll() is None, output.read_text()
        tls = endpoint.replace("tcp/", "tls/")
        credentials = run / "credentials"
        reader = open_session(
            BusSettings(
                zenoh_connect=[tls], namespace=namespace, credentials=credentials / "reader"
            )
        )
        keys = Keys(namespace)
        wait_until(
            lambda: (s := query_json(reader, keys.learner_status, 1.0))
            and set(HONEST) <= {a["id"] for a in s["actors"] if a["alive"]}
            and s["version"] >= min_version and s,
            300, interval_s=0.3, what="the learner training with the 2 compose actors",
        )  # fmt: skip
        wait_until(lambda: query_json(reader, keys.replay_status, 1.0), 120, what="replay")
        return Session(run, tls, namespace, keys, credentials, up, reader)
    except BaseException:
        if reader is not None:
            reader.close()
        stop(up, sig=signal.SIGTERM, timeout=90)
        raise


class Versions:
    """The newest weights version a session has seen (gradients are computed "on" it)."""

    def __init__(self, session: zenoh.Session, keys: Keys) -> None:
        self.version = 0
        self._sub = session.declare_subscriber(keys.learner_weights, self._on)

    def _on(self, sample: zenoh.Sample) -> None:
        with contextlib.suppress(Exception):
            header, _ = decode(sample.payload.to_bytes(), WeightsMessage)
            self.version = max(self.version, header.version)

    def close(self) -> None:
        self._sub.undeclare()


def gradient(actor: str, seq: int, version: int, grad: np.ndarray, **fields) -> bytes:
    packet = GradientPacket(actor_id=actor, seq=seq, weights_version=version, **fields)
    return encode(packet, {"grad": grad})


def push_gradients(
    session: Session,
    name: str,
    stop_at: float,
    rate: float | None,
    norm: float,
    sent: list[int],
    fixed: bool = False,
) -> None:
    """``name`` pushes valid gradients of ``norm`` (0: zeros) at ``rate`` per second (None: as
    fast as it can, dropped when congested) until ``stop_at``; appends the count to ``sent``.
    Random directions, or with ``fixed`` one random direction every time (a bias, like the
    gradient of ``-log pi(a=0)``)."""
    bus = session.open_as(name)
    versions = Versions(bus, session.keys)
    key = session.keys.learner_gradients_from(name)
    rng = np.random.default_rng(int.from_bytes(name.encode(), "little") % 2**32)
    n = session.status()["num_params"]
    zero = np.zeros(n, np.float32)
    seq = first = 20_000 + int(time.time() * 1000) % 10**9  # new seqs in every call
    try:
        wait_until(lambda: versions.version > 0, 120, what=f"{name} seeing weights")
        start_at = time.monotonic()
        while (now := time.monotonic()) < stop_at:
            if rate is not None and seq - first >= (now - start_at) * rate:
                time.sleep(0.002)  # pacing the attack, not waiting for a result
                continue
            if norm and (not fixed or seq == first):
                grad = rng.standard_normal(n).astype(np.float32)
                grad *= np.float32(norm / np.linalg.norm(grad))
            elif not norm:
                grad = zero
            frame = gradient(name, seq, versions.version, grad, env_steps=5)
            bus.put(key, frame, **(BLOCK if rate is not None else DROP))
            seq += 1
    finally:
        sent.append(seq - first)
        versions.close()
        bus.close()


def applied(status: dict) -> dict[str, int]:
    return {a["id"]: a["applied"] for a in status["actors"]}


def by_id(status: dict) -> dict[str, dict]:
    return {a["id"]: a for a in status["actors"]}
