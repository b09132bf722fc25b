"""deploy/compose.yaml is a valid compose file, its commands are real entry points, and
`seasnake up` derives its processes from it."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import jsonschema
import pytest
import yaml
from conftest import COMPOSE_SCHEMA
from processes import free_endpoint

from seasnake.deploy import TRIAL_DB
from seasnake.services.launcher.compose import interpolate, load_services
from seasnake.services.launcher.plan import build_plan
from seasnake.services.launcher.presets import available_presets, load_preset

REPO = Path(__file__).resolve().parents[1]
COMPOSE = REPO / "deploy" / "compose.yaml"
INSECURE = REPO / "deploy" / "compose.insecure.yaml"
ENDPOINT = "tcp/127.0.0.1:17999"  # only written into plans, never bound


def test_compose_file_matches_the_compose_spec() -> None:
    schema = json.loads(COMPOSE_SCHEMA.read_text())
    for path in (COMPOSE, INSECURE):
        jsonschema.Draft7Validator(schema).validate(yaml.safe_load(path.read_text()))
    for preset in (REPO / "deploy" / "presets").glob("*.yaml"):
        assert yaml.safe_load(preset.read_text()), preset


def test_deployment_runs_the_projects_router_with_health_checks_volumes_replicas() -> None:
    """Every service runs from the project's image (the router too: ``seasnake router``), its
    health checked by ``seasnake status --require``, with init as PID 1 (SIGTERM reaches it)."""
    document = yaml.safe_load(COMPOSE.read_text())
    services = document["services"]
    router = services["router"]
    assert router["command"][:2] == ["seasnake", "router"]
    assert any(str(p).endswith(":7447") for p in router["ports"])
    assert router["healthcheck"]["test"][1:] == [
        "seasnake", "status", "--connect", "tls/127.0.0.1:7447", "--require", "router",
        "--credentials", "/run/secrets/router", "--timeout", "20",
    ]  # fmt: skip
    for name in ("learner", "replay"):
        test = " ".join(services[name]["healthcheck"]["test"])
        assert f"seasnake status --require {name} --credentials /run/secrets/{name}" in test
        assert services[name]["depends_on"]["router"]["condition"] == "service_healthy"
    assert any(v.startswith("replay-data:") for v in services["replay"]["volumes"])
    assert services["actor"]["deploy"]["replicas"] >= 1
    assert {f"window-{j}" for j in range(6)} <= set(services)
    assert services["offline"]["profiles"] == ["paper"] == services["recorder"]["profiles"]
    for name, service in services.items():
        assert service.get("restart") == "unless-stopped", name
        assert service.get("init") is True, name
        assert service["image"] == "${SEASNAKE_IMAGE:-seasnake:latest}", name
        if name != "router":
            env = service["environment"]
            assert env["SEASNAKE_ZENOH_CONNECT"] == "tcp/router:7447", name
    assert {services[f"window-{j}"]["environment"]["SEASNAKE_WINDOW"] for j in range(6)} == {
        str(j) for j in range(6)
    }


def test_deployment_is_secure_by_default_one_identity_per_service() -> None:
    """Every service authenticates with its own identity, delivered as a compose secret: the
    router, learner and replay one each, the actor services a pool their replicas claim from
    (services/actors/identity_pool.py). Insecure only with the explicit override file."""
    document = yaml.safe_load(COMPOSE.read_text())
    services = document["services"]
    assert set(document["secrets"]) == {"router", "learner", "replay", "actors"}
    for name, service in services.items():
        own = name if name in ("router", "learner", "replay") else "actors"
        assert service["secrets"] == [own], name
        assert service["environment"]["SEASNAKE_CREDENTIALS"] == f"/run/secrets/{own}", name
        if own == "actors":
            assert service["environment"]["SEASNAKE_CREDENTIALS_CLAIMS"] == "/claims", name
            assert "actor-claims:/claims" in service["volumes"], name
    assert "--insecure" not in " ".join(services["router"]["command"])
    insecure = yaml.safe_load(INSECURE.read_text())["services"]
    assert set(insecure) == set(services)
    for name, service in insecure.items():
        assert service["environment"]["SEASNAKE_CREDENTIALS"] == "", name
    assert insecure["router"]["environment"]["SEASNAKE_ROUTER_INSECURE"] == "1"


def _commands() -> dict[str, list[str]]:
    services = load_services(COMPOSE, env={})
    return {name: s.command for name, s in services.items() if not s.is_router}


def test_every_service_command_is_a_seasnake_entry_point_that_answers_help() -> None:
    seen: set[tuple[str, ...]] = set()
    for name, command in _commands().items():
        assert command[0] == "seasnake", name
        entry = tuple(part for part in command[1:] if not part.startswith("-"))[:2]
        if entry in seen:
            continue
        seen.add(entry)
        result = subprocess.run(
            [sys.executable, "-m", "seasnake.cli.app", *command[1:], "--help"],
            cwd=REPO, capture_output=True, text=True, timeout=60,
        )  # fmt: skip
        assert result.returncode == 0, f"{name}: {result.stderr}"
        assert "Usage:" in result.stdout, name
    assert len(seen) >= 7  # learner, replay and the five actor kinds
    result = subprocess.run(
        [sys.executable, "-m", "seasnake.services.actors", "window", "--help"],
        cwd=REPO, capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert result.returncode == 0 and "--window" in result.stdout


def _print_plan(*args: str) -> list[dict]:
    result = subprocess.run(
        [sys.executable, "-m", "seasnake.cli.app", "up", "--print-plan", "--listen", ENDPOINT,
         *args],
        cwd=REPO, capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    return json.loads(result.stdout)


def test_up_runs_the_compose_services_with_their_commands_env_and_replicas(tmp_path: Path) -> None:
    plan = _print_plan("--preset", "full", "--run-dir", str(tmp_path), "--namespace", "plan1")
    services = load_services(COMPOSE, env={})
    expected = {name: s.replicas for name, s in services.items() if not s.is_router and s.replicas}
    counts: dict[str, int] = {}
    for process in plan:
        counts[process["service"]] = counts.get(process["service"], 0) + 1
        service = services[process["service"]]
        argv = process["argv"]
        assert argv[:3] == [sys.executable, "-m", "seasnake.cli.app"]
        local = [a.replace(str(tmp_path / "checkpoints"), "/data/checkpoints") for a in argv[3:]]
        local = [a.replace(str(tmp_path / "replay-data"), "/data/replay") for a in local]
        shipped = COMPOSE.parent / "trials"  # the bind mount of the shipped trial database
        local = [a.replace(str(shipped), "/opt/seasnake/trials") for a in local]
        assert local == service.command[1:], process["name"]
        env = process["env"]
        # the rewritten variables: the router (TLS by default) and this process's credentials
        assert env["SEASNAKE_ZENOH_CONNECT"] == ENDPOINT.replace("tcp/", "tls/")
        identity = process["name"].replace(".", "-")
        assert env["SEASNAKE_CREDENTIALS"] == str(tmp_path.resolve() / "credentials" / identity)
        assert env["SEASNAKE_NAMESPACE"] == "plan1"
        for key, value in service.environment.items():
            if key not in ("SEASNAKE_ZENOH_CONNECT", "SEASNAKE_NAMESPACE", "SEASNAKE_CREDENTIALS"):
                # named volumes are run-dir folders locally (the actors' identity claims)
                local_value = env[key].replace(str(tmp_path / "actor-claims"), "/claims")
                assert local_value == value, (process["name"], key)
    assert counts == expected
    # dependencies start first
    order = [p["service"] for p in plan]
    assert order.index("learner") < order.index("actor") and order.index("replay") < order.index(
        "body"
    )


def test_scale_and_presets_adjust_the_plan(tmp_path: Path) -> None:
    plan = _print_plan("--preset", "full", "--scale", "actor=3", "--scale", "offline=0")
    assert sum(p["service"] == "actor" for p in plan) == 3
    assert not any(p["service"] == "offline" for p in plan)
    # `make up`'s default is the snake: offline window workers on the shipped trial database
    default = _print_plan("--run-dir", str(tmp_path))
    assert sorted({p["service"] for p in default}) == ["learner", "offline", "replay"]
    assert sum(p["service"] == "offline" for p in default) == 2
    replay = next(p for p in default if p["service"] == "replay")
    assert str(TRIAL_DB) in replay["argv"]
    cartpole = _print_plan("-p", "cartpole", "--run-dir", str(tmp_path))
    assert sorted({p["service"] for p in cartpole}) == ["actor", "learner", "replay"]
    actor = next(p for p in cartpole if p["service"] == "actor")
    assert actor["env"]["SEASNAKE_ENV_ID"] == "CartPole-v1"
    bad = subprocess.run(
        [sys.executable, "-m", "seasnake.cli.app", "up", "--print-plan", "--scale", "nosuch=2"],
        cwd=REPO, capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert bad.returncode == 2 and "no such service 'nosuch'" in bad.stderr


def test_every_preset_plans() -> None:
    services = load_services(COMPOSE, env={})
    names = available_presets(COMPOSE)
    assert {"default", "cartpole", "windows", "paper"} <= set(names)
    for name in names:
        preset = load_preset(name, COMPOSE)
        plan = build_plan(services, preset, router_endpoint=ENDPOINT, run_dir=Path("/tmp/x"))
        assert plan, name
        assert preset.duration is not None, name  # every preset ends by itself


def test_a_preset_overrides_the_options_the_compose_command_already_has(tmp_path: Path) -> None:
    """The paper preset's recorder ``--seconds 10`` replaced compose's ``--seconds 15`` (it was
    appended after it: ``--seconds 15 --seconds 10``); options compose lacks are added."""
    plan = _print_plan("--preset", "paper", "--run-dir", str(tmp_path))
    recorder = next(p for p in plan if p["service"] == "recorder")
    argv = recorder["argv"][3:]
    assert argv == ["actor", "recorder", "--seconds", "10"]
    for process in plan:
        options = [a.split("=", 1)[0] for a in process["argv"] if a.startswith("--")]
        assert len(options) == len(set(options)), process["argv"]
    services = load_services(COMPOSE, env={})
    cartpole = build_plan(
        services, load_preset("cartpole", COMPOSE), router_endpoint=ENDPOINT, run_dir=tmp_path
    )
    learner = next(p for p in cartpole if p.service == "learner")
    assert learner.argv[3:] == [
        "learner", "--checkpoint-dir", str(tmp_path / "checkpoints"),
        "--env", "CartPole-v1", "--lr", "0.001",
    ]  # fmt: skip


def test_merging_preset_options_replaces_in_place_and_appends_the_rest() -> None:
    from seasnake.services.launcher.plan import merge_options

    command = ["seasnake", "actor", "x", "--a", "1", "--flag", "--b=2", "--a", "3"]
    assert merge_options(command, ["--a", "9", "--b", "8", "--c", "7", "--flag"]) == [
        "seasnake", "actor", "x", "--a", "9", "--flag", "--b", "8", "--c", "7",
    ]  # fmt: skip
    assert merge_options(["p", "--seconds", "15", "--z"], ["--seconds=10"]) == [
        "p", "--seconds=10", "--z",
    ]  # fmt: skip
    assert merge_options(["p", "--v", "1"], ["extra"]) == ["p", "--v", "1", "extra"]


def test_interpolation_follows_compose_rules() -> None:
    env = {"A": "1", "EMPTY": ""}
    assert interpolate("${A}-${B:-two}-${EMPTY:-three}-${EMPTY-four}-$$A-$A", env) == (
        "1-two-three--$A-1"
    )


def test_unknown_preset_says_which_exist() -> None:
    with pytest.raises(ValueError, match=r"known: .*default"):
        load_preset("nosuch", COMPOSE)


def test_volumes_become_run_folders_and_bind_mounts_their_host_paths(tmp_path: Path) -> None:
    services = load_services(COMPOSE, env={})
    plan = build_plan(
        services, load_preset("paper", COMPOSE), router_endpoint=ENDPOINT, run_dir=tmp_path
    )
    replay = next(p for p in plan if p.service == "replay")
    argv = replay.argv
    assert argv[argv.index("--data-dir") + 1] == str(tmp_path / "replay-data")
    ingest = Path(argv[argv.index("--ingest") + 1])
    assert ingest == COMPOSE.parent / "trials" / "hardware-trials.mcap" and ingest.is_file()
    learner = next(p for p in plan if p.service == "learner")
    assert learner.argv[learner.argv.index("--checkpoint-dir") + 1] == str(tmp_path / "checkpoints")
    assert {p.stop_order for p in plan if p.service in ("offline", "recorder", "actor")} == {0}
    assert learner.stop_order < replay.stop_order


def _up_one_service(tmp_path: Path, service: str, duration: float) -> subprocess.CompletedProcess:
    """``seasnake up`` on a compose file of the router and one service (a YAML flow mapping)."""
    compose = tmp_path / "compose.yaml"
    compose.write_text(
        "services:\n"
        "  router: {image: 'eclipse/zenoh:1.10.0', labels: {org.seasnake.local: router}}\n"
        f"  {service}\n"
    )
    endpoint = free_endpoint()
    return subprocess.run(
        [sys.executable, "-m", "seasnake.cli.app", "up", "-f", str(compose), "--preset", "full",
         "--duration", str(duration), "--listen", endpoint, "--run-dir", str(tmp_path / "run")],
        cwd=REPO, capture_output=True, text=True, timeout=120,
    )  # fmt: skip


def test_up_with_a_command_that_does_not_exist_is_a_clear_error(tmp_path: Path) -> None:
    """A compose service whose program is missing: one line naming the service and the program
    (exit 2) after the session is torn down, not a FileNotFoundError traceback from Popen."""
    result = _up_one_service(tmp_path, "broken: {command: [no-such-program-xyz, --flag]}", 30)
    assert result.returncode == 2, result.stderr
    assert "cannot start broken" in result.stderr and "no-such-program-xyz" in result.stderr
    assert "Traceback" not in result.stderr


def test_up_exits_1_when_a_service_failed(tmp_path: Path) -> None:
    """A service that dies (exit 3, restart "no") is reported and makes ``seasnake up`` fail,
    so scripts and CI see it; the session still tears down and prints its summary."""
    result = _up_one_service(
        tmp_path, "dying: {command: [python, -c, 'import sys; sys.exit(3)'], restart: 'no'}", 3
    )
    assert result.returncode == 1, result.stdout + result.stderr
    assert "processes that failed: {'dying': 3}" in result.stdout


@pytest.mark.parametrize(
    ("service", "field"),
    [
        ("'just a string'", "service 'a'"),
        ("{command: [x], depends_on: b}", "a.depends_on"),
        ("{command: [x], volumes: 'v:/data'}", "a.volumes"),
        ("{command: 5}", "a.command"),
        ("{command: [x], deploy: [1]}", "a.deploy"),
    ],
)
def test_a_malformed_service_is_a_compose_error_naming_the_field(
    tmp_path: Path, service: str, field: str
) -> None:
    """Wrong YAML types used to surface as AttributeError/TypeError tracebacks (or, for a volumes
    string, to be read character by character)."""
    from seasnake.services.launcher.compose import ComposeError

    compose = tmp_path / "compose.yaml"
    compose.write_text(f"services:\n  a: {service}\n")
    with pytest.raises(ComposeError, match=re.escape(field) + " must be a"):
        load_services(compose, env={})


def test_the_closing_learner_line_survives_an_odd_status_reply() -> None:
    """The status JSON comes over the bus: a ``rejected`` that is not a mapping must not end the
    session's last lines with an AttributeError (after the processes were stopped)."""
    from seasnake.services.launcher.session import _learner_summary

    line = _learner_summary({"version": 7, "updates": 7, "gradients": {"rejected": [1, 2]}})
    assert line.startswith("learner: version 7, 7 updates") and "rejected gradients: none" in line
    ok = _learner_summary({"version": 3, "gradients": {"rejected": {"stale": 2}}})
    assert ok.endswith("rejected gradients: stale 2")


def test_the_summary_finds_the_checkpoints_where_the_learner_says_it_wrote_them(
    tmp_path: Path, monkeypatch
) -> None:
    """Not from the plan's command line: from the settings the learner recorded at start (a
    preset's flag, a variable or the default, resolved by the learner itself)."""
    from seasnake.common.settings import write_effective_settings
    from seasnake.services.launcher.summary import learner_checkpoint_dir
    from seasnake.services.learner.settings import LearnerSettings

    assert learner_checkpoint_dir(tmp_path) is None  # no learner started
    monkeypatch.setenv("SEASNAKE_LEARNER_CHECKPOINT_DIR", str(tmp_path / "from-env"))
    write_effective_settings(tmp_path, "learner", LearnerSettings())
    assert learner_checkpoint_dir(tmp_path) == tmp_path / "from-env"
    write_effective_settings(
        tmp_path, "learner", LearnerSettings.from_flags(checkpoint_dir=tmp_path / "flag")
    )
    assert learner_checkpoint_dir(tmp_path) == tmp_path / "flag"
