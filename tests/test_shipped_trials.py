"""The project's own trial database (deploy/trials/hardware-trials.mcap) is what ``seasnake
trials import`` makes of the robot's raw logs (logged arrays exactly, replayed ones to 1e-12),
is installed with the package, and is what compose's replay service (so every preset and
``seasnake up``) ingests."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
from conftest import SHARED_TRIALS

from seasnake.common.trial_db import STEP_ARRAYS, Trial, read_trials, trial_infos
from seasnake.deploy import COMPOSE_FILE, TRIAL_DB
from seasnake.services.launcher.compose import load_services
from seasnake.services.launcher.plan import build_plan
from seasnake.services.launcher.presets import available_presets, load_preset

REPO = Path(__file__).resolve().parents[1]


#: Arrays the import computes by replaying the controller (the shape forces, the commanded
#: angles, the window states): a fresh import on another machine may differ from the shipped
#: one in the last bit (numpy's summation order), so they are compared to 1e-12; every logged
#: array and all metadata are compared exactly.
REPLAYED = ("shape_force", "angles", "window_states")


def _reimport(folders: list[Path], out: Path) -> dict[str, Trial]:
    result = subprocess.run(
        [sys.executable, "-m", "seasnake.cli.app", "trials", "import", *map(str, folders),
         "--out", str(out), "--quiet"],
        capture_output=True, text=True, timeout=240,
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    return {t.name: t for t in read_trials(out)}


def _assert_same_trials(fresh: dict[str, Trial], shipped: dict[str, Trial]) -> None:
    assert sorted(fresh) == sorted(shipped)
    for name, trial in fresh.items():
        other = shipped[name]
        assert trial.metadata() == other.metadata(), name
        for array in STEP_ARRAYS:
            mine, theirs = getattr(trial, array), getattr(other, array)
            if array in REPLAYED:
                np.testing.assert_allclose(mine, theirs, rtol=1e-12, atol=1e-12, err_msg=name)
            else:
                np.testing.assert_array_equal(mine, theirs, err_msg=f"{name} {array}")
        if trial.logged_actions is None:
            assert other.logged_actions is None, name
        else:
            np.testing.assert_array_equal(trial.logged_actions, other.logged_actions, name)


def test_reimporting_the_raw_logs_reproduces_the_shipped_database(
    tmp_path: Path, hardware_trials: Path
) -> None:
    """The example logs in examples/hardware-trials import to their trials of the shipped
    database; with all 16 raw logs beside the clone (CI's ../shared), the whole database."""
    shipped = {t.name: t for t in read_trials(TRIAL_DB)}
    assert len(shipped) == 16
    controllers = [info["controller"] for info in trial_infos(TRIAL_DB)]
    assert controllers.count("compliant") == 8 and controllers.count("learned") == 8
    examples = _reimport([hardware_trials], tmp_path / "examples.mcap")
    assert sorted(examples) == ["forward-50445", "reverse-50639", "reverse-50640"]
    _assert_same_trials(examples, {name: shipped[name] for name in examples})
    if SHARED_TRIALS.is_dir():  # the optional extra source: every raw log
        assert len(list(SHARED_TRIALS.rglob("*.snake"))) == 16
        fresh = tmp_path / "fresh.mcap"
        _assert_same_trials(_reimport([SHARED_TRIALS], fresh), shipped)
        assert trial_infos(fresh) == trial_infos(TRIAL_DB)


def test_the_shipped_example_logs_are_small() -> None:
    files = sorted((REPO / "examples" / "hardware-trials").rglob("*.snake"))
    assert len(files) == 3 and all(f.stat().st_size < 1_000_000 for f in files)
    assert sum(f.stat().st_size for f in files) < 2_000_000


def test_the_shipped_database_opens_in_the_mcap_reader_with_a_record_per_trial() -> None:
    from mcap.reader import make_reader

    with TRIAL_DB.open("rb") as stream:
        reader = make_reader(stream)
        summary = reader.get_summary()
        records = [m.metadata for m in reader.iter_metadata() if m.name == "seasnake.trial"]
    infos = trial_infos(TRIAL_DB)
    assert summary is not None and summary.statistics is not None
    assert summary.statistics.message_count == sum(i["steps"] + 1 for i in infos)
    assert [r["name"] for r in records] == [i["name"] for i in infos]
    assert [r["controller"] for r in records] == [i["controller"] for i in infos]
    assert {r["robot"] for r in records} == {"SEA snake, 16 modules, 6 windows"}
    assert all(r["source_file"].endswith(".snake") and r["date"].startswith("unknown")
               for r in records)  # fmt: skip
    assert records[0]["log_time_start"] == "2000-01-01T00:00:00.000Z"


def test_the_database_is_package_data_next_to_the_compose_file() -> None:
    assert TRIAL_DB.parent.parent == COMPOSE_FILE.parent
    assert TRIAL_DB.is_file() and 1_000_000 < TRIAL_DB.stat().st_size < 10_000_000
    tracked = subprocess.run(
        ["git", "ls-files", "--error-unmatch", str(TRIAL_DB.relative_to(REPO))],
        cwd=REPO, capture_output=True, text=True,
    )  # fmt: skip
    assert tracked.returncode == 0, "deploy/trials/hardware-trials.mcap is not committed"


def test_every_preset_ingests_the_shipped_database(tmp_path: Path) -> None:
    services = load_services(COMPOSE_FILE, env={})
    for name in [*available_presets(COMPOSE_FILE), "full"]:
        plan = build_plan(
            services, load_preset(name, COMPOSE_FILE), router_endpoint="tcp/127.0.0.1:1",
            run_dir=tmp_path,
        )  # fmt: skip
        replay = next(p for p in plan if p.service == "replay")
        ingest = replay.argv[replay.argv.index("--ingest") + 1]
        assert Path(ingest) == TRIAL_DB, name
