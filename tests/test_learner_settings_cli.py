"""One way to configure the learner and every actor kind: each process's settings class is the
only place a default is written, its CLI options are derived from it, and each process records
its effective settings in the run directory at start."""

from __future__ import annotations

import inspect
from pathlib import Path

import pytest
from processes import start, stop, wait_until
from typer.testing import CliRunner

from seasnake.cli.actor import COMMANDS
from seasnake.cli.app import app
from seasnake.cli.learner import FLAG_FIELDS, learner
from seasnake.common.settings import option_default_conflicts, read_effective_settings
from seasnake.common.window_mdp import EPISODE_LENGTH, N_ACTIONS, STATE_SIZE
from seasnake.services.actors.settings import A3CSettings, EnvActorSettings, OfflineActorSettings
from seasnake.services.learner.settings import LearnerSettings

BUS_FLAGS = {"connect", "namespace", "credentials", "log_level"}  # BusSettings / logging


def test_every_learner_setting_is_a_flag_and_every_flag_a_setting() -> None:
    parameters = set(inspect.signature(learner).parameters) - BUS_FLAGS
    assert set(FLAG_FIELDS) == parameters
    assert set(FLAG_FIELDS.values()) == set(LearnerSettings.model_fields)
    assert option_default_conflicts(learner, LearnerSettings, FLAG_FIELDS) == []


@pytest.mark.parametrize("name", sorted(COMMANDS))
def test_every_actor_flag_is_a_field_of_its_settings_class(name: str) -> None:
    command, settings, renamed = COMMANDS[name]
    for parameter in set(inspect.signature(command).parameters) - BUS_FLAGS:
        assert renamed.get(parameter, parameter) in settings.model_fields, (name, parameter)
        default = inspect.signature(command).parameters[parameter].default
        assert default is None, f"{name} --{parameter}: the default belongs to {settings}"
    assert option_default_conflicts(command, settings, renamed) == []


def test_flags_beat_environment_variables_which_beat_the_defaults(monkeypatch) -> None:
    for var in ("SEASNAKE_GAMMA", "SEASNAKE_LEARNER_CLIENT__MAX_AHEAD", "SEASNAKE_LENGTH"):
        monkeypatch.delenv(var, raising=False)
    assert EnvActorSettings().gamma == A3CSettings().gamma == 0.995
    monkeypatch.setenv("SEASNAKE_GAMMA", "0.9")
    monkeypatch.setenv("SEASNAKE_LEARNER_CLIENT__MAX_AHEAD", "5")
    assert EnvActorSettings().gamma == 0.9 and EnvActorSettings().a3c().gamma == 0.9
    assert EnvActorSettings().learner_client.max_ahead == 5
    assert EnvActorSettings.from_flags(gamma=0.5, n_steps=None).gamma == 0.5
    assert OfflineActorSettings.from_flags(length=40).a3c().n_steps == 40
    result = CliRunner().invoke(app, ["actor", "window", "--window", "99"])
    assert result.exit_code == 2 and "less than 64" in result.output


def test_the_paper_mdp_constants_come_from_window_mdp() -> None:
    from seasnake.common.model import window_policy_spec

    spec = window_policy_spec()
    assert (spec.obs_dim, spec.n_actions) == (STATE_SIZE, N_ACTIONS) == (7, 9)
    assert A3CSettings().n_steps == OfflineActorSettings().length == EPISODE_LENGTH == 89


def test_learner_and_actor_write_their_effective_settings_at_start(
    tmp_path: Path, bus_env: dict[str, str]
) -> None:
    env = {**bus_env, "SEASNAKE_RUN_DIR": str(tmp_path), "SEASNAKE_GAMMA": "0.99"}
    procs = [
        start(["-m", "seasnake.cli.app", "learner", "--env", "CartPole-v1", "--lr", "0.002"],
              env=env),
        start(["-m", "seasnake.cli.app", "actor", "env", "--env", "CartPole-v1", "--actor-id",
               "rec-1", "--n-steps", "5"], env=env),
    ]  # fmt: skip
    try:
        files = [tmp_path / "settings" / "learner.json", tmp_path / "settings" / "rec-1.json"]
        wait_until(lambda: all(f.exists() for f in files), 60, what="both settings records")
    finally:
        for proc in procs:
            stop(proc)
    learner_doc = read_effective_settings(tmp_path, "learner")
    assert learner_doc["settings"]["LearnerSettings"]["lr"] == 0.002
    assert learner_doc["settings"]["LearnerSettings"]["kind"] == "a3c"
    assert learner_doc["settings"]["BusSettings"]["namespace"] == env["SEASNAKE_NAMESPACE"]
    actor_doc = read_effective_settings(tmp_path, "rec-1")
    fields = actor_doc["settings"]["EnvActorSettings"]
    assert (fields["gamma"], fields["n_steps"], fields["env_id"]) == (0.99, 5, "CartPole-v1")
    assert fields["learner_client"]["max_ahead"] == 2 and actor_doc["kind"] == "env"
