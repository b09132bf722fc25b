"""The shared settings helper: environment, flags on top, derived options, the settings record."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Annotated

import pytest
import typer
from pydantic import Field, SecretStr, ValidationError
from pydantic_settings import SettingsConfigDict
from typer.testing import CliRunner

from seasnake.common.settings import (
    RUN_DIR_ENV,
    Flag,
    ProcessSettings,
    option,
    option_default_conflicts,
    read_effective_settings,
    run_directory,
    settings_command,
    write_effective_settings,
)


class ExampleSettings(ProcessSettings):
    model_config = SettingsConfigDict(env_prefix="SEASNAKE_EXAMPLE_")

    capacity: int = Field(default=5, ge=1, description="things kept")
    data_dir: Path = Field(default=Path("runs/example"), description="where things live")
    token: SecretStr = Field(default=SecretStr("hunter2"))


def _app() -> typer.Typer:
    def main(
        capacity: Annotated[int | None, option(ExampleSettings, "capacity")] = None,
        data: Annotated[Path | None, option(ExampleSettings, "data_dir", "--data")] = None,
    ) -> None:
        settings = ExampleSettings.from_flags(capacity=capacity, data_dir=data)
        typer.echo(json.dumps(settings.model_dump(mode="json")))

    app = typer.Typer()
    app.command()(main)
    return app


def _run(args: list[str], env: dict[str, str] | None = None) -> dict:
    result = CliRunner().invoke(_app(), args, env=env)
    assert result.exit_code == 0, result.output
    return json.loads(result.output)


def test_a_flag_beats_the_environment_which_beats_the_default(monkeypatch) -> None:
    monkeypatch.delenv("SEASNAKE_EXAMPLE_CAPACITY", raising=False)
    assert _run([])["capacity"] == 5
    assert _run([], env={"SEASNAKE_EXAMPLE_CAPACITY": "9"})["capacity"] == 9
    assert _run(["--capacity", "3"], env={"SEASNAKE_EXAMPLE_CAPACITY": "9"})["capacity"] == 3
    assert _run(["--data", "/elsewhere"])["data_dir"] == "/elsewhere"


def test_the_option_help_shows_the_fields_default_and_variable() -> None:
    result = CliRunner().invoke(_app(), ["--help"], env={"COLUMNS": "200"})
    assert "things kept (default: 5; env SEASNAKE_EXAMPLE_CAPACITY)" in result.output
    assert "--data " in result.output and "SEASNAKE_EXAMPLE_DATA_DIR" in result.output


def test_invalid_values_are_refused_by_the_settings_class() -> None:
    with pytest.raises(ValidationError):
        ExampleSettings.from_flags(capacity=0)
    assert CliRunner().invoke(_app(), ["--capacity", "0"]).exit_code != 0


def test_literal_cli_defaults_that_drift_are_reported() -> None:
    def drifting(capacity: int = typer.Option(4), data_dir: Path = Path("runs/example")) -> None:
        pass

    def agreeing(capacity: Annotated[int, typer.Option()] = 5, other: int = 1) -> None:
        pass

    conflicts = option_default_conflicts(drifting, ExampleSettings)
    assert len(conflicts) == 1 and "capacity=4" in conflicts[0]
    assert option_default_conflicts(agreeing, ExampleSettings) == []
    assert option_default_conflicts(agreeing, ExampleSettings, {"other": "capacity"}) != []


def test_the_effective_settings_are_written_into_the_run_directory(tmp_path, monkeypatch) -> None:
    settings = ExampleSettings(capacity=7)
    assert write_effective_settings(None, "example", settings) is None
    path = write_effective_settings(tmp_path, "actor/1", settings, extra={"argv": ["x"]})
    assert path == tmp_path / "settings" / "actor_1.json"
    document = read_effective_settings(tmp_path, "actor/1")
    assert document["process"] == "actor/1" and document["pid"] == os.getpid()
    assert document["argv"] == ["x"]
    assert document["settings"]["ExampleSettings"]["capacity"] == 7
    assert document["settings"]["ExampleSettings"]["token"] == "**********"  # never the secret
    assert list((tmp_path / "settings").iterdir()) == [path]  # no temporary left behind

    monkeypatch.delenv(RUN_DIR_ENV, raising=False)
    assert run_directory(tmp_path / "fallback") == tmp_path / "fallback"
    monkeypatch.setenv(RUN_DIR_ENV, str(tmp_path / "run"))
    assert run_directory(tmp_path / "fallback") == tmp_path / "run"
    assert ExampleSettings.env_var("data_dir") == "SEASNAKE_EXAMPLE_DATA_DIR"


def test_settings_command_names_each_field_once_and_keeps_the_command_s_own_options() -> None:
    seen: list[tuple[ExampleSettings, bool]] = []

    @settings_command(ExampleSettings, "capacity", Flag("data_dir", "--data", "-d"))
    def main(settings: ExampleSettings, verbose: bool = False) -> None:
        seen.append((settings, verbose))

    app = typer.Typer()
    app.command()(main)
    runner = CliRunner()
    env = {"SEASNAKE_EXAMPLE_CAPACITY": "7", "SEASNAKE_EXAMPLE_DATA_DIR": "/from/env"}
    assert runner.invoke(app, [], env=env).exit_code == 0
    assert (
        runner.invoke(app, ["--capacity", "9", "-d", "/flag", "--verbose"], env=env).exit_code == 0
    )
    (from_env, quiet), (from_flags, verbose) = seen
    assert (from_env.capacity, from_env.data_dir, quiet) == (7, Path("/from/env"), False)
    assert (from_flags.capacity, from_flags.data_dir, verbose) == (9, Path("/flag"), True)
    bad = runner.invoke(app, ["--capacity", "0"])
    assert bad.exit_code == 2 and "--capacity (env SEASNAKE_EXAMPLE_CAPACITY)" in " ".join(
        bad.output.split()
    )
    helps = {p.name: p.help for p in typer.main.get_command(app).params}
    assert helps["capacity"] == "things kept (default: 5; env SEASNAKE_EXAMPLE_CAPACITY)"
    assert main.settings_options.flag_of("data_dir") == "--data"
