"""Issue 25's malicious guest against the learner's robust screens, in a real secure session
(``seasnake up -p cartpole`` with ``SEASNAKE_LEARNER_ROBUST=true``).

guest-2 pushes gradients of an honest-looking norm (39, under the clip of 40) that point
nowhere useful: random noise, then one fixed direction (a bias, like the gradient of
``-log pi(a=0)``). Both pass the norm screen; the direction vote must reject nearly all of them
while the two honest actors keep being applied. Counts, not seconds: the time the session needs
to reach its return is ``bench/bench_insiders.py malicious --robust``.
"""

from __future__ import annotations

import time
from collections.abc import Iterator

import pytest
from insider_helpers import HONEST, Session, by_id, push_gradients, up_session

pytestmark = pytest.mark.timeout(900)  # real processes on a busy 2-core machine


@pytest.fixture(scope="module")
def session(tmp_path_factory) -> Iterator[Session]:
    run = tmp_path_factory.mktemp("robust")
    output = tmp_path_factory.mktemp("robust-out") / "up.out"
    running = up_session(run, output, {"SEASNAKE_LEARNER_ROBUST": "true"})
    try:
        yield running
    finally:
        running.close()


@pytest.mark.parametrize("fixed", [False, True], ids=["noise", "fixed-direction"])
def test_a_guest_pointing_nowhere_is_screened_by_direction(session: Session, fixed: bool) -> None:
    first = session.status()
    before = by_id(first)
    sent: list[int] = []
    push_gradients(session, "guest-2", time.monotonic() + 15.0, 20.0, 39.0, sent, fixed=fixed)
    status = session.status()
    after = by_id(status)
    guest_before = before.get("guest-2", {})
    guest = {k: after["guest-2"][k] - guest_before.get(k, 0) for k in ("applied", "rejected")}
    honest_applied = {a: after[a]["applied"] - before[a]["applied"] for a in HONEST}
    honest_rejected = {a: after[a]["rejected"] - before[a]["rejected"] for a in HONEST}
    directions = status["gradients"]["screen"]["directions"]
    by_direction = status["gradients"]["rejected"].get("outlier_direction", 0) - first["gradients"][
        "rejected"
    ].get("outlier_direction", 0)
    print(
        f"\n{'fixed' if fixed else 'noise'}: sent {sent[0]}, guest {guest}, honest applied "
        f"{honest_applied}, rejected {honest_rejected} (by direction, all: {by_direction}), "
        f"agreement {directions['agreement']}"
    )
    received = guest["applied"] + guest["rejected"]
    assert received >= 100  # 20/s for 15 s reached the learner (no router limit at 20/s)
    # the direction of the noise: its first gradient's; of the bias: still noise-like after the
    # first run, so a few frames may pass while it turns (judged from every frame)
    assert guest["applied"] <= 5, guest
    assert all(n > 0 for n in honest_applied.values())
    # the direction vote rejects the guest, not the honest actors: its outlier_direction count
    # grew by the guest's rejections and at most 2 % of the honest gradients (their other
    # rejections, stale ones and the norm screen's outliers, grow with the policy's gradient
    # norms and are the norm screen's business: up to 35 % of their gradients in one run)
    assert by_direction <= guest["rejected"] + 0.02 * sum(honest_applied.values())
    agreement = directions["agreement"]
    assert agreement["guest-2"] < directions["min_cosine"]
    assert all(agreement[a] > agreement["guest-2"] for a in HONEST)
