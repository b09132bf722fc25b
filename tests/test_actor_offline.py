"""Offline and recorder actors against the real replay server and learner: offline workers learn
from the hardware trials' episodes, the recorder grows the trial database online."""

from __future__ import annotations

import json
import math
from pathlib import Path

from processes import start, stop, wait_until

from seasnake.common.bus import query_json
from seasnake.common.keys import Keys
from seasnake.deploy import TRIAL_DB


def _record(status: dict, actor_id: str) -> dict:
    return next((a for a in status["actors"] if a["id"] == actor_id), {})


def test_offline_workers_learn_from_trials_and_the_recorder_adds_trials(
    tmp_path: Path, bus_env: dict[str, str], bus_session, namespace: str
) -> None:
    keys = Keys(namespace)
    procs = {
        "learner": start(["-m", "seasnake.cli.app", "learner"], env=bus_env),
        "replay": start(
            ["-m", "seasnake.cli.app", "replay", "--data-dir", str(tmp_path / "rp"),
             "--ingest", str(TRIAL_DB)],
            env=bus_env,
        ),
    }  # fmt: skip
    try:
        ingested = wait_until(
            lambda: (r := query_json(bus_session, keys.replay_status, 1.0))
            and r["trials"] >= 16 and r,
            90, interval_s=0.3, what="the hardware trials ingested",
        )  # fmt: skip
        wait_until(lambda: query_json(bus_session, keys.learner_status, 1.0), 60, what="learner")
        procs["offline"] = start(
            ["-m", "seasnake.services.actors", "offline", "--window", "2", "--actor-id", "off-2",
             "--seed", "1"],
            env=bus_env,
        )  # fmt: skip
        procs["recorder"] = start(
            ["-m", "seasnake.services.actors", "recorder", "--seconds", "2", "--max-trials", "1",
             "--actor-id", "rec"],
            env=bus_env,
        )  # fmt: skip
        # a slow online snake beside the fast offline worker: staleness counts in each actor's
        # own updates (services/learner/freshness.py), so none of its ~2-s rollouts' gradients
        # is stale however many versions the offline worker adds meanwhile
        procs["env"] = start(
            ["-m", "seasnake.services.actors", "env", "--actor-id", "env-1", "--seed", "0",
             "--n-steps", "40", "--env-kwargs", '{"episode_seconds": 5}'],
            env=bus_env,
        )  # fmt: skip
        status = wait_until(
            lambda: (s := query_json(bus_session, keys.learner_status, 1.0))
            and s["version"] >= 50 and _record(s, "env-1").get("applied", 0) >= 3 and s,
            120, interval_s=0.3, what="offline and online gradients applied",
        )  # fmt: skip
        offline = _record(status, "off-2")
        assert offline["alive"] and offline["kind"] == "offline"
        online = _record(status, "env-1")
        print(  # the evidence of docs/protocol.md's staleness policy, with pytest -s
            "staleness evidence:",
            json.dumps({"online": online, "staleness": status["staleness"],
                        "rejected": status["gradients"]["rejected"], "version": status["version"]}),
        )  # fmt: skip
        # every one of the slow actor's gradients applied (was <= 3 rejected allowed; 11 were
        # rejected on a busy machine under the old version-count limit)
        assert online["rejected"] == 0, online
        assert status["gradients"]["rejected_total"] <= status["updates"] // 10
        assert status["episodes"] >= 50  # one 89-step trial episode per gradient
        # the logged-data loss is a weighted log-likelihood minus the entropy bonus: >= -0.01 ln 9
        assert status["losses"]["policy"] >= -0.01 * math.log(9) - 1e-6
        assert 0.5 < status["losses"]["entropy"] <= math.log(9) + 1e-6
        procs["recorder"].wait(timeout=120)
        assert procs["recorder"].returncode == 0, stop(procs["recorder"])
        wait_until(
            lambda: (r := query_json(bus_session, keys.replay_status, 1.0))
            and r["trials"] == ingested["trials"] + 1,
            30, interval_s=0.3, what="the recorded trial in replay",
        )  # fmt: skip
    finally:
        outputs = {name: stop(proc) for name, proc in procs.items()}
    recorder = [line for line in outputs["recorder"].splitlines() if line.startswith("{")]
    assert json.loads(recorder[-1]) == {"stored": 1}
    counters = [line for line in outputs["offline"].splitlines() if line.startswith("{")]
    offline_counters = json.loads(counters[-1])
    assert offline_counters["errors"] == {} and offline_counters["gradients"] >= 50


def test_offline_worker_counts_an_episode_reply_with_non_integer_actions(
    bus_session, namespace: str
) -> None:
    """Float actions (NaN among them) in an EpisodeBatch: a counted bad reply, then the worker
    asks again; it used to pass the 0..8 check (NaN compares false) and end the actor in
    ``compute_gradient``."""
    import threading

    import numpy as np

    from seasnake.common.codec import encode
    from seasnake.common.messages.learner import WeightsMessage
    from seasnake.common.messages.replay import EpisodeBatch
    from seasnake.common.model import ActorCritic, window_policy_spec
    from seasnake.services.actors.offline import run_offline
    from seasnake.services.actors.runtime import ActorContext
    from seasnake.services.actors.settings import BusClientSettings

    keys = Keys(namespace)
    spec = window_policy_spec()
    weights = encode(
        WeightsMessage(version=1, model=spec, learner_id="fake"),
        {"params": ActorCritic(spec).flat_params()},
    )
    actions = np.full((1, 89), np.nan)
    actions[0, 1:] = 4.0
    episodes = encode(
        EpisodeBatch(trials=["t"], windows=[0], starts=[0]),
        {"states": np.zeros((1, 89, 7)), "actions": actions, "rewards": np.zeros((1, 89))},
    )
    asked: list[int] = []

    def answer_episodes(query) -> None:
        asked.append(1)
        query.reply(keys.replay_sample_episodes, episodes)

    learner = bus_session.declare_queryable(
        keys.learner_weights, lambda q: q.reply(keys.learner_weights, weights)
    )
    replay = bus_session.declare_queryable(keys.replay_sample_episodes, answer_episodes)
    ctx = ActorContext(bus_session, keys, "off-bad", "offline", threading.Event())
    result: dict = {}
    clients = BusClientSettings(backoff_initial_s=0.05, backoff_max_s=0.1)
    thread = threading.Thread(
        target=lambda: result.update(run_offline(ctx, 0, clients=clients)), daemon=True
    )
    thread.start()
    try:
        wait_until(lambda: len(asked) >= 3 or not thread.is_alive(), 30, what="three requests")
        assert thread.is_alive()
    finally:
        ctx.stop.set()
        thread.join(timeout=20)
        replay.undeclare()
        learner.undeclare()
    assert not thread.is_alive()
    assert result["gradients"] == 0
    assert set(result["errors"]) == {"bad_reply_bad_dtype"}
    assert result["errors"]["bad_reply_bad_dtype"] >= 3
