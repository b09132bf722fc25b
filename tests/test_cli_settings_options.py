"""Every process's command-line options are derived from its settings class
(``common/settings.py``'s ``settings_command``): the flag names, the defaults and the environment
variables below are the ones the README, the docs and the compose files use, written here as
they were before the options were derived, so a change to a settings class that would rename a
flag, move a default or change a variable fails here."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import click
import pytest
import typer.main
from typer.testing import CliRunner

from seasnake.cli.app import app
from seasnake.common.bus_settings import RouterSettings
from seasnake.common.settings import env_var, field_default

#: command -> {flag: (settings field, default, environment variable)}; a default of None for
#: a required field (--trial, --out, --run) means "no default"
EXPECTED: dict[str, dict[str, tuple[str, Any, str | None]]] = {
    "actor env": {
        "--env": ("env_id", "seasnake/SnakeWindows-v0", "SEASNAKE_ENV_ID"),
        "--env-kwargs": ("env_kwargs", {}, "SEASNAKE_ENV_KWARGS"),
        "--seed": ("seed", None, "SEASNAKE_SEED"),
        "--n-steps": ("n_steps", 89, "SEASNAKE_N_STEPS"),
        "--gamma": ("gamma", 0.995, "SEASNAKE_GAMMA"),
        "--entropy-coef": ("entropy_coef", 0.01, "SEASNAKE_ENTROPY_COEF"),
        "--max-steps": ("max_steps", None, "SEASNAKE_MAX_STEPS"),
        "--explore": ("explore", False, "SEASNAKE_EXPLORE"),
        "--exploration": ("exploration", {}, "SEASNAKE_EXPLORATION"),
        "--actor-id": ("actor_id", None, "SEASNAKE_ACTOR_ID"),
    },
    "actor body": {
        "--body-id": ("body_id", "body-0", "SEASNAKE_BODY_ID"),
        "--env-kwargs": ("env_kwargs", {}, "SEASNAKE_ENV_KWARGS"),
        "--seed": ("seed", None, "SEASNAKE_SEED"),
        "--deadline": ("deadline_s", 0.05, "SEASNAKE_DEADLINE_S"),
        "--max-steps": ("max_steps", None, "SEASNAKE_MAX_STEPS"),
        "--actor-id": ("actor_id", None, "SEASNAKE_ACTOR_ID"),
    },
    "actor window": {
        "--window": ("window", None, "SEASNAKE_WINDOW"),
        "--replica": ("replica", 0, "SEASNAKE_REPLICA"),
        "--body-id": ("body_id", "body-0", "SEASNAKE_BODY_ID"),
        "--n-steps": ("n_steps", 89, "SEASNAKE_N_STEPS"),
        "--gamma": ("gamma", 0.995, "SEASNAKE_GAMMA"),
        "--entropy-coef": ("entropy_coef", 0.01, "SEASNAKE_ENTROPY_COEF"),
        "--actor-id": ("actor_id", None, "SEASNAKE_ACTOR_ID"),
    },
    "actor offline": {
        "--window": ("window", None, "SEASNAKE_WINDOW"),
        "--episodes": ("episodes", 6, "SEASNAKE_EPISODES"),
        "--length": ("length", 89, "SEASNAKE_LENGTH"),
        "--source": ("trial_source", None, "SEASNAKE_TRIAL_SOURCE"),
        "--seed": ("seed", None, "SEASNAKE_SEED"),
        "--gamma": ("gamma", 0.995, "SEASNAKE_GAMMA"),
        "--entropy-coef": ("entropy_coef", 0.01, "SEASNAKE_ENTROPY_COEF"),
        "--actor-id": ("actor_id", None, "SEASNAKE_ACTOR_ID"),
    },
    "actor recorder": {
        "--seconds": ("seconds", 15.0, "SEASNAKE_SECONDS"),
        "--seed": ("seed", 0, "SEASNAKE_SEED"),
        "--max-trials": ("max_trials", None, "SEASNAKE_MAX_TRIALS"),
        "--actor-id": ("actor_id", None, "SEASNAKE_ACTOR_ID"),
    },
    "actor qlearning": {
        "--trial": ("trial", None, "SEASNAKE_TRIAL"),
        "--out": ("out", None, "SEASNAKE_OUT"),
        "--iterations": ("iterations", 25_000, "SEASNAKE_ITERATIONS"),
        "--joints": ("joints", 3, "SEASNAKE_JOINTS"),
        "--learning-rate": ("learning_rate", 0.5, "SEASNAKE_LEARNING_RATE"),
        "--threshold": ("threshold", 1.0, "SEASNAKE_THRESHOLD"),
        "--stream": ("stream", True, "SEASNAKE_STREAM"),
        "--checkpoint-every": ("checkpoint_every", 25_000, "SEASNAKE_CHECKPOINT_EVERY"),
        "--actor-id": ("actor_id", None, "SEASNAKE_ACTOR_ID"),
    },
    "router": {
        "--listen": ("listen", "tcp/0.0.0.0:7447", "SEASNAKE_ROUTER_LISTEN"),
        "--connect": ("connect", "", "SEASNAKE_ROUTER_CONNECT"),
        "--insecure": ("insecure", False, "SEASNAKE_ROUTER_INSECURE"),
        "--max-gradient-rate": ("max_gradient_rate", 1000.0, "SEASNAKE_ROUTER_MAX_GRADIENT_RATE"),
    },
    "experiment online": {
        "--run": ("run", None, None),
        "--out": ("out", None, None),
        "--budget": ("budget_s", 1800.0, None),
        "--workers": ("workers", None, None),
        "--checkpoint-every": ("checkpoint_every", 500, None),
        "--recorder-seconds": ("recorder_seconds", None, None),
        "--algorithm": ("algorithm", "a3c", None),
        "--start": ("start", "offline", None),
        "--iterations": ("iterations", 80, None),
        "--seed": ("seed", 0, None),
    },
}
#: options that are the bus's (BusSettings, read by common/session_file.client_bus), not the
#: process's settings
BUS_OPTIONS = {"--connect", "--namespace", "--credentials"}


def _command(path: str) -> click.Command:
    command = typer.main.get_command(app)
    for part in path.split():
        command = command.commands[part]  # type: ignore[attr-defined]
    return command


@pytest.mark.parametrize("path", sorted(EXPECTED))
def test_each_option_is_a_settings_field_with_the_same_flag_default_and_variable(path: str):
    command = _command(path)
    options = command.callback.settings_options  # type: ignore[union-attr]
    settings = options.settings
    expected = EXPECTED[path]
    derived = {options.flag_of(name): name for name in options.flags}
    assert set(derived) == set(expected), path
    params = {opt: p for p in command.params for opt in p.opts}
    for flag, (field, default, variable) in expected.items():
        assert derived[flag] == field, (path, flag)
        param = params[flag]
        required = settings.model_fields[field].is_required()
        assert param.required == required, (path, flag)
        if required:
            assert default is None
        else:
            assert param.default is None, f"{path} {flag}: the default belongs to {settings}"
            assert field_default(settings, field) == default, (path, flag)
        if variable is None:
            assert not hasattr(settings, "model_config") or "env_prefix" not in (
                settings.model_config
            ), (path, flag)
        else:
            assert env_var(settings, field) == variable, (path, flag)
            assert f"env {variable}" in (param.help or ""), (path, flag)
        assert (settings.model_fields[field].description or field) in (param.help or "")
    others = {opt for p in command.params for opt in p.opts if opt.startswith("--")}
    assert others - set(expected) <= BUS_OPTIONS, path


def test_an_environment_variable_sets_a_field_and_a_flag_beats_it(monkeypatch) -> None:
    for name in ("LISTEN", "CONNECT", "INSECURE", "MAX_GRADIENT_RATE"):
        monkeypatch.delenv(f"SEASNAKE_ROUTER_{name}", raising=False)
    assert RouterSettings().listen == "tcp/0.0.0.0:7447" and RouterSettings().insecure is False
    monkeypatch.setenv("SEASNAKE_ROUTER_INSECURE", "1")
    monkeypatch.setenv("SEASNAKE_ROUTER_LISTEN", "")  # empty: the default, as click had it
    monkeypatch.setenv("SEASNAKE_ROUTER_CONNECT", "tcp/10.0.0.2:7447")
    monkeypatch.setenv("SEASNAKE_ROUTER_MAX_GRADIENT_RATE", "250")
    settings = RouterSettings()
    assert (settings.insecure, settings.listen) == (True, "tcp/0.0.0.0:7447")
    assert settings.connect == "tcp/10.0.0.2:7447"
    assert settings.max_gradient_rate == 250.0


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["actor", "qlearning", "--trial", "tabular:1", "--out", "x", "--iterations", "0"],
         "--iterations (env SEASNAKE_ITERATIONS)"),
        (["actor", "qlearning", "--trial", "tabular:1", "--out", "x", "--joints", "4"],
         "--joints (env SEASNAKE_JOINTS)"),
        (["actor", "body", "--deadline", "0"], "--deadline (env SEASNAKE_DEADLINE_S)"),
        (["actor", "offline", "--source", "robot"], "--source (env SEASNAKE_TRIAL_SOURCE)"),
        (["experiment", "online", "--run", "r", "--out", "o", "--budget", "0.5"], "--budget"),
    ],
)  # fmt: skip
def test_a_bad_value_is_a_usage_error_naming_its_flag(argv: list[str], message: str) -> None:
    result = CliRunner().invoke(app, argv)
    assert result.exit_code == 2, result.output
    assert message in result.output.replace("\n", " ") or message in " ".join(result.output.split())


def test_a_required_option_is_still_required(tmp_path: Path) -> None:
    result = CliRunner().invoke(app, ["actor", "qlearning", "--out", str(tmp_path)])
    assert result.exit_code == 2 and "--trial" in result.output
    result = CliRunner().invoke(app, ["experiment", "online", "--out", str(tmp_path)])
    assert result.exit_code == 2 and "--run" in result.output


def test_the_router_takes_its_settings_from_the_environment_as_from_flags() -> None:
    """A real ``seasnake router`` configured only by ``SEASNAKE_ROUTER_*`` (as compose.yaml
    configures it) listens where they say, and stops cleanly on SIGTERM."""
    import os
    import signal
    import socket

    from processes import free_endpoint, start, stop, wait_until

    endpoint = free_endpoint()
    env = {**os.environ, "SEASNAKE_ROUTER_LISTEN": endpoint, "SEASNAKE_ROUTER_INSECURE": "1",
           "SEASNAKE_ROUTER_CONNECT": "", "SEASNAKE_CREDENTIALS": ""}  # fmt: skip
    proc = start(["-m", "seasnake.cli.app", "router"], env=env)

    host, port = endpoint.removeprefix("tcp/").rsplit(":", 1)

    def accepts() -> bool:
        assert proc.poll() is None, proc.stdout.read().decode() if proc.stdout else ""
        with socket.socket() as sock:
            sock.settimeout(0.5)
            return sock.connect_ex((host, int(port))) == 0

    try:
        wait_until(accepts, 60, what=f"the router on {endpoint}")
    finally:
        output = stop(proc, signal.SIGTERM)
    assert proc.returncode == 0, output
    assert f"listening on {endpoint}" in output and "insecure" in output
