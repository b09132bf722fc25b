"""The replay learner (``--kind ddpg``) with exploring actors: real router, replay, learner and
actor processes; kill -9 and resume; bad batches counted."""

from __future__ import annotations

import json
import os
import signal
from pathlib import Path

import numpy as np
import pytest
from processes import service, start, stop, wait_until

from seasnake.common.bus import query_bytes, query_json
from seasnake.common.checkpoints import latest_checkpoint, load_checkpoint, load_policy
from seasnake.common.codec import decode
from seasnake.common.deterministic_actor import DeterministicActor
from seasnake.common.keys import Keys
from seasnake.common.messages.learner import WeightsMessage
from seasnake.services.learner.ddpg import DDPGSettings
from seasnake.services.learner.replay_learner import ReplayDDPGLearner
from seasnake.services.learner.settings import LearnerSettings

ENV = "Pendulum-v1"
SMALL = {"actor_hidden": [32, 32], "critic_hidden": [32, 32], "batch_size": 64}
SPI = 32.0


def _learner(bus_env: dict[str, str], directory: Path):
    env = dict(bus_env, SEASNAKE_LEARNER_DDPG__ALGORITHM="td3")
    return start(
        [
            "-m",
            "seasnake.services.learner",
            "--kind",
            "ddpg",
            "--env",
            ENV,
            "--ddpg",
            json.dumps(SMALL),
            "--replay-batches",
            "2",
            "--checkpoint-dir",
            str(directory),
            "--checkpoint-every-updates",
            "40",
            "--checkpoint-every-s",
            "0",
            "--keep-checkpoints",
            "3",
            "--tensorboard-dir",
            str(directory.parent / "tensorboard"),
        ],
        env=env,
    )


def _status(session, key: str, predicate, what: str, deadline_s: float = 120) -> dict:
    def check() -> dict | None:
        doc = query_json(session, key, timeout=2.0)
        return doc if doc is not None and predicate(doc) else None

    return wait_until(check, deadline_s=deadline_s, interval_s=0.2, what=what)


def test_exploring_actor_and_replay_learner_train_and_survive_kill_9(
    bus_env, bus_session, bus_settings, tmp_path: Path
) -> None:
    keys = Keys(bus_settings.namespace)
    table = {"name": ENV, "min_size_to_sample": 256, "samples_per_insert": SPI, "error_buffer": 256}
    replay_env = dict(
        bus_env, SEASNAKE_REPLAY_TABLES=json.dumps([table]), SEASNAKE_REPLAY_SAMPLE_TIMEOUT_S="0.2"
    )
    run_dir = tmp_path / "run"
    actor_env = dict(
        bus_env,
        SEASNAKE_EXPLORE="true",
        SEASNAKE_EXPLORATION=json.dumps({"noise": "ou", "random_steps": 200}),
        SEASNAKE_RUN_DIR=str(run_dir),  # the actor logs its episodes there
    )
    replay_args = ["-m", "seasnake.cli.app", "replay", "--data-dir", str(tmp_path / "replay")]
    actor_args = ["-m", "seasnake.cli.app", "actor", "env", "--env", ENV, "--seed", "3"]
    checkpoints = tmp_path / "checkpoints"
    with service(replay_args, env=replay_env), service(actor_args, env=actor_env):
        learner = _learner(bus_env, checkpoints)
        try:
            doc = _status(
                bus_session,
                keys.learner_status,
                lambda d: d["version"] >= 100 and (d["checkpoint"]["version"] or 0) >= 80,
                "100 updates sampled from replay and a checkpoint",
            )
        finally:
            os.killpg(learner.pid, signal.SIGKILL)
            learner.wait(timeout=20)
        killed_at = doc["version"]
        section = doc["learner"]
        assert doc["kind"] == "ddpg" and section["algorithm"] == "td3"
        assert doc["model"]["policy"] == "deterministic"
        assert section["sampled"] >= 100 * 64
        assert section["rejected_total"] == 0, section["rejected"]
        assert section["actor_updates"] in (section["updates"] // 2, section["updates"] // 2 + 1)
        assert all(v is not None and np.isfinite(v) for v in section["losses"].values())
        assert doc["gradients"]["received"] == 0  # exploring actors send no gradients
        # the table's limiter: samples per insert stay under its ratio (plus the error buffer)
        replay = query_json(bus_session, keys.replay_status, timeout=5.0)
        assert replay is not None
        stats = replay["tables"][ENV]
        assert stats["sampled"] <= SPI * (stats["inserted"] - 256) + 256 + 1
        assert section["samples_per_insert"] is None or section["samples_per_insert"] <= SPI + 1

        saved = latest_checkpoint(checkpoints)
        assert saved is not None
        payload = load_checkpoint(saved)
        assert killed_at - payload["version"] <= 40  # lost at most the checkpoint interval
        state = payload["optimizer_state"]["ddpg"]
        for part in (
            "actor",
            "critics",
            "actor_target",
            "critics_target",
            "actor_optimizer",
            "critic_optimizer",
        ):
            assert state[part], part
        policy = load_policy(saved)
        assert isinstance(policy, DeterministicActor)

        learner = _learner(bus_env, checkpoints)
        try:
            doc = _status(bus_session, keys.learner_status, lambda d: True, "the restarted learner")
            assert doc["resumed_from"] == str(saved)
            assert doc["version"] >= payload["version"]
            reply = query_bytes(bus_session, keys.learner_weights, b"", timeout=5.0)
            header, arrays = decode(reply[0], WeightsMessage)
            if header.version == payload["version"]:
                assert arrays["params"].tobytes() == policy.flat_params().tobytes()
            _status(
                bus_session,
                keys.learner_status,
                lambda d: d["version"] >= payload["version"] + 20,
                "training to continue after the restart",
            )
            # the seed's per-episode metrics of the exploring actor (JSON lines, TensorBoard)
            lines = wait_until(
                lambda: _episode_lines(run_dir), deadline_s=120, what="an episode logged"
            )
        finally:
            output = stop(learner, signal.SIGTERM)
        assert learner.returncode == 0, output[-3000:]
    first = lines[0]
    assert first["length"] == 200 and first["success"] is False  # Pendulum only truncates
    assert first["accuracy"] == 0.0 and np.isfinite(first["return"])
    assert [line["episode"] for line in lines] == list(range(1, len(lines) + 1))
    assert list((run_dir / "tensorboard").iterdir()), "no actor TensorBoard folder"
    # the learner's TensorBoard: the mean Q of its batches (the seed's "mean Q" curve)
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    scalars = EventAccumulator(str(tmp_path / "tensorboard"), size_guidance={"scalars": 0})
    scalars.Reload()
    assert {"ddpg/mean_q", "ddpg/loss_critic"} <= set(scalars.Tags()["scalars"])
    assert all(np.isfinite(e.value) for e in scalars.Scalars("ddpg/mean_q"))


def _episode_lines(run_dir: Path) -> list[dict] | None:
    files = list((run_dir / "episodes").glob("*.jsonl"))
    lines = [json.loads(x) for f in files for x in f.read_text().splitlines() if x.endswith("}")]
    return lines or None


def _arrays(n: int, seed: int = 0) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    return {
        "obs": rng.normal(size=(n, 3)).astype(np.float32),
        "action": rng.uniform(-2, 2, size=(n, 1)).astype(np.float32),
        "reward": rng.normal(size=n).astype(np.float32),
        "next_obs": rng.normal(size=(n, 3)).astype(np.float32),
        "terminated": np.zeros(n, bool),
        "truncated": np.zeros(n, bool),
    }


@pytest.mark.parametrize(
    ("spoil", "reason"),
    [
        (lambda a: a["obs"].__setitem__((5, 1), np.nan), "not_finite"),
        (lambda a: a.update(next_obs=a["next_obs"][:, :2]), "wrong_shape"),
        (lambda a: a.update(action=np.full((128, 1), 9.0, np.float32)), "action_out_of_bounds"),
        (lambda a: a.pop("reward"), "missing"),
    ],
)
def test_bad_batches_are_rejected_and_counted_never_learned(spoil, reason: str) -> None:
    settings = LearnerSettings(kind="ddpg", env=ENV, ddpg=DDPGSettings(**SMALL), replay_batches=2)
    kind = ReplayDDPGLearner(settings)
    before = kind.weights().copy()
    bad = _arrays(128)
    spoil(bad)
    assert kind.learn_from(bad) == 0
    assert kind.status()["rejected"] == {reason: 1} and kind.version == 0
    np.testing.assert_array_equal(kind.weights(), before)
    assert kind.learn_from(_arrays(128, seed=1)) == 2  # two batches of 64: two updates
    assert kind.version == 2 and not np.array_equal(kind.weights(), before)
    assert kind.status()["rejected_total"] == 1


def test_the_ddpg_kind_needs_a_continuous_env() -> None:
    with pytest.raises(ValueError, match="needs --env"):
        ReplayDDPGLearner(LearnerSettings(kind="ddpg"))
    with pytest.raises(ValueError, match="Box actions"):
        ReplayDDPGLearner(LearnerSettings(kind="ddpg", env="CartPole-v1"))


def test_dict_observations_of_the_camera_are_refused_with_a_clear_error() -> None:
    """SnakeTarget-v0 with camera=True gives a Dict (image, state): the learner's spec, the
    in-process loop and the exploring actor's check refuse it, naming the keys and the fix
    (the CLI's refusal: ``tests/test_cli_errors.py``)."""
    import gymnasium as gym

    from seasnake.common.deterministic_actor import deterministic_spec
    from seasnake.common.flat_observation import flat_observation_dim
    from seasnake.services.learner.ddpg_local import train_local

    env = gym.make("seasnake/SnakeTarget-v0", camera=True)
    try:
        with pytest.raises(ValueError, match="Box observation"):
            deterministic_spec(env.observation_space, env.action_space, (8, 8))
        with pytest.raises(ValueError, match=r"Dict \(image, state\).*camera=false"):
            flat_observation_dim(env.observation_space, "an exploring actor")
    finally:
        env.close()
    with pytest.raises(ValueError, match=r"train_local .*Dict \(image, state\)"):
        train_local("seasnake/SnakeTarget-v0", 10, env_kwargs={"camera": True})
    assert flat_observation_dim(gym.make("seasnake/SnakeTarget-v0").observation_space, "x") == 29
