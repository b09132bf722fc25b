"""``seasnake certs DIR``: credentials for a multi-host deployment.

Makes a certificate authority and one identity per process: the router (its certificate names
every host clients use to reach it: ``--router-host``), the learner, the replay server, N actors,
a reader (``seasnake status``) and an operator (``seasnake replay ingest``). Hand each process
only its own folder (``--credentials DIR/<identity>`` or ``SEASNAKE_CREDENTIALS``; in compose,
as a secret); the router takes ``DIR/router`` (it holds ``identities.json``, its ACL input).
``DIR/ca/ca-key.pem`` signs identities: keep it off the machines. See ``docs/security.md``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer


def certs(
    directory: Annotated[Path, typer.Argument(help="where to write the credentials")],
    actors: Annotated[
        int, typer.Option(help="actor identities actor-1..actor-N", min=0, max=10_000)
    ] = 4,
    actor_name: Annotated[
        list[str] | None,
        typer.Option("--actor-name", help="a named actor identity (repeatable), besides -N"),
    ] = None,
    router_host: Annotated[
        list[str] | None,
        typer.Option(
            "--router-host",
            help="a DNS name or IP clients connect to (repeatable; localhost, 127.0.0.1 and "
            "'router' are always included)",
        ),
    ] = None,
    days: Annotated[float, typer.Option(help="validity of every certificate", min=0.01)] = 365.0,
    force: Annotated[bool, typer.Option("--force", help="replace existing credentials")] = False,
) -> None:
    """Make a certificate authority and the identities of one deployment."""
    from seasnake.common.credentials import CredentialsError, make_credentials

    if directory.exists() and any(directory.iterdir()) and not force:
        typer.echo(
            f"seasnake certs: {directory} is not empty; pass --force to replace its credentials "
            "(every process then needs its new folder)",
            err=True,
        )
        raise typer.Exit(2)
    names = [f"actor-{i + 1}" for i in range(actors)] + list(actor_name or [])
    try:
        manifest = make_credentials(
            directory, actors=names, router_hosts=list(router_host or []), days=days
        )
    except (CredentialsError, OSError) as exc:
        typer.echo(f"seasnake certs: {exc}", err=True)
        raise typer.Exit(2) from None
    typer.echo(f"credentials in {directory} (valid {days:g} days):")
    for name, role in sorted(manifest.identities.items(), key=lambda item: (item[1], item[0])):
        typer.echo(f"  {role:9s} {directory / name}")
    typer.echo(
        f"authority key: {directory / 'ca' / 'ca-key.pem'} (keep it off the machines)\n"
        f"router:  seasnake router --credentials {directory / 'router'}\n"
        f"actor:   seasnake actor env --connect tls/HOST:7447 --credentials "
        f"{directory / (names[0] if names else 'actor-1')}"
    )


def register(app: typer.Typer) -> None:
    """Add ``seasnake certs`` to ``app``."""
    app.command("certs")(certs)
