"""``recorder`` actor: runs the compliant controller in the simulator and uploads each trial to
the replay server, so the trial database the offline workers learn from grows online.

Each trial travels as a one-trial MCAP database in a :class:`TrialUpload` frame to the
acknowledged ``replay/trials`` queryable; an unanswered upload is retried with backoff under the
same ``(actor_id, seq)``, so a retry is stored once.
"""

from __future__ import annotations

import logging
from typing import Any

import zenoh

from seasnake.common.codec import FrameError
from seasnake.services.actors.loop import ActorLoop
from seasnake.services.actors.runtime import ActorContext, sequence_start
from seasnake.services.actors.settings import BusClientSettings
from seasnake.services.replay.client import ReplayClient, ReplayUnavailable

log = logging.getLogger("seasnake.actors.recorder")


def run_recorder(
    ctx: ActorContext,
    *,
    seconds: float = 15.0,
    seed: int = 0,
    max_trials: int | None = None,
    randomize_gains: bool = True,
    clients: BusClientSettings | None = None,
    upload_timeout_s: float = 30.0,
) -> dict[str, Any]:
    """Record and upload compliant trials until stopped (or ``max_trials``); return counters."""
    from seasnake.common.sim_trials import TrialCancelled, run_compliant_trial
    from seasnake.common.trial_db import trials_to_bytes

    replay = ReplayClient(ctx.session, ctx.keys)
    clients = clients or BusClientSettings()
    loop = ActorLoop(ctx, log)
    counters = loop.counters
    first = seq = sequence_start()

    def record() -> bool:  # one trial simulated and uploaded; False: stopping
        nonlocal seq
        try:
            trial = run_compliant_trial(seed=seed + seq - first, seconds=seconds,
                randomize_gains=randomize_gains, cancelled=loop.stopped)  # fmt: skip
        except TrialCancelled:  # stopping: a trial not yet sent is nobody's loss
            counters["cancelled"] += 1
            return False
        database = trials_to_bytes([trial])  # the same bytes for every retry
        backoff = loop.backoff(clients.backoff_initial_s, clients.backoff_max_s)
        while not loop.stopped():
            try:
                ack = replay.upload_trials(database, ctx.actor_id, seq, timeout=upload_timeout_s)
            except ReplayUnavailable:
                ack = None
            except (FrameError, zenoh.ZError) as exc:
                counters["bad_ack"] += 1
                log.warning("%s: upload %d: %s", ctx.actor_id, seq, exc)
                ack = None
            if ack is not None and ack.status in ("stored", "duplicate"):
                counters[ack.status] += 1
                log.info("%s: trial %d (%s) %s", ctx.actor_id, seq, trial.name, ack.status)
                break
            if ack is not None:
                counters["rejected"] += 1
                log.error("%s: trial %d rejected: %s", ctx.actor_id, seq, ack.reason)
                break
            counters["retries"] += 1
            backoff.wait()
        seq += 1
        return True

    loop.run(record, loop.at_most(max_trials, "stored", "duplicate"))
    return dict(counters)
