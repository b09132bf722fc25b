"""``recorder`` actor: runs the compliant controller in the simulator and uploads each trial to
the replay server, so the trial database the offline workers learn from grows online.

Each trial travels as a one-trial MCAP database in a :class:`TrialUpload` frame to the
acknowledged ``replay/trials`` queryable; an unanswered upload is retried with backoff under the
same ``(actor_id, seq)``, so a retry is stored once.
"""

from __future__ import annotations

import io
import logging
from collections import Counter
from typing import Any

import numpy as np
import zenoh

from seasnake.common.codec import FrameError, decode, encode
from seasnake.common.messages.replay import InsertAck, TrialUpload
from seasnake.services.actors.runtime import ActorContext, sequence_start
from seasnake.services.actors.settings import BusClientSettings

log = logging.getLogger("seasnake.actors.recorder")


def trial_frame(actor_id: str, seq: int, trial: Any) -> bytes:
    """A TrialUpload frame holding ``trial`` as MCAP bytes."""
    from seasnake.common.trial_db import write_trials

    buffer = io.BytesIO()
    write_trials(buffer, [trial])
    mcap = np.frombuffer(buffer.getvalue(), dtype=np.uint8)
    return encode(TrialUpload(actor_id=actor_id, seq=seq), {"mcap": mcap})


def upload(session: zenoh.Session, key: str, frame: bytes, timeout: float) -> InsertAck | None:
    """Send one upload and return the server's acknowledgement (``None``: no answer)."""
    for reply in session.get(key, payload=frame, timeout=timeout):
        if reply.ok is None:
            continue
        ack, _ = decode(reply.ok.payload.to_bytes(), InsertAck)
        return ack
    return None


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
    from seasnake.common.sim_trials import run_compliant_trial

    clients = clients or BusClientSettings()
    counters: Counter[str] = Counter()
    first = seq = sequence_start()
    while not ctx.stop.is_set() and (
        max_trials is None or counters["stored"] + counters["duplicate"] < max_trials
    ):
        trial = run_compliant_trial(
            seed=seed + seq - first, seconds=seconds, randomize_gains=randomize_gains
        )
        frame = trial_frame(ctx.actor_id, seq, trial)
        delay = clients.backoff_initial_s
        while not ctx.stop.is_set():
            try:
                key = ctx.keys.replay_trials_from(ctx.actor_id)
                ack = upload(ctx.session, key, frame, upload_timeout_s)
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
            ctx.stop.wait(delay)
            delay = min(delay * 2, clients.backoff_max_s)
        seq += 1
    return dict(counters)
