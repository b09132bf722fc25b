"""The router's authentication and access control, rule by rule (docs/security.md's table).

One real router with TLS + ACL in this process, and real client sessions holding each role's
credentials. A refused message never arrives; to know it *would* have arrived by now, each check
ends with a barrier: a get from the same client answered by the receiving session, which the
router forwards on the same links after the earlier message (Zenoh keeps per-link order).
"""

from __future__ import annotations

import json
import stat
import threading
from collections.abc import Iterator
from pathlib import Path

import pytest
import zenoh
from conftest import free_port
from processes import wait_until

from seasnake.common.bus import open_session, query_bytes, router_config, start_router
from seasnake.common.bus_settings import BusSettings
from seasnake.common.credentials import (
    CredentialsError,
    Manifest,
    load_identity,
    make_credentials,
)
from seasnake.common.keys import Keys

NS = "acl"
KEYS = Keys(NS)
BLOCK = {"congestion_control": zenoh.CongestionControl.BLOCK}
REFUSED_WAIT_S = 1.0  # how long a get waits for an answer that must not come


@pytest.fixture(scope="module")
def secure(tmp_path_factory) -> Iterator[tuple[Path, str]]:
    root = tmp_path_factory.mktemp("credentials")
    make_credentials(root, actors=["actor-a", "actor-b"])
    endpoint = f"tls/127.0.0.1:{free_port()}"
    router = start_router([endpoint], credentials=root, namespace=NS)
    try:
        yield root, endpoint
    finally:
        router.close()


class Sessions:
    """Client sessions by identity, closed at the end of a test."""

    def __init__(self, root: Path, endpoint: str) -> None:
        self.root, self.endpoint = root, endpoint
        self.opened: list[zenoh.Session] = []

    def __call__(self, name: str) -> zenoh.Session:
        bus = BusSettings(zenoh_connect=[self.endpoint], namespace=NS, credentials=self.root / name)
        session = open_session(bus)
        self.opened.append(session)
        return session

    def close(self) -> None:
        for session in reversed(self.opened):
            session.close()


@pytest.fixture
def as_(secure) -> Iterator[Sessions]:
    sessions = Sessions(*secure)
    try:
        yield sessions
    finally:
        sessions.close()


class Receiver:
    """What one session received, plus the status queryable used as the barrier."""

    def __init__(self, session: zenoh.Session, status_key: str) -> None:
        self.lock = threading.Lock()
        self.keys: list[str] = []
        self.session = session
        self.declared = [
            session.declare_queryable(status_key, lambda q: q.reply(q.key_expr, b"{}"))
        ]

    def record(self, sample: zenoh.Sample) -> None:
        with self.lock:
            self.keys.append(str(sample.key_expr))

    def subscribe(self, key: str) -> None:
        self.declared.append(self.session.declare_subscriber(key, self.record))

    def got(self) -> list[str]:
        with self.lock:
            return list(self.keys)


def barrier(session: zenoh.Session, status_key: str) -> None:
    """Everything ``session`` sent before has been routed once its status get is answered."""
    wait_until(lambda: query_bytes(session, status_key, timeout=5.0), 30, what="the barrier")


def test_a_stranger_cannot_connect(secure, tmp_path: Path) -> None:
    root, endpoint = secure
    port = endpoint.rsplit(":", 1)[1]
    with pytest.raises(zenoh.ZError):  # plain tcp: nothing listens for it
        open_session(BusSettings(zenoh_connect=[f"tcp/127.0.0.1:{port}"]))
    bare = zenoh.Config()  # TLS that trusts the router but has no client certificate
    bare.insert_json5("mode", '"client"')
    bare.insert_json5("scouting/multicast/enabled", "false")
    bare.insert_json5("connect/endpoints", json.dumps([endpoint]))
    bare.insert_json5("transport/link/tls/root_ca_certificate", json.dumps(str(root / "ca/ca.pem")))
    with pytest.raises(zenoh.ZError):
        zenoh.open(bare)
    # a certificate named "learner" from another authority: refused at the handshake
    make_credentials(tmp_path / "foreign", actors=[])
    foreign = tmp_path / "foreign" / "learner"
    (foreign / "ca.pem").write_bytes((root / "learner" / "ca.pem").read_bytes())  # trusts ours
    with pytest.raises(zenoh.ZError):
        open_session(BusSettings(zenoh_connect=[endpoint], credentials=foreign))


def test_only_an_actor_puts_gradients_and_only_under_its_own_identity(as_) -> None:
    learner = Receiver(as_("learner"), KEYS.learner_status)
    learner.subscribe(KEYS.learner_gradients)
    actor, reader, operator, replay = as_("actor-a"), as_("reader"), as_("operator"), as_("replay")
    actor.put(KEYS.learner_gradients_from("actor-b"), b"forged id", **BLOCK)
    actor.put(KEYS.learner_gradients_from("actor-a"), b"own id", **BLOCK)
    for other, name in ((reader, "reader"), (operator, "operator"), (replay, "replay")):
        other.put(KEYS.learner_gradients_from(name), b"not an actor", **BLOCK)
        other.put(KEYS.learner_gradients_from("actor-a"), b"not an actor", **BLOCK)
    for session in (actor, reader, operator, replay):
        barrier(session, KEYS.learner_status)
    assert learner.got() == [KEYS.learner_gradients_from("actor-a")]


def test_only_the_learner_puts_weights_and_answers_learner_keys(as_) -> None:
    learner = Receiver(as_("learner"), KEYS.learner_status)
    watcher = as_("actor-a")
    weights: list[bytes] = []
    sub = watcher.declare_subscriber(
        KEYS.learner_weights, lambda s: weights.append(bytes(s.payload.to_bytes()))
    )
    hostile, reader = as_("actor-b"), as_("reader")
    fakes = [
        hostile.declare_queryable(KEYS.learner_status, lambda q: q.reply(q.key_expr, b"forged")),
        hostile.declare_queryable(KEYS.learner_weights, lambda q: q.reply(q.key_expr, b"forged")),
        reader.declare_queryable(KEYS.learner_status, lambda q: q.reply(q.key_expr, b"forged")),
    ]
    for session in (hostile, reader):
        session.put(KEYS.learner_weights, b"forged weights", **BLOCK)
        barrier(session, KEYS.learner_status)
    learner.session.put(KEYS.learner_weights, b"real weights", **BLOCK)
    wait_until(lambda: weights, 30, what="the learner's weights")
    assert weights == [b"real weights"]
    for _ in range(5):  # the forged status answered 1 in 5 gets before the ACL
        assert query_bytes(watcher, KEYS.learner_status, timeout=5.0) == [b"{}"]
    assert query_bytes(watcher, KEYS.learner_weights, timeout=REFUSED_WAIT_S) == []
    for fake in fakes:
        fake.undeclare()
    sub.undeclare()


def test_only_replay_answers_replay_keys_and_inserts_carry_their_sender(as_) -> None:
    replay = as_("replay")
    inserts: list[str] = []

    def answer(query: zenoh.Query) -> None:
        inserts.append(str(query.key_expr))
        query.reply(query.key_expr, b"ack")

    declared = [
        replay.declare_queryable(KEYS.replay_status, lambda q: q.reply(q.key_expr, b"{}")),
        replay.declare_queryable(KEYS.replay_insert, answer),
        replay.declare_queryable(KEYS.replay_ingest, answer),
    ]
    hostile, reader, operator = as_("actor-b"), as_("reader"), as_("operator")
    fake = hostile.declare_queryable(KEYS.replay_status, lambda q: q.reply(q.key_expr, b"forged"))
    barrier(hostile, KEYS.replay_status)
    for _ in range(5):
        assert query_bytes(reader, KEYS.replay_status, timeout=5.0) == [b"{}"]
    actor = as_("actor-a")
    assert query_bytes(actor, KEYS.replay_insert_from("actor-a"), b"x", timeout=10.0) == [b"ack"]
    refused = [
        (actor, KEYS.replay_insert_from("actor-b")),
        (reader, KEYS.replay_insert_from("reader")),
        (actor, KEYS.replay_ingest),
        (reader, KEYS.replay_ingest),
    ]
    for session, key in refused:
        assert query_bytes(session, key, b"x", timeout=REFUSED_WAIT_S) == [], key
    assert query_bytes(operator, KEYS.replay_ingest, b"{}", timeout=10.0) == [b"ack"]
    assert inserts == [KEYS.replay_insert_from("actor-a"), KEYS.replay_ingest]
    fake.undeclare()
    for declaration in declared:
        declaration.undeclare()


def test_liveliness_tokens_only_by_their_owner(as_) -> None:
    learner = Receiver(as_("learner"), KEYS.learner_status)
    alive: list[str] = []
    watch = learner.session.liveliness().declare_subscriber(
        KEYS.actors_alive_all, lambda s: alive.append(str(s.key_expr))
    )
    actor, reader = as_("actor-a"), as_("reader")
    tokens = [
        actor.liveliness().declare_token(KEYS.actor_alive("actor-b")),
        reader.liveliness().declare_token(KEYS.actor_alive("reader")),
        actor.liveliness().declare_token(KEYS.actor_alive("actor-a")),
    ]
    for session in (reader, actor):
        barrier(session, KEYS.learner_status)
    wait_until(lambda: alive, 30, what="the actor's own token")
    assert alive == [KEYS.actor_alive("actor-a")]
    for token in tokens:
        token.undeclare()
    watch.undeclare()


def test_credentials_layout_and_clear_errors(tmp_path: Path) -> None:
    manifest = make_credentials(tmp_path / "c", actors=["actor-1"], router_hosts=["snake.lan"])
    assert manifest.identities == {
        "router": "router", "learner": "learner", "replay": "replay", "reader": "reader",
        "operator": "operator", "actor-1": "actor",
    }  # fmt: skip
    assert Manifest.load(tmp_path / "c" / "router" / "identities.json") == manifest
    for name in manifest.identities:
        identity = load_identity(tmp_path / "c" / name)
        assert identity.name == name
        assert stat.S_IMODE(identity.key.stat().st_mode) == 0o600
    assert stat.S_IMODE((tmp_path / "c" / "ca" / "ca-key.pem").stat().st_mode) == 0o600
    router_config(["tcp/127.0.0.1:1"], tmp_path / "c")  # the root or the router's folder
    router_config(["tcp/127.0.0.1:1"], tmp_path / "c" / "router")
    with pytest.raises(CredentialsError, match="no credentials folder"):
        load_identity(tmp_path / "nope")
    (tmp_path / "c" / "actor-1" / "key.pem").unlink()
    with pytest.raises(CredentialsError, match=r"key\.pem is missing"):
        load_identity(tmp_path / "c" / "actor-1")
    with pytest.raises(CredentialsError, match="no router credentials"):
        router_config(["tcp/127.0.0.1:1"], tmp_path / "c" / "learner")
    with pytest.raises(CredentialsError, match="identity 'a/b'"):
        make_credentials(tmp_path / "d", actors=["a/b"])
    assert not (tmp_path / "d").exists()  # nothing written for a bad name
