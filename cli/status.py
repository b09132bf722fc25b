"""`seasnake status`: what the learner and the replay server say about themselves.

Both answer a plain Zenoh get on their status keys with JSON; this command asks both at once
and shows a table (``--json`` prints ``{"learner": ..., "replay": ...}`` exactly as received,
``--watch`` refreshes). When nothing answers it says where it looked and exits with code 1.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from seasnake.cli.errors import positive_seconds

if TYPE_CHECKING:
    from seasnake.common.keys import Keys

SERVICES = ("learner", "replay")


def fetch_status(session: Any, namespace: str, timeout: float) -> dict[str, Any | None]:
    """Ask the learner and the replay status keys at once; ``None`` for no (JSON) answer."""
    from seasnake.common.keys import Keys

    keys = Keys(namespace)
    pending = {
        "learner": session.get(keys.learner_status, timeout=timeout),
        "replay": session.get(keys.replay_status, timeout=timeout),
    }
    found: dict[str, Any | None] = dict.fromkeys(SERVICES)
    for name, replies in pending.items():
        for reply in replies:
            if reply.ok is None or found[name] is not None:
                continue
            try:
                found[name] = json.loads(reply.ok.payload.to_bytes())
            except ValueError:
                continue
    return found


def _fmt(value: Any, digits: int = 3) -> str:
    if value is None:
        return "-"
    if isinstance(value, float):
        return f"{value:.{digits}g}" if abs(value) < 1e5 else f"{value:.0f}"
    if isinstance(value, dict):
        return ", ".join(f"{k}={_fmt(v)}" for k, v in value.items()) or "-"
    if isinstance(value, list):
        if not value:
            return "-"
        return f"[{len(value)} items]" if len(value) > 4 else ", ".join(_fmt(v) for v in value)
    return str(value)


def _ago(timestamp: Any) -> str:
    if not isinstance(timestamp, int | float):
        return "-"
    return f"{max(0.0, time.time() - timestamp):.1f} s ago"


def _kind(actor: dict[str, Any]) -> str:
    """An actor's kind comes with its first gradient; before one (or for an actor that sends
    none, such as a recorder) the learner knows only its id."""
    kind = actor.get("kind")
    if kind in (None, "unknown") and not actor.get("packets"):
        return "-"
    return _fmt(kind)


def learner_tables(doc: dict[str, Any]) -> list[Any]:
    """Rich tables for a learner status document."""
    from rich.table import Table

    table = Table(title="Learner", show_header=False, title_justify="left")
    table.add_column("field", style="bold")
    table.add_column("value")
    gradients = doc.get("gradients", {})
    staleness = doc.get("staleness", {})
    latency = doc.get("latency_ms", {})
    checkpoint = doc.get("checkpoint", {}) or {}
    rows = [
        ("version", doc.get("version")),
        ("updates", doc.get("updates")),
        ("updates/s", doc.get("updates_per_s")),
        ("gradients received", gradients.get("received")),
        ("gradients applied", gradients.get("applied")),
        ("gradients missing", gradients.get("missing")),  # never arrived: gaps in the seqs
        ("rejected", gradients.get("rejected") or "none"),
        ("queued", gradients.get("queued")),
        (
            "staleness",
            f"mean {_fmt(staleness.get('mean'))}, max {_fmt(staleness.get('max'))}, "
            f"limit {_fmt(staleness.get('limit'))}",
        ),
        ("latency ms", f"p50 {_fmt(latency.get('p50'))}, p99 {_fmt(latency.get('p99'))}"),
        ("mean episode return", doc.get("mean_episode_return")),
        ("losses", doc.get("losses")),
        ("env steps", doc.get("env_steps")),
        ("checkpoint", f"{_fmt(checkpoint.get('path'))} ({_ago(checkpoint.get('time'))})"),
        ("uptime s", doc.get("uptime_s")),
        ("namespace", doc.get("namespace")),
    ]
    for name, value in rows:
        table.add_row(name, _fmt(value))
    tables = [table]
    actors = doc.get("actors") or []
    if actors:
        tables.append(ActorTable(actors))
    return tables


class ActorTable:
    """The actors, with whole ids and kinds (never ``window…``): a table where it fits (100
    columns or more), else one wrapped line per actor."""

    COLUMNS = ("id", "kind", "alive", "packets", "env steps", "episodes", "mean return")

    def __init__(self, actors: list[dict[str, Any]]) -> None:
        self.rows = [
            (
                _fmt(a.get("id")), _kind(a), "yes" if a.get("alive") else "no",
                _fmt(a.get("packets")), _fmt(a.get("env_steps")), _fmt(a.get("episodes")),
                _fmt(a.get("mean_return")), _ago(a.get("last_seen")),
            )
            for a in actors
        ]  # fmt: skip
        self.note = (
            "kind -: no gradient received yet (the kind comes with them)"
            if any(row[1] == "-" for row in self.rows)
            else None
        )

    def __rich_console__(self, console: Any, options: Any) -> Any:
        from rich.table import Table
        from rich.text import Text

        title = f"Actors ({len(self.rows)})"
        if options.max_width >= 100:
            grid = Table(title=title, title_justify="left", caption=self.note,
                         caption_justify="left")  # fmt: skip
            for column in self.COLUMNS:
                grid.add_column(column, no_wrap=column in ("id", "kind"))
            grid.add_column("last seen")
            for row in self.rows:
                grid.add_row(*row)
            yield grid
            return
        yield Text(title, style="italic")
        for row in self.rows:
            ident, kind, alive, packets, steps, episodes, mean, seen = row
            yield Text(
                f"  {ident}  kind {kind}, alive {alive}, packets {packets}, env steps {steps}, "
                f"episodes {episodes}, mean return {mean}, last seen {seen}"
            )
        if self.note:
            yield Text(self.note)


def generic_table(title: str, doc: Any) -> Any:
    """A two-column table of whatever JSON a service returned (nested dicts one level deep)."""
    from rich.table import Table

    table = Table(title=title, show_header=False, title_justify="left")
    table.add_column("field", style="bold")
    table.add_column("value")
    if not isinstance(doc, dict):
        table.add_row("status", _fmt(doc))
        return table
    for key, value in doc.items():
        if isinstance(value, dict) and value and len(value) <= 12:
            for sub, inner in value.items():
                table.add_row(f"{key}.{sub}", _fmt(inner))
        else:
            table.add_row(str(key), _fmt(value))
    return table


def render(found: dict[str, Any | None], keys: Keys, via: str) -> Any:
    from rich.console import Group
    from rich.text import Text

    parts: list[Any] = []
    if found["learner"] is not None:
        parts.extend(learner_tables(found["learner"]))
    else:
        parts.append(Text(f"learner: no answer on {keys.learner_status} via {via}", style="yellow"))
    if found["replay"] is not None:
        parts.append(generic_table("Replay", found["replay"]))
    else:
        parts.append(Text(f"replay: no answer on {keys.replay_status} via {via}", style="yellow"))
    return Group(*parts)


def status(
    json_output: Annotated[
        bool, typer.Option("--json", help="Print the raw JSON of both services.")
    ] = False,
    watch: Annotated[bool, typer.Option("--watch", help="Refresh until Ctrl-C.")] = False,
    interval: Annotated[
        float, typer.Option(help="Seconds between refreshes.", callback=positive_seconds)
    ] = 2.0,
    timeout: Annotated[
        float, typer.Option(help="Seconds to wait for answers.", callback=positive_seconds)
    ] = 3.0,
    connect: Annotated[
        str | None, typer.Option(help="Zenoh endpoints to connect to (comma-separated).")
    ] = None,
    namespace: Annotated[str | None, typer.Option(help="Training namespace.")] = None,
    credentials: Annotated[
        Path | None,
        typer.Option(
            help="Credentials folder (env SEASNAKE_CREDENTIALS), e.g. RUN_DIR/credentials/reader "
            "of a `seasnake up` session.",
        ),
    ] = None,
    insecure: Annotated[
        bool, typer.Option("--insecure", help="Connect without credentials (open tcp bus).")
    ] = False,
    require: Annotated[
        list[str] | None,
        typer.Option(
            help="Exit 1 unless this one answers: router, learner or replay (repeatable; "
            "for health checks)."
        ),
    ] = None,
) -> None:
    """Show learner and replay status (exit code 1 when neither answers, or one of --require)."""
    import zenoh
    from rich.console import Console
    from rich.live import Live

    from seasnake.common.bus import connect_failure_hint, open_session, zenoh_error_reason
    from seasnake.common.credentials import CredentialsError
    from seasnake.common.keys import Keys
    from seasnake.common.session_file import client_bus

    bus = client_bus(
        "reader", connect=connect, namespace=namespace, credentials=credentials,
        insecure=insecure, note=lambda line: typer.echo(line, err=True),
    )  # fmt: skip
    keys = Keys(bus.namespace)
    via = ",".join(bus.zenoh_connect)
    nobody = (
        f"error: nothing answered on {keys.learner_status} or {keys.replay_status} within "
        f"{timeout:g} s (router {','.join(bus.zenoh_connect)}, namespace {bus.namespace!r}). "
        "Is a learner or replay server running? Check SEASNAKE_ZENOH_CONNECT and "
        "SEASNAKE_NAMESPACE (or --connect / --namespace)."
    )
    required = set(require or [])
    if not required <= {"router", *SERVICES}:
        raise typer.BadParameter(f"--require takes router, learner or replay, not {require}")
    console = Console()
    try:
        session = open_session(bus)
    except CredentialsError as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(2) from None
    except zenoh.ZError as exc:
        typer.echo(
            f"error: cannot reach the Zenoh router at {','.join(bus.zenoh_connect)} "
            f"({zenoh_error_reason(exc)}). {connect_failure_hint(bus)}",
            err=True,
        )
        raise typer.Exit(1) from None
    try:
        if required == {"router"}:  # the session opened: the router accepts clients
            return
        if not watch:
            found = fetch_status(session, bus.namespace, timeout)
            silent = sorted(name for name in required - {"router"} if found[name] is None)
            if silent:
                typer.echo(f"error: {', '.join(silent)} did not answer within {timeout:g} s",
                           err=True)  # fmt: skip
                raise typer.Exit(1)
            if json_output:
                typer.echo(json.dumps(found, indent=2))
            elif any(v is not None for v in found.values()):
                console.print(render(found, keys, via))
            if all(v is None for v in found.values()):
                typer.echo(nobody, err=True)
                raise typer.Exit(1)
            return
        try:
            if json_output:
                while True:
                    typer.echo(json.dumps(fetch_status(session, bus.namespace, timeout)))
                    time.sleep(interval)
            if not console.is_terminal:  # piped: one full view per refresh
                while True:
                    console.print(render(fetch_status(session, bus.namespace, timeout), keys, via))
                    time.sleep(interval)
            with Live(console=console, auto_refresh=False) as live:
                while True:
                    found = fetch_status(session, bus.namespace, timeout)
                    live.update(render(found, keys, via), refresh=True)
                    time.sleep(interval)
        except KeyboardInterrupt:
            return
    finally:
        session.close()


def register(app: typer.Typer) -> None:
    """Add this module's commands to ``app``."""
    app.command(name="status")(status)
