"""The command line for a newcomer: help that reads at 80 columns, every preset listed, and
argument mistakes reported before torch or PyBullet load."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest
from processes import REPO

from seasnake.deploy import COMPOSE_FILE
from seasnake.services.launcher.presets import available_presets


def _help(*args: str, columns: int = 80) -> str:
    env = {**os.environ, "COLUMNS": str(columns)}
    env.pop("TYPER_USE_RICH", None)
    result = subprocess.run(
        [sys.executable, "-m", "seasnake.cli.app", *args, "--help"],
        cwd=REPO, env=env, capture_output=True, text=True, timeout=240,
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    return result.stdout


def test_help_reads_at_80_columns_with_whole_words() -> None:
    for args in (["learner"], ["replay"], ["up"], ["eval"], ["export"], ["trials", "score"]):
        text = _help(*args)
        assert "…" not in text, args
        assert all(len(line) <= 80 for line in text.splitlines()), args
    assert "SEASNAKE_LEARNER_CHECKPOINT_DIR" in _help("learner")
    assert "SEASNAKE_LEARNER_KIND" in _help("learner")


def test_up_help_lists_every_preset_of_the_folder() -> None:
    presets = available_presets(COMPOSE_FILE)
    assert len(presets) >= 8
    text = " ".join(_help("up", columns=400).split())  # one line per option: no wrapping
    for name in [*presets, "full"]:
        assert name in text, name
    listed = text.split("deploy/presets/ (", 1)[1].split(")", 1)[0]
    assert listed.split(", ") == presets


PROBE = """
import json, sys, time
started = time.monotonic()
sys.argv = ["seasnake", *json.loads(sys.argv[1])]
from seasnake.cli.app import main
try:
    main()
    code = 0
except SystemExit as exit:
    code = exit.code
print(json.dumps({"code": code, "seconds": time.monotonic() - started,
                  "heavy": sorted(m for m in ("torch", "pybullet") if m in sys.modules)}))
"""


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["up", "-p", "nonsense"], "no preset 'nonsense'"),
        (["eval", "--policy", "/nonexistent/policy.pt"], "no such checkpoint"),
        (["eval", "--policy", "compliant", "--compare", "/nonexistent"], "no such checkpoint"),
        (["eval-track", "--policy", "/nonexistent/policy.pt"], "no such checkpoint"),
        (["export", "/nonexistent/policy.pt"], "no such checkpoint"),
    ],
)
def test_argument_mistakes_are_reported_before_heavy_imports(args: list[str], message: str) -> None:
    result = subprocess.run(
        [sys.executable, "-c", PROBE, json.dumps(args)],
        cwd=REPO, capture_output=True, text=True, timeout=240,  # a starved, loaded machine
    )  # fmt: skip
    outcome = json.loads(result.stdout.strip().splitlines()[-1])
    assert outcome["code"] == 2, result.stderr
    assert message in result.stderr
    assert outcome["heavy"] == [], f"{args} imported {outcome['heavy']} before failing"
