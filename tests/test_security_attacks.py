"""Issue 11's attacks, repeated against a secure session started as `seasnake up -p cartpole` does

A *stranger* (no certificate, or one from another authority) does not get a connection at all.
Each attack is then repeated by holders of valid credentials that lack the role for it: a
hostile actor (the session's spare ``guest-2`` identity) and a ``reader``. Nothing forged may be
applied, stored or shown; every process stays up (same pids, no restarts) and the learner keeps
advancing. (With valid credentials an extra actor joins from another shell:
``test_session_cartpole.py`` does that on its secure session, with the ``guest-1`` identity.)

Attacks whose defence is in the services' input handling (a deep-nesting header accepted by the
ACL, a flood of valid inserts, out-of-bounds observations from an actor allowed to insert) are
covered by the input-robustness tests; here they are refused by the ACL before any service sees
them.
"""

from __future__ import annotations

import json
import signal
import struct
import subprocess
import sys
import uuid
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
import zenoh
from conftest import free_port
from processes import start, stop, wait_until
from session_helpers import port_open, processes_with_env

from seasnake.cli.status import fetch_status
from seasnake.common.bus import open_session, query_bytes, query_json
from seasnake.common.bus_settings import BusSettings
from seasnake.common.codec import decode, encode
from seasnake.common.credentials import make_credentials
from seasnake.common.keys import Keys
from seasnake.common.messages.learner import GradientPacket, WeightsMessage
from seasnake.common.messages.replay import InsertAck, TransitionBatch, TransitionRequest
from seasnake.common.model import ModelSpec
from seasnake.services.replay.ingest_request import REFUSED as INGEST_REFUSED

BLOCK = {"congestion_control": zenoh.CongestionControl.BLOCK}
HOSTILE = "guest-2"  # a spare actor identity of the session, used as a hostile actor
REFUSED_WAIT_S = 1.0  # how long a get waits for an answer that must not come
FUTURE = 10**9


@dataclass
class Session:
    endpoint: str
    namespace: str
    keys: Keys
    credentials: Path
    up: object
    output: Path
    pids: list[int]
    reader: zenoh.Session
    started_version: int
    learner_id: str

    def open_as(self, name: str) -> zenoh.Session:
        return open_session(self.bus(name))

    def bus(self, name: str) -> BusSettings:
        return BusSettings(
            zenoh_connect=[self.endpoint],
            namespace=self.namespace,
            credentials=self.credentials / name,
        )

    def status(self) -> dict:
        doc = wait_until(
            lambda: query_json(self.reader, self.keys.learner_status, 2.0), 30, what="status"
        )
        return doc

    def barrier(self, session: zenoh.Session) -> None:
        """What ``session`` sent before has reached the learner once the learner answers it."""
        wait_until(
            lambda: query_bytes(session, self.keys.learner_status, timeout=5.0), 30, what="barrier"
        )


def _alive(status: dict) -> set[str]:
    return {a["id"] for a in status.get("actors", []) if a.get("alive")}


@pytest.fixture(scope="module")
def session(tmp_path_factory) -> Iterator[Session]:
    run = tmp_path_factory.mktemp("attacked")
    namespace = f"t{uuid.uuid4().hex[:10]}"
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    output = run / "up.out"
    with output.open("wb") as out:
        up = start(
            ["-m", "seasnake.cli.app", "up", "-p", "cartpole", "--listen", endpoint,
             "--run-dir", str(run), "--duration", "900", "--namespace", namespace,
             # its bursts (200 forged frames back to back) test the ACL and the learner's
             # checks; the router's rate limit would drop most: test_security_rate_limit.py
             "--max-gradient-rate", "0"],
            stdout=out,
        )  # fmt: skip
    reader = None
    try:
        wait_until(lambda: port_open(endpoint) or up.poll() is not None, 180, what="the router")
        assert up.poll() is None, output.read_text()
        credentials = run / "credentials"
        tls = endpoint.replace("tcp/", "tls/")
        reader = open_session(
            BusSettings(
                zenoh_connect=[tls], namespace=namespace, credentials=credentials / "reader"
            )
        )
        keys = Keys(namespace)
        status = wait_until(
            lambda: (s := query_json(reader, keys.learner_status, 1.0))
            and {"actor-1", "actor-2"} <= _alive(s) and s["version"] > 0 and s,
            120, interval_s=0.3, what="the learner training with the 2 compose actors",
        )  # fmt: skip
        wait_until(lambda: query_json(reader, keys.replay_status, 1.0), 60, what="replay")
        pids = sorted(processes_with_env("SEASNAKE_NAMESPACE", namespace))
        assert len(pids) == 4, pids  # learner, replay, 2 actors
        yield Session(
            endpoint=tls, namespace=namespace, keys=keys, credentials=credentials, up=up,
            output=output, pids=pids, reader=reader, started_version=status["version"],
            learner_id=status["learner_id"],
        )  # fmt: skip
    finally:
        if reader is not None:
            reader.close()
        stop(up, sig=signal.SIGTERM, timeout=90)
        if up.poll() is None:
            stop(up, sig=signal.SIGKILL)


def test_a_stranger_cannot_connect(session: Session, tmp_path: Path) -> None:
    port = session.endpoint.rsplit(":", 1)[1]
    with pytest.raises(zenoh.ZError):  # the plain Zenoh client of the issue: no tcp listener
        open_session(BusSettings(zenoh_connect=[f"tcp/127.0.0.1:{port}"]))
    bare = zenoh.Config()  # TLS trusting the router, without a client certificate
    bare.insert_json5("mode", '"client"')
    bare.insert_json5("scouting/multicast/enabled", "false")
    bare.insert_json5("connect/endpoints", json.dumps([session.endpoint]))
    ca = str(session.credentials / "reader" / "ca.pem")
    bare.insert_json5("transport/link/tls/root_ca_certificate", json.dumps(ca))
    with pytest.raises(zenoh.ZError):
        zenoh.open(bare)
    make_credentials(tmp_path / "foreign", actors=[])  # a "learner" of another authority
    impostor = tmp_path / "foreign" / "learner"
    (impostor / "ca.pem").write_bytes((session.credentials / "reader" / "ca.pem").read_bytes())
    with pytest.raises(zenoh.ZError):
        open_session(BusSettings(zenoh_connect=[session.endpoint], credentials=impostor))


def test_weights_from_the_future_are_not_adopted(session: Session) -> None:
    """Attack 1: a weights frame with the real learner_id, version 10^9, all-zero parameters."""
    before = session.status()
    seen: list[int] = []

    def on_weights(sample: zenoh.Sample) -> None:
        header, _ = decode(sample.payload.to_bytes(), WeightsMessage)
        seen.append(header.version)

    # a session of its own: Zenoh hands a session's own puts to its own subscribers directly
    observer = session.open_as("reader")
    sub = observer.declare_subscriber(session.keys.learner_weights, on_weights)
    forged = encode(
        WeightsMessage(
            version=FUTURE, model=ModelSpec(**before["model"]), learner_id=before["learner_id"]
        ),
        {"params": np.zeros(before["num_params"], np.float32)},
    )
    hostile = session.open_as(HOSTILE)
    try:
        for attacker in (hostile, session.reader):
            for _ in range(5):
                attacker.put(session.keys.learner_weights, forged, **BLOCK)
            session.barrier(attacker)
        # the actors keep training on the real weights: both keep getting gradients applied
        applied = {a["id"]: a["applied"] for a in before["actors"]}
        after = wait_until(
            lambda: (s := session.status())["version"] >= before["version"] + 100
            and all(
                a["applied"] > applied.get(a["id"], 0) + 20
                for a in s["actors"] if a["id"] in ("actor-1", "actor-2")
            ) and s,
            180, interval_s=0.5, what="both actors' gradients applied after the attack",
        )  # fmt: skip
    finally:
        hostile.close()
        sub.undeclare()
        observer.close()
    assert seen and max(seen) < FUTURE
    assert after["gradients"]["rejected"].get("future_version", 0) == 0


def test_forged_gradients_are_refused(session: Session) -> None:
    """Attack 2: 200 finite gradients of norm 9e5 from a made-up actor id with forged figures."""
    before = session.status()
    n = before["num_params"]
    grad = np.full(n, 9e5 / np.sqrt(n), np.float32)

    def forged(seq: int) -> bytes:
        packet = GradientPacket(
            actor_id="made-up", seq=seq, weights_version=before["version"], env_steps=10**6,
            episodes=1, episode_returns=[1e9],
        )  # fmt: skip
        return encode(packet, {"grad": grad})

    hostile = session.open_as(HOSTILE)
    try:
        for seq in range(200):  # on the made-up id's key: refused by the ACL
            hostile.put(session.keys.learner_gradients_from("made-up"), forged(seq), **BLOCK)
        for seq in range(200):  # on its own key, claiming the made-up id: identity_mismatch
            hostile.put(session.keys.learner_gradients_from(HOSTILE), forged(seq), **BLOCK)
        for seq in range(50):  # a reader may not put gradients at all
            session.reader.put(session.keys.learner_gradients_from("reader"), forged(seq), **BLOCK)
        for attacker in (hostile, session.reader):
            session.barrier(attacker)
        mismatched = before["gradients"]["rejected"].get("identity_mismatch", 0) + 200
        after = wait_until(
            lambda: (s := session.status())["gradients"]["rejected"].get("identity_mismatch") ==
            mismatched and s,
            60, interval_s=0.3, what="the 200 mismatched packets counted",
        )  # fmt: skip
    finally:
        hostile.close()
    ids = {a["id"] for a in after["actors"]}
    assert not ids & {"made-up", "reader", HOSTILE}
    assert after["env_steps"] - before["env_steps"] < 10**7  # 200 x 10^6 were forged
    assert after["mean_episode_return"] is None or after["mean_episode_return"] <= 500
    wait_until(
        lambda: session.status()["version"] > after["version"], 120, what="the learner advancing"
    )


def _transitions(actor_id: str, value: float) -> bytes:
    b = 4
    arrays = {
        "obs": np.full((b, 4), value, np.float32), "next_obs": np.full((b, 4), value, np.float32),
        "action": np.zeros(b, np.int64), "reward": np.full(b, 3e38, np.float32),
        "terminated": np.zeros(b, bool), "truncated": np.zeros(b, bool),
    }  # fmt: skip
    return encode(TransitionBatch(actor_id=actor_id, seq=1, env_id="forged-env"), arrays)


def test_forged_transitions_are_not_stored(session: Session) -> None:
    """Attack 3: transitions with observations 1e30 and rewards 3e38."""
    keys = session.keys
    hostile = session.open_as(HOSTILE)
    try:
        refused = [
            (hostile, keys.replay_insert_from("made-up"), _transitions("made-up", 1e30)),
            (session.reader, keys.replay_insert_from("reader"), _transitions("reader", 1e30)),
        ]
        for attacker, key, frame in refused:
            assert query_bytes(attacker, key, frame, timeout=REFUSED_WAIT_S) == [], key
        hostile.put(keys.replay_stream_from("made-up"), _transitions("made-up", 1e30), **BLOCK)
        session.reader.put(keys.replay_stream_from("reader"), _transitions("reader", 1e30), **BLOCK)
        # on its own key but claiming another actor's id: rejected by replay
        replies = query_bytes(
            hostile, keys.replay_insert_from(HOSTILE), _transitions("actor-1", 1e30), timeout=30.0
        )
        assert len(replies) == 1
        ack, _ = decode(replies[0], InsertAck)
        assert (ack.status, ack.reason) == ("rejected", "identity_mismatch")
    finally:
        hostile.close()
    request = encode(TransitionRequest(count=1, env_id="forged-env"))
    reply = query_bytes(session.reader, keys.replay_sample_transitions, request, timeout=30.0)
    assert len(reply) == 1
    header, arrays = decode(reply[0], TransitionBatch)
    assert header.error and not arrays  # nothing of "forged-env" was stored


def test_forged_status_answers_are_not_shown(session: Session) -> None:
    """Attack 4: a queryable on learner/status (and replay/status) answering forged figures."""
    keys = session.keys
    fake = json.dumps({"version": FUTURE, "actors": 99, "learner_id": "forged"}).encode()
    hostile, other_reader = session.open_as(HOSTILE), session.open_as("reader")
    fakes = [
        attacker.declare_queryable(key, lambda q: q.reply(q.key_expr, fake))
        for attacker in (hostile, other_reader)
        for key in (keys.learner_status, keys.replay_status)
    ]
    try:
        for attacker in (hostile, other_reader):
            session.barrier(attacker)
        for _ in range(5):
            found = fetch_status(session.reader, session.namespace, timeout=5.0)
            assert found["learner"]["learner_id"] == session.learner_id
            assert found["learner"]["version"] < FUTURE
            assert isinstance(found["replay"], dict) and found["replay"].get("service") == "replay"
        result = subprocess.run(
            [sys.executable, "-m", "seasnake.cli.app", "status", "--json", "--connect",
             session.endpoint, "--namespace", session.namespace, "--credentials",
             str(session.credentials / "reader")],
            capture_output=True, text=True, timeout=120,
        )  # fmt: skip
        assert result.returncode == 0, result.stdout + result.stderr
        assert json.loads(result.stdout)["learner"]["learner_id"] == session.learner_id
    finally:
        for declaration in fakes:
            declaration.undeclare()
        hostile.close()
        other_reader.close()


def test_ingest_and_deep_nesting_from_non_operators_are_refused(session: Session) -> None:
    """Attacks 5-7: replay/ingest with {"paths": "/etc"}, and a header of 100,000 nested
    brackets on learner/weights and replay/trials."""
    keys = session.keys
    etc = json.dumps({"paths": "/etc"}).encode()
    header = b"[" * 100_000 + b"]" * 100_000
    nested = b"SSNK" + bytes([1]) + struct.pack("<I", len(header)) + header
    hostile = session.open_as(HOSTILE)
    try:
        for attacker in (hostile, session.reader):
            assert query_bytes(attacker, keys.replay_ingest, etc, timeout=REFUSED_WAIT_S) == []
            attacker.put(keys.learner_weights, nested, **BLOCK)
            session.barrier(attacker)
        trials = keys.replay_trials_from("reader")
        assert query_bytes(session.reader, trials, nested, timeout=REFUSED_WAIT_S) == []
        # the ingest worker still answers the operator (and, ingest by path being off without
        # an import root, refuses the file without saying whether it exists)
        operator = session.open_as("operator")
        try:
            request = b'{"paths": ["/etc/passwd"]}'
            answer = query_bytes(operator, keys.replay_ingest, request, timeout=60.0)
        finally:
            operator.close()
    finally:
        hostile.close()
    assert len(answer) == 1
    reply = json.loads(answer[0])
    assert reply["files"] == 0 and reply["stored"] == []
    assert reply["errors"] == [f"/etc/passwd: {INGEST_REFUSED}"]


def test_every_process_stayed_up_and_the_learner_kept_advancing(session: Session) -> None:
    before = session.status()["version"]
    wait_until(
        lambda: session.status()["version"] >= before + 50, 120, what="the learner advancing"
    )
    assert session.up.poll() is None
    assert sorted(processes_with_env("SEASNAKE_NAMESPACE", session.namespace)) == session.pids
    output = session.output.read_text()
    assert "exited" not in output and "actors 99" not in output, output
    for log in (session.credentials.parent / "logs").glob("*.log"):
        assert "Traceback" not in log.read_text(), log
    assert session.status()["version"] > session.started_version
