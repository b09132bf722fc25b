"""Trials in the replay server: ingest of the hardware logs, idempotency, uploads, restarts, and
episodes identical to `seasnake trials episode` for the same (trial, window, start)."""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import processes
import pytest
from conftest import free_port
from replay_helpers import running_server

from seasnake.common.hardware_import import import_snake_file
from seasnake.common.keys import Keys
from seasnake.common.messages.replay import EpisodeRequest
from seasnake.common.trial_db import trials_to_bytes, write_trials
from seasnake.common.window_mdp import cut_episode, valid_starts
from seasnake.services.replay.client import ReplayClient

FILES = (
    "compliant/reverse-50639.snake",
    "learned/reverse-50640.snake",
    "learned/forward-50445.snake",
)


@pytest.fixture(scope="module")
def logs(hardware_trials) -> list[Path]:
    return [hardware_trials / name for name in FILES]


@pytest.fixture(scope="module")
def trials(logs):
    return {trial.name: trial for trial in (import_snake_file(path) for path in logs)}


def wait_trials(replay: ReplayClient, count: int) -> dict:
    def check():
        status = replay.status()
        return status if status and status["trials"] == count else None

    return processes.wait_until(check, 60, what=f"{count} trials in the replay status")


def seasnake(*args: str, env: dict) -> subprocess.CompletedProcess:
    command = [sys.executable, "-m", "seasnake.cli.app", *args]
    return subprocess.run(command, env=env, capture_output=True, text=True, timeout=120)


def test_ingest_sample_and_restart(bus_env, bus_session, namespace, tmp_path, logs, trials):
    data = tmp_path / "data"
    replay = ReplayClient(bus_session, Keys(namespace), timeout=20.0)
    # ingest requests over the bus read only below the import root (the hardware trials here)
    root = ("--import-root", str(logs[0].parents[1]))
    with running_server(bus_env, data, "--ingest", str(logs[0]), "--ingest", str(logs[2]), *root):
        status = wait_trials(replay, 2)
        assert status["steps"] == sum(trials[p.stem].steps for p in (logs[0], logs[2]))

        # into the running server: one new file, two already stored (idempotent by content)
        done = seasnake("replay", "ingest", *map(str, logs), "--json", env=bus_env)
        assert done.returncode == 0, done.stderr
        report = json.loads(done.stdout)
        assert report["stored"] == [logs[1].stem] and sorted(report["duplicates"]) == sorted(
            [logs[0].stem, logs[2].stem]
        )
        wait_trials(replay, 3)

        # the deterministic form: exactly the cutter's episode
        for name, window, start in [
            ("reverse-50639", 2, 100),
            ("forward-50445", 5, 37),
            ("reverse-50640", 0, 0),
        ]:
            request = EpisodeRequest(trial=name, window=window, start=start)
            header, arrays = replay.sample_episodes(request)
            expected = cut_episode(trials[name], window, start)
            assert header.error == "" and (header.trials, header.windows) == ([name], [window])
            np.testing.assert_array_equal(arrays["states"][0], expected.states)
            np.testing.assert_array_equal(arrays["actions"][0], expected.actions)
            np.testing.assert_array_equal(arrays["rewards"][0], expected.rewards)

        # uniform sampling, all windows, filtered by controller: every episode is the cutter's
        request = EpisodeRequest(count=4, controller="compliant", seed=11)
        header, arrays = replay.sample_episodes(request)
        assert arrays["states"].shape == (24, 89, 7) and header.windows == list(range(6)) * 4
        for k, (name, window, start) in enumerate(
            zip(header.trials, header.windows, header.starts, strict=True)
        ):
            assert trials[name].controller == "compliant"
            assert start in valid_starts(trials[name])
            expected = cut_episode(trials[name], window, start)
            np.testing.assert_array_equal(arrays["states"][k], expected.states)
            np.testing.assert_array_equal(arrays["rewards"][k], expected.rewards)
        header, arrays = replay.sample_episodes(EpisodeRequest(count=3, window=1, source="sim"))
        assert header.error.startswith("bad_sample") and "source=sim" in header.error
        header, _ = replay.sample_episodes(EpisodeRequest(count=4096))  # 24576 episodes
        assert header.error.startswith("bad_sample") and "ask for fewer" in header.error
        header, _ = replay.sample_episodes(EpisodeRequest(trial="nope", window=0, start=0))
        assert "no trial named 'nope'" in header.error
        header, _ = replay.sample_episodes(
            EpisodeRequest(trial="reverse-50639", window=0, start=10_000)
        )
        assert header.error.startswith("bad_sample")

        # an upload of a database (a renamed copy is new content, the same bytes again are not)
        copy = dataclasses.replace(trials["reverse-50639"], name="reverse-50639-copy")
        database = trials_to_bytes([copy])
        assert replay.upload_trials(database, actor_id="rec", seq=0).status == "stored"
        assert replay.upload_trials(database, actor_id="rec", seq=1).status == "duplicate"
        bad = replay.upload_trials(b"not a trial database", actor_id="rec", seq=2)
        assert (bad.status, bad.reason) == ("rejected", "bad_trials")
        status = wait_trials(replay, 4)
        assert status["rejected"]["bad_trials"] == 1 and status["files"] == 3

    with running_server(bus_env, data, *root):  # restart: the trials come back from their files
        status = wait_trials(replay, 4)
        assert status["recovery"]["trial_files"] == 3
        again = replay.ingest(logs)
        assert again["stored"] == [] and len(again["duplicates"]) == 3


def test_cli_sample_prints_what_trials_episode_prints(
    bus_env, bus_session, namespace, tmp_path, logs, trials
):
    database = tmp_path / "db.mcap"
    write_trials(database, [trials["reverse-50639"]])
    away = seasnake("replay", "ingest", str(database), env=bus_env)  # no server yet
    assert away.returncode == 3 and "no replay server answered" in away.stderr
    no_router = {**bus_env, "SEASNAKE_ZENOH_CONNECT": f"tcp/127.0.0.1:{free_port()}"}
    sample = ["sample", "--trial", "x", "--window", "0", "--start", "0"]
    for command in (["ingest", str(database)], sample):
        result = seasnake("replay", *command, env=no_router)
        assert result.returncode == 3 and result.stderr.count("\n") == 1, result.stderr
        assert "cannot reach the Zenoh router" in result.stderr
    replay = ReplayClient(bus_session, Keys(namespace), timeout=20.0)
    with running_server(bus_env, tmp_path / "data"):
        args = ["--trial", "reverse-50639", "--window", "3", "--start", "211", "--length", "40"]
        local = seasnake("trials", "episode", str(database), *args, "--json", env=bus_env)
        assert local.returncode == 0, local.stderr
        wait_trials(replay, 0)
        # asked before replay holds any trial, the command waits (rate-limited) for the upload
        command = [sys.executable, "-m", "seasnake.cli.app", "replay", "sample", *args, "--json"]
        waiting = subprocess.Popen(command, env=bus_env, stdout=subprocess.PIPE, text=True)
        try:
            processes.wait_until(
                lambda: (replay.status() or {}).get("rate_limited", 0) >= 2, 60, 0.2,
                what="the waiting command's rate-limited requests",
            )  # fmt: skip
            assert waiting.poll() is None
            stored = replay.upload_trials([trials["reverse-50639"]], actor_id="rec", seq=0)
            assert stored.status == "stored"
            out, _ = waiting.communicate(timeout=120)
        finally:
            waiting.kill()
        assert waiting.returncode == 0 and out == local.stdout
        remote = seasnake("replay", "sample", *args, "--json", "--wait", "0", env=bus_env)
        assert remote.returncode == 0 and remote.stdout == local.stdout
        assert len(json.loads(remote.stdout)["actions"]) == 40
        missing = seasnake(
            "replay", "sample", "--trial", "x", "--window", "0", "--start", "0", env=bus_env
        )
        assert missing.returncode == 2 and "no trial named 'x'" in missing.stderr
