"""The process ``seasnake up``'s router runs in: the deployment router's configuration (TLS,
mutual authentication and the ACL from ``common/bus.py``'s :func:`router_config`), with as few
imports as it needs so that a restart, and the session's start, are quick on a loaded machine
(the full ``seasnake`` CLI takes several times longer to import).

    python -m seasnake.services.launcher.router_child LISTEN [CREDENTIALS_DIR]

It prints ``router listening on LISTEN`` once it accepts connections and exits 0 on SIGTERM or
SIGINT; 2 when it cannot listen (the endpoint taken or invalid) or its settings are invalid.
The gradient rate limit is ``RouterSettings.max_gradient_rate`` from the environment
(``SEASNAKE_ROUTER_MAX_GRADIENT_RATE``; ``seasnake up --max-gradient-rate`` sets it).
"""

from __future__ import annotations

import signal
import sys
import threading
from pathlib import Path

import zenoh
from pydantic import ValidationError

from seasnake.common.bus import router_config
from seasnake.common.bus_settings import RouterSettings


def main(argv: list[str]) -> int:
    if not 1 <= len(argv) <= 2:
        print("usage: router_child LISTEN [CREDENTIALS_DIR]", file=sys.stderr)
        return 2
    listen = argv[0]
    credentials = Path(argv[1]) if len(argv) == 2 else None
    try:
        rate = RouterSettings().max_gradient_rate
    except ValidationError as exc:  # e.g. SEASNAKE_ROUTER_MAX_GRADIENT_RATE=-1
        error = exc.errors()[0]
        field = str(error["loc"][0]).upper() if error["loc"] else "?"
        print(f"error: SEASNAKE_ROUTER_{field}: {error['msg']}", file=sys.stderr, flush=True)
        return 2
    stop = threading.Event()
    for signum in (signal.SIGTERM, signal.SIGINT):
        signal.signal(signum, lambda *_: stop.set())
    try:
        session = zenoh.open(router_config([listen], credentials, max_gradient_rate=rate))
    except zenoh.ZError as exc:
        print(f"error: cannot start the router on {listen}: {exc}", file=sys.stderr, flush=True)
        return 2
    print(f"router listening on {listen}", flush=True)
    try:
        while not stop.wait(0.5):  # timed: a signal only sets a flag the main thread must see
            pass
    finally:
        session.close()
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
