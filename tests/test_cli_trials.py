"""``seasnake trials`` end to end, as real processes: import, info, score, episode, bad input."""

from __future__ import annotations

import io
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from test_legacy_log import hostile_snake_bytes, write_snake, write_synthetic_snake

from seasnake.common.legacy_log import read_legacy_log
from seasnake.common.trial_db import read_trials

REPO = Path(__file__).resolve().parents[1]


def seasnake(*args: str | Path, timeout: float = 120) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "seasnake.cli.app", *map(str, args)],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=timeout,
    )


@pytest.fixture(scope="module")
def unseen_logs(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Logs of the robot's format that no other test has seen (fresh seeds, odd gains)."""
    folder = tmp_path_factory.mktemp("unseen")
    write_synthetic_snake(folder / "forward-91001.snake", n_steps=400, seed=101)
    write_synthetic_snake(folder / "reverse-91002.snake", n_steps=260, seed=102, dropout=None)
    write_synthetic_snake(
        folder / "forward-91003.snake", n_steps=220, seed=103, controller="learned"
    )
    return folder


@pytest.fixture(scope="module")
def database(hardware_trials: Path, unseen_logs: Path, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("db") / "trials.mcap"
    result = seasnake("trials", "import", hardware_trials, unseen_logs, "--out", out)
    assert result.returncode == 0, result.stderr
    assert "wrote 6 trials" in result.stderr
    assert "\x1b" not in result.stderr  # no progress bar when stderr is not a terminal
    return out


def _info(database: Path) -> list[dict]:
    result = seasnake("trials", "info", database, "--json")
    assert result.returncode == 0, result.stderr
    return json.loads(result.stdout)["trials"]


def test_info_lists_every_trial_with_its_reproduction(database: Path) -> None:
    trials = _info(database)
    assert len(trials) == 6
    assert all(
        set(t) == {"name", "source", "controller", "steps", "reproduction_error", "verified"}
        for t in trials
    )
    compliant = [t for t in trials if t["controller"] == "compliant"]
    assert len(compliant) == 1 + 2
    assert all(t["reproduction_error"] <= 1e-9 and t["verified"] is True for t in compliant)
    learned = [t for t in trials if t["controller"] == "learned"]
    assert all(t["reproduction_error"] is None and t["verified"] is False for t in learned)
    by_name = {t["name"]: t for t in trials}
    assert by_name["reverse-50639"]["steps"] == 467 and by_name["forward-91001"]["steps"] == 400
    assert by_name["forward-91003"]["controller"] == "learned"
    assert {t["source"] for t in trials} == {"hardware"}


def test_info_says_which_compliant_logs_did_not_reproduce(tmp_path: Path) -> None:
    """A log imported with --allow-unverified is ``verified: false`` in ``info --json`` and
    "unverified" in its human-readable line; a reproduced one ``true`` / "verified"."""
    write_synthetic_snake(tmp_path / "forward-92001.snake", n_steps=60, seed=7)
    write_synthetic_snake(tmp_path / "reverse-92002.snake", n_steps=60, seed=8, tamper=1e-6)
    out = tmp_path / "mixed.mcap"
    result = seasnake("trials", "import", tmp_path, "--allow-unverified", "--out", out)
    assert result.returncode == 0, result.stderr
    by_name = {t["name"]: t for t in _info(out)}
    assert by_name["forward-92001"]["verified"] is True
    assert by_name["reverse-92002"]["verified"] is False
    assert by_name["reverse-92002"]["reproduction_error"] == pytest.approx(1e-6, rel=1e-3)
    text = seasnake("trials", "info", out)
    assert text.returncode == 0, text.stderr
    lines = {line.split()[0]: line for line in text.stdout.splitlines()}
    assert lines["forward-92001"].endswith(" verified")
    assert lines["reverse-92002"].endswith(" unverified")
    assert "reproduction error 1.00e-06" in lines["reverse-92002"]


def _spec_score(positions: np.ndarray) -> float:
    """cycles per metre, written out as the spec says it (loop over pairs, NaN pairs skipped)."""
    distances = []
    for i in range(len(positions) - 177):
        a, b = positions[i], positions[i + 177]
        if np.isnan(a).any() or np.isnan(b).any():
            continue
        distances.append(math.sqrt(sum((b[c] - a[c]) ** 2 for c in range(3))))
    return 1.0 / (sum(distances) / len(distances))


def test_score_matches_the_spec(database: Path, hardware_trials: Path, unseen_logs: Path) -> None:
    result = seasnake("trials", "score", database, "--json")
    assert result.returncode == 0, result.stderr
    report = json.loads(result.stdout)
    assert len(report["trials"]) == 6
    files = {p.stem: p for p in [*hardware_trials.rglob("*.snake"), *unseen_logs.glob("*.snake")]}
    scores = []
    by_controller: dict[str, list[float]] = {}
    for row in report["trials"]:
        log = read_legacy_log(files[row["name"]])
        expected = _spec_score(log.position)
        assert row["cycles_per_m"] == pytest.approx(expected, abs=1e-6), row["name"]
        assert row["controller"] == log.controller, row["name"]
        scores.append(expected)
        by_controller.setdefault(row["controller"], []).append(expected)
    assert report["mean"] == pytest.approx(np.mean(scores), abs=1e-6)
    assert report["variance"] == pytest.approx(np.var(scores), abs=1e-6)
    assert set(report["controllers"]) == {"compliant", "learned"}
    for name, values in by_controller.items():  # each controller on its own
        group = report["controllers"][name]
        assert group["trials"] == len(values)
        assert group["mean"] == pytest.approx(np.mean(values), abs=1e-6)
        assert group["variance"] == pytest.approx(np.var(values), abs=1e-6)
    text = seasnake("trials", "score", database).stdout.splitlines()
    assert text.index("compliant:") < text.index("learned:")
    means = [line for line in text if " mean " in line]
    assert [line.split()[0] for line in means] == ["compliant", "learned"]
    assert float(means[1].split()[2]) == pytest.approx(np.mean(by_controller["learned"]), abs=1e-4)


def _spec_episode(trial, window: int, start: int, length: int) -> dict:
    """The spec's episode indexing, written out step by step."""
    w = 6
    states = [trial.window_states[start + t, window].tolist() for t in range(length)]
    if trial.logged_actions is not None:
        actions = [int(trial.logged_actions[start + t, window]) for t in range(length)]
    else:
        before = trial.initial_shape if start == 0 else trial.desired_shape[start - 1]
        d = [before[window], before[w + window]]
        actions = []
        for t in range(length):
            after = trial.desired_shape[start + t]
            signs = []
            for c, (value, size) in enumerate(((after[window], 0.005), (after[w + window], 0.012))):
                delta = value - d[c]
                sign = 0 if abs(delta) < size / 2 else (1 if delta > 0 else -1)
                d[c] += sign * size
                signs.append(sign)
            actions.append(3 * (signs[0] + 1) + (signs[1] + 1))

    def dist2(k: int) -> float:
        p, o = trial.position[k], trial.position[start]
        return (p[0] - o[0]) ** 2 + (p[2] - o[2]) ** 2

    rewards = [math.tanh(100 * (dist2(start + t + 1) - dist2(start + t))) for t in range(length)]
    return {"states": states, "actions": actions, "rewards": rewards}


@pytest.mark.parametrize(
    "name, window, start", [("reverse-50639", 2, 300), ("forward-91003", 5, 70)]
)
def test_episode_matches_the_spec(database: Path, name: str, window: int, start: int) -> None:
    """The spec's definitions (Eq. 11 from the episode's start, the released code's label
    tracker) stay available as options; the defaults are tests/test_training_signal.py's."""
    result = seasnake(
        "trials", "episode", database, "--trial", name, "--window", window,
        "--start", start, "--length", 89, "--reward", "squared", "--labels", "tracker", "--json",
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    episode = json.loads(result.stdout)
    (trial,) = read_trials(database, names=[name])
    expected = _spec_episode(trial, window, start, 89)
    assert episode["states"] == expected["states"]  # exact, state by state
    assert episode["actions"] == expected["actions"]
    np.testing.assert_allclose(episode["rewards"], expected["rewards"], rtol=0, atol=1e-12)
    assert len(set(episode["actions"])) > 1 or name == "forward-91003"


def test_episode_errors_exit_2(database: Path) -> None:
    result = seasnake("trials", "episode", database, "--trial", "nope", "--window", 0, "--start", 0)
    assert result.returncode == 2 and "no trial named 'nope'" in result.stderr
    result = seasnake(
        "trials", "episode", database, "--trial", "forward-50445", "--window", 0, "--start", 0,
        "--length", 5000,
    )  # fmt: skip
    assert result.returncode == 2 and result.stderr.count("\n") == 1


def test_database_opens_with_the_mcap_reader(database: Path) -> None:
    reader = make_reader(io.BytesIO(database.read_bytes()))
    summary = reader.get_summary()
    for channel in summary.channels.values():
        assert summary.schemas[channel.schema_id].encoding == "jsonschema"
        assert channel.message_encoding == "json"
    assert summary.statistics.channel_message_counts  # indexed, with statistics


@pytest.mark.parametrize("kind", ["hostile", "truncated", "garbage"])
def test_bad_logs_exit_2_with_one_line_and_no_output(
    kind: str, tmp_path: Path, hardware_trials: Path
) -> None:
    marker = tmp_path / "payload-ran"
    good = hardware_trials / "compliant" / "reverse-50639.snake"
    data = {
        "hostile": lambda: hostile_snake_bytes(marker),
        "truncated": lambda: good.read_bytes()[:100_000],
        "garbage": lambda: np.random.default_rng(7).bytes(50_000),
    }[kind]()
    bad = write_snake(tmp_path / f"{kind}.snake", data)
    out = tmp_path / "out" / "db.mcap"
    out.parent.mkdir()
    result = seasnake("trials", "import", good, bad, "--out", out, "--quiet")
    assert result.returncode == 2
    lines = result.stderr.splitlines()
    assert len(lines) == 1 and str(bad) in lines[0], result.stderr
    assert list(out.parent.iterdir()) == []  # no output file, no temporary left behind
    assert not marker.exists()


def test_two_logs_with_one_name_exit_2(tmp_path: Path, hardware_trials: Path) -> None:
    """Trials are named by their file's stem, so two logs with one stem would be ambiguous."""
    good = hardware_trials / "compliant" / "reverse-50639.snake"
    twin = tmp_path / "copy" / good.name
    twin.parent.mkdir()
    twin.write_bytes((hardware_trials / "learned" / "reverse-50640.snake").read_bytes())
    out = tmp_path / "db.mcap"
    result = seasnake("trials", "import", good, twin.parent, "--out", out, "--quiet")
    assert result.returncode == 2 and result.stderr.count("\n") == 1
    assert "two logs named 'reverse-50639'" in result.stderr and not out.exists()
