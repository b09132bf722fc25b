"""A Prometheus text endpoint for the numbers a service's status already has.

``serve_metrics(port, host, status, "learner")`` answers ``GET /metrics`` (``prometheus_client``'s
HTTP server, in a daemon thread) with every number of ``status()`` at the moment of the scrape,
so the endpoint and ``seasnake status`` never disagree: nested keys are joined
(``gradients.applied`` -> ``seasnake_learner_gradients_applied``), booleans are 0/1, the counts
by reason one metric with a ``reason`` label
(``seasnake_learner_gradients_rejected{reason="stale"}``) and the ``actors`` list one series per
actor (``seasnake_learner_actor_episodes{actor="...",kind="window"}``). Strings, the settings
echoes (``config``, ``model``, ``learner``), ids and other lists are left out. Every metric is
*untyped* (the status document does not say which numbers only grow; ``rate()`` works on all).

The endpoint is read-only, unauthenticated plain HTTP: it binds 127.0.0.1 unless told otherwise
(a container binds 0.0.0.0 and its port is published only to the host's loopback, see
``deploy/compose.yaml``).
"""

from __future__ import annotations

import logging
import math
import re
from collections.abc import Callable, Iterator
from typing import Any

log = logging.getLogger(__name__)

#: Keys of a status document that are not measurements.
SKIPPED = frozenset({"config", "model", "learner", "pid", "namespace", "service", "learner_id"})
ACTOR_FIELDS = ("alive", "packets", "applied", "rejected", "env_steps", "episodes", "mean_return")


def _name(*parts: str) -> str:
    return re.sub(r"[^a-zA-Z0-9_]", "_", "_".join(p for p in parts if p)).lower()


def _number(value: Any) -> float | None:
    if isinstance(value, bool):
        return float(value)
    if isinstance(value, int | float) and math.isfinite(value):
        return float(value)
    return None


def samples(prefix: str, doc: dict[str, Any]) -> Iterator[tuple[str, dict[str, str], float]]:
    """``(metric name, labels, value)`` of every number in a status document."""
    for key, value in doc.items():
        if key in SKIPPED:
            continue
        name = _name(prefix, key)
        number = _number(value)
        if number is not None:
            yield name, {}, number
        elif key == "actors" and isinstance(value, list):
            for actor in value:
                if not isinstance(actor, dict):
                    continue
                labels = {"actor": str(actor.get("id", "")), "kind": str(actor.get("kind", ""))}
                for field in ACTOR_FIELDS:
                    if (v := _number(actor.get(field))) is not None:
                        yield _name(prefix, "actor", field), labels, v
        elif isinstance(value, dict) and key == "rejected":  # counts by reason
            for reason, count in value.items():
                if (v := _number(count)) is not None:
                    yield name, {"reason": str(reason)}, v
        elif isinstance(value, dict):
            yield from samples(name, value)


class StatusCollector:
    """A ``prometheus_client`` collector that reads ``status()`` at every scrape."""

    def __init__(self, service: str, status: Callable[[], dict[str, Any]]) -> None:
        self.prefix = f"seasnake_{service}"
        self.status = status

    def collect(self) -> Iterator[Any]:
        from prometheus_client.core import UnknownMetricFamily

        try:
            doc = self.status()
        except Exception:  # a scrape must not take the service down
            log.exception("status for /metrics failed")
            return
        families: dict[str, Any] = {}
        for name, labels, value in samples(self.prefix, doc):
            family = families.get(name)
            if family is None:
                family = families[name] = UnknownMetricFamily(
                    name, f"{name[len(self.prefix) + 1 :]} from the status document",
                    labels=sorted(labels),
                )  # fmt: skip
            family.add_metric([labels[k] for k in sorted(labels)], value)
        yield from families.values()

    def describe(self) -> list[Any]:
        return []  # registered without describing: collected on demand only


class MetricsServer:
    """The running endpoint: ``url`` to scrape, ``close()`` to stop it."""

    def __init__(self, server: Any, thread: Any, host: str) -> None:
        self._server = server
        self._thread = thread
        self.port = int(server.server_port)
        self.url = f"http://{host}:{self.port}/metrics"

    def close(self) -> None:
        self._server.shutdown()
        self._server.server_close()
        self._thread.join(timeout=5)


def serve_metrics(
    port: int, host: str, status: Callable[[], dict[str, Any]], service: str
) -> MetricsServer:
    """Serve ``status()``'s numbers at ``http://host:port/metrics`` (port 0: any free one)."""
    from prometheus_client import CollectorRegistry, start_http_server

    registry = CollectorRegistry(auto_describe=False)
    registry.register(StatusCollector(service, status))
    server, thread = start_http_server(port, addr=host, registry=registry)
    running = MetricsServer(server, thread, host)
    log.info("metrics: %s", running.url)
    return running
