"""The Prometheus text endpoint (``--metrics-port``) of a real learner and a real replay server:
an HTTP GET on 127.0.0.1 gives the numbers their status answers with."""

from __future__ import annotations

import urllib.request

import numpy as np
import zenoh
from conftest import COMPOSE_SCHEMA
from processes import REPO, free_port, service, wait_status, wait_until
from prometheus_client.parser import text_string_to_metric_families

from seasnake.common.bus import query_json
from seasnake.common.codec import encode
from seasnake.common.keys import Keys
from seasnake.common.messages.learner import GradientPacket

BLOCK = {"congestion_control": zenoh.CongestionControl.BLOCK}


def _scrape(port: int) -> dict[tuple[str, tuple[tuple[str, str], ...]], float]:
    with urllib.request.urlopen(f"http://127.0.0.1:{port}/metrics", timeout=10) as response:
        assert response.status == 200
        assert response.headers["Content-Type"].startswith("text/plain")
        text = response.read().decode()
    return {
        (sample.name, tuple(sorted(sample.labels.items()))): sample.value
        for family in text_string_to_metric_families(text)
        for sample in family.samples
    }


def _answers(port: int) -> bool:
    try:
        return bool(_scrape(port))
    except OSError:
        return False


def test_a_learner_process_serves_its_status_counters_as_prometheus_text(
    bus_env, bus_session, namespace
) -> None:
    keys = Keys(namespace)
    port = free_port()
    args = ["-m", "seasnake.cli.app", "learner", "--metrics-port", str(port)]
    with service(args, env=bus_env):
        status = wait_status(lambda: query_json(bus_session, keys.learner_status, 1.0),
                             lambda s: True, "learner status", deadline_s=120)  # fmt: skip
        for seq in range(3):
            packet = GradientPacket(actor_id="probe", seq=seq, weights_version=0,
                                    actor_kind="window", env_steps=89, episodes=1)  # fmt: skip
            frame = encode(packet, {"grad": np.full(status["num_params"], 0.01, "f4")})
            bus_session.put(keys.learner_gradients_from("probe"), frame, **BLOCK)
        status = wait_status(
            lambda: query_json(bus_session, keys.learner_status, 1.0),
            lambda s: s["updates"] == 3, "three updates", deadline_s=60,
        )  # fmt: skip
        wait_until(lambda: _answers(port), 30, what="the metrics endpoint")
        metrics = _scrape(port)
    assert metrics[("seasnake_learner_updates", ())] == 3
    assert metrics[("seasnake_learner_version", ())] == status["version"] == 3
    assert metrics[("seasnake_learner_gradients_received", ())] == 3
    assert metrics[("seasnake_learner_gradients_applied", ())] == 3
    assert metrics[("seasnake_learner_num_params", ())] == status["num_params"]
    actor = (("actor", "probe"), ("kind", "window"))
    assert metrics[("seasnake_learner_actor_applied", actor)] == 3
    assert metrics[("seasnake_learner_actor_episodes", actor)] == 3
    assert not any(name.startswith("seasnake_learner_config") for name, _ in metrics)


def test_a_replay_process_serves_its_status_counters_as_prometheus_text(
    bus_env, bus_session, namespace, tmp_path
) -> None:
    keys = Keys(namespace)
    port = free_port()
    args = ["-m", "seasnake.cli.app", "replay", "--data-dir", str(tmp_path / "replay"),
            "--metrics-port", str(port)]  # fmt: skip
    with service(args, env=bus_env):
        status = wait_status(lambda: query_json(bus_session, keys.replay_status, 1.0),
                             lambda s: True, "replay status", deadline_s=120)  # fmt: skip
        wait_until(lambda: _answers(port), 30, what="the metrics endpoint")
        metrics = _scrape(port)
    for field in ("trials", "transitions", "capacity", "files"):
        assert metrics[(f"seasnake_replay_{field}", ())] == status[field], field
    assert metrics[("seasnake_replay_uptime_s", ())] > 0


def test_the_compose_override_turns_the_endpoints_on_for_the_host_loopback() -> None:
    """``deploy/compose.metrics.yaml`` (the opt-in) is valid compose, names real settings and
    publishes the two ports on 127.0.0.1 unless told otherwise."""
    import json

    import jsonschema
    import yaml

    from seasnake.services.learner.settings import LearnerSettings
    from seasnake.services.replay.settings import ReplaySettings

    override = yaml.safe_load((REPO / "deploy" / "compose.metrics.yaml").read_text())
    schema = json.loads(COMPOSE_SCHEMA.read_text())
    jsonschema.Draft7Validator(schema).validate(override)
    base = yaml.safe_load((REPO / "deploy" / "compose.yaml").read_text())["services"]
    for name, settings, port in (
        ("learner", LearnerSettings, 9464),
        ("replay", ReplaySettings, 9465),
    ):
        service = override["services"][name]
        assert name in base
        environment = service["environment"]
        assert environment[settings.env_var("metrics_port")] == str(port)
        assert environment[settings.env_var("metrics_host")] == "0.0.0.0"
        (published,) = service["ports"]
        assert published.startswith("${SEASNAKE_METRICS_ADDRESS:-127.0.0.1}:")
        assert published.endswith(f":{port}")
