"""Who may do what on the bus: the router's Zenoh ``access_control`` section, built from roles.

The router enforces everything here (``default_permission: deny``), so a process holding valid
credentials can still only do what its role needs; a stranger without a certificate signed by
the session's authority does not even get a connection (mutual TLS). The table is in
``docs/security.md``; each rule below is one of its rows.

Identity binding: an actor's identity (its certificate's common name) is the last chunk of every
key it writes (``learner/gradients/<id>``, ``replay/stream/<id>``, ``replay/insert/<id>``,
``replay/trials/<id>``, ``actors/alive/<id>``) and the ACL lets identity ``X`` write only keys
ending in ``X``. Receivers then compare the payload's ``actor_id`` with that chunk
(:func:`sender_matches`), so an actor cannot speak, or spoil deduplication, for another.

Zenoh's ACL sees the router's side of a message: ``ingress`` is a message *from* the subject's
client into the router, ``egress`` one the router delivers *to* it. A put from an actor to the
learner is ``put``/ingress on the actor's face and ``put``/egress on the learner's.
"""

from __future__ import annotations

from dataclasses import dataclass

from seasnake.common.credentials import Manifest

INGRESS = ("ingress",)
EGRESS = ("egress",)

# Declarations the router passes on (who subscribes, who answers, which tokens exist) reveal no
# data; clients need them for matching status (a pusher knows whether a learner listens).
DECLARATIONS = ("declare_subscriber", "declare_queryable", "liveliness_token")
ALL_MESSAGES = (
    "put", "delete", "query", "reply", *DECLARATIONS,
    "declare_liveliness_subscriber", "liveliness_query",
)  # fmt: skip


@dataclass(frozen=True)
class Rule:
    id: str
    messages: tuple[str, ...]
    flows: tuple[str, ...]
    keys: tuple[str, ...]

    def to_json(self) -> dict:
        return {
            "id": self.id,
            "messages": list(self.messages),
            "flows": list(self.flows),
            "permission": "allow",
            "key_exprs": list(self.keys),
        }


def _read(rule_id: str, keys: tuple[str, ...]) -> list[Rule]:
    """Ask (get) and get answers; subscribe and receive."""
    return [
        Rule(f"{rule_id}:ask", ("query", "declare_subscriber"), INGRESS, keys),
        Rule(f"{rule_id}:receive", ("reply", "put"), EGRESS, keys),
    ]


def _serve(rule_id: str, keys: tuple[str, ...]) -> list[Rule]:
    """Declare queryables and answer them."""
    return [
        Rule(f"{rule_id}:declare", ("declare_queryable", "reply"), INGRESS, keys),
        Rule(f"{rule_id}:queries", ("query",), EGRESS, keys),
    ]


def _subscribe(rule_id: str, keys: tuple[str, ...]) -> list[Rule]:
    return [
        Rule(f"{rule_id}:declare", ("declare_subscriber",), INGRESS, keys),
        Rule(f"{rule_id}:receive", ("put",), EGRESS, keys),
    ]


def _write(rule_id: str, keys: tuple[str, ...]) -> list[Rule]:
    return [Rule(rule_id, ("put",), INGRESS, keys)]


def _ask(rule_id: str, keys: tuple[str, ...]) -> list[Rule]:
    """Send a get (with a payload: an insert, an upload) and receive its reply."""
    return [
        Rule(f"{rule_id}:ask", ("query",), INGRESS, keys),
        Rule(f"{rule_id}:reply", ("reply",), EGRESS, keys),
    ]


def role_rules(prefix: str) -> dict[str, list[Rule]]:
    """The rules every identity of a role shares (keys under ``prefix``, e.g. ``seasnake/*``)."""
    p = prefix
    everyone = [
        Rule("all:declarations", DECLARATIONS, EGRESS, ("**",)),
        *_read("all:status", (f"{p}/learner/status", f"{p}/replay/status")),
        *_read("all:weights", (f"{p}/learner/weights",)),
        Rule(
            "all:liveliness",
            ("declare_liveliness_subscriber", "liveliness_query"),
            INGRESS,
            (f"{p}/actors/alive/*", f"{p}/body/*/alive"),
        ),
        Rule(
            "all:liveliness-replies",
            ("reply",),
            EGRESS,
            (f"{p}/actors/alive/*", f"{p}/body/*/alive"),
        ),
    ]
    samples = (f"{p}/replay/sample/**",)
    body = (f"{p}/body/**",)
    reader = [
        *_subscribe("reader:gradients", (f"{p}/learner/gradients/*",)),
        *_ask("reader:samples", samples),
        *_subscribe("reader:bodies", body),
    ]
    return {
        "learner": [
            *everyone,
            *_serve("learner:serve", (f"{p}/learner/**",)),
            *_write("learner:weights", (f"{p}/learner/weights",)),
            *_subscribe("learner:gradients", (f"{p}/learner/gradients/*",)),
            *_ask("learner:samples", samples),
        ],
        "replay": [
            *everyone,
            *_serve("replay:serve", (f"{p}/replay/**",)),
            *_subscribe("replay:stream", (f"{p}/replay/stream/*",)),
        ],
        "actor": [
            *everyone,
            *_ask("actor:samples", samples),
            *_subscribe("actor:bodies", body),
            *_write("actor:bodies-write", (f"{p}/body/*/step", f"{p}/body/*/action/*")),
            Rule("actor:body-token", ("liveliness_token",), INGRESS, (f"{p}/body/*/alive",)),
        ],
        "reader": [*everyone, *reader],
        "operator": [*everyone, *reader, *_ask("operator:ingest", (f"{p}/replay/ingest",))],
        # a joined router (another host's, deploy/multi-host.md) carries its own clients'
        # traffic, which its own ACL has already bound to their identities: it is trusted with
        # everything under the prefix, in both directions
        "router": [Rule("router:relay", ALL_MESSAGES, INGRESS + EGRESS, (f"{p}/**",))],
    }


def identity_rules(prefix: str, name: str, role: str) -> list[Rule]:
    """The rules bound to one identity: the keys that end in its name."""
    p = prefix
    if role == "actor":
        writes = (f"{p}/learner/gradients/{name}", f"{p}/replay/stream/{name}")
        asks = (f"{p}/replay/insert/{name}", f"{p}/replay/trials/{name}")
        token = (f"{p}/actors/alive/{name}",)
        return [
            *_write(f"id:{name}:write", writes),
            *_ask(f"id:{name}:ask", asks),
            Rule(f"id:{name}:token", ("liveliness_token",), INGRESS, token),
        ]
    if role == "operator":
        return _ask(f"id:{name}:upload", (f"{p}/replay/trials/{name}",))
    return []


def _policy(subject: str, rules: list[Rule]) -> dict:
    return {"id": subject, "rules": [r.id for r in rules], "subjects": [subject]}


def acl_config(manifest: Manifest, namespace: str = "*") -> dict:
    """The ``access_control`` section for a router whose clients are ``manifest``'s identities.

    ``namespace`` limits every grant to one training namespace (default: any namespace, since
    one credentials set is one deployment).
    """
    prefix = f"seasnake/{namespace}"
    shared = role_rules(prefix)
    rules: list[Rule] = []
    subjects: list[dict] = []
    policies: list[dict] = []
    for role, role_rule_list in shared.items():
        names = manifest.of_role(role)
        if not names or not role_rule_list:
            continue
        rules.extend(r for r in role_rule_list if r.id not in {x.id for x in rules})
        subjects.append({"id": f"role:{role}", "cert_common_names": names})
        policies.append(_policy(f"role:{role}", role_rule_list))
    for name, role in sorted(manifest.identities.items()):
        own = identity_rules(prefix, name, role)
        if not own:
            continue
        rules.extend(own)
        subjects.append({"id": f"id:{name}", "cert_common_names": [name]})
        policies.append(_policy(f"id:{name}", own))
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": [rule.to_json() for rule in rules],
        "subjects": subjects,
        "policies": policies,
    }


def gradient_rate_limits(manifest: Manifest, namespace: str = "*", rate: float = 0.0) -> list[dict]:
    """The router's ``downsampling`` section: at most ``rate`` gradient frames per second from
    each actor identity on each link (issue 25; ``RouterSettings.max_gradient_rate``); ``[]``
    when ``rate`` is 0 or there are no actors.

    Zenoh's downsampling is a min-interval filter: per link (one client session, or a joined
    router's link) and per *rule*, a put passes when at least 1/``rate`` s went by since the
    last one that passed, else it is dropped without a word. One rule per identity
    (``learner/gradients/<id>``, the only gradient key the ACL lets ``<id>`` write), not one for
    ``learner/gradients/*``: a wildcard rule would be one budget for the whole link, so a joined
    router's link, which carries every actor of its host, would be held to ``rate`` in sum.
    Rule keys are full keys (``seasnake/<namespace>/...``): ``learner/gradients/*`` alone
    matches nothing. Replay keys get no rule: their frames are data that must not be lost
    silently (replay bounds them with its own quotas).
    """
    if rate <= 0:
        return []
    prefix = f"seasnake/{namespace}"
    rules = [
        {"key_expr": f"{prefix}/learner/gradients/{name}", "freq": float(rate)}
        for name in manifest.of_role("actor")
    ]
    if not rules:
        return []
    return [{"id": "gradient-rate", "flows": ["ingress"], "messages": ["put"], "rules": rules}]


def sender_of(key_expr: object) -> str:
    """The identity chunk of a key written by one identity (its last chunk)."""
    return str(key_expr).rsplit("/", 1)[-1]


def sender_matches(key_expr: object, claimed_id: str) -> bool:
    """Whether a payload's ``actor_id`` is the identity its key (and so the ACL) vouches for."""
    return sender_of(key_expr) == claimed_id
