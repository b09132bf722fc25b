"""The security options of the command line: `seasnake certs`, `up --insecure`, `status
--credentials`, an actor's id bound to its certificate; every mistake a one-line error."""

from __future__ import annotations

from pathlib import Path

import pytest
from conftest import free_port
from typer.testing import CliRunner

from seasnake.cli.app import app
from seasnake.common.bus import start_router
from seasnake.common.bus_settings import BusSettings
from seasnake.common.credentials import Manifest, load_identity, make_credentials
from seasnake.services.actors.runtime import bound_actor_id
from seasnake.services.launcher.session import SessionOptions, prepare

ENDPOINT = "tcp/127.0.0.1:17998"  # only written into plans, never bound


def test_certs_makes_a_deployment_and_refuses_to_overwrite(tmp_path: Path) -> None:
    runner = CliRunner()
    target = tmp_path / "creds"
    args = [
        "certs",
        str(target),
        "--actors",
        "2",
        "--actor-name",
        "arm-1",
        "--router-host",
        "h.lan",
    ]
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    manifest = Manifest.load(target / "router" / "identities.json")
    assert manifest.of_role("actor") == ["actor-1", "actor-2", "arm-1"]
    assert {manifest.identities[n] for n in ("learner", "replay", "reader", "operator")} == {
        "learner", "replay", "reader", "operator"
    }  # fmt: skip
    assert load_identity(target / "arm-1").name == "arm-1"
    again = runner.invoke(app, ["certs", str(target)])
    assert again.exit_code == 2 and "--force" in again.output
    bad = runner.invoke(app, ["certs", str(tmp_path / "x"), "--actor-name", "a*b"])
    assert bad.exit_code == 2 and "identity 'a*b'" in bad.output and "Traceback" not in bad.output


def test_up_plans_credentials_by_default_and_none_with_insecure(tmp_path: Path) -> None:
    plan, *_ = prepare(SessionOptions(listen=ENDPOINT, run_dir=tmp_path, preset="default"))
    for spec in plan:
        assert spec.env["SEASNAKE_ZENOH_CONNECT"] == ENDPOINT.replace("tcp/", "tls/")
        assert spec.env["SEASNAKE_CREDENTIALS"] == str(
            tmp_path.resolve() / "credentials" / spec.name.replace(".", "-")
        )
    open_plan, *_ = prepare(
        SessionOptions(listen=ENDPOINT, run_dir=tmp_path, preset="default", insecure=True)
    )
    for spec in open_plan:
        assert spec.env["SEASNAKE_ZENOH_CONNECT"] == ENDPOINT
        assert spec.env["SEASNAKE_CREDENTIALS"] == ""  # not inherited from the launcher
        assert BusSettings(credentials=spec.env["SEASNAKE_CREDENTIALS"]).credentials is None


def test_status_against_a_secure_router(tmp_path: Path) -> None:
    make_credentials(tmp_path / "c", actors=[])
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    router = start_router([endpoint], credentials=tmp_path / "c")
    runner = CliRunner()
    base = ["status", "--connect", endpoint, "--namespace", "nobody", "--timeout", "0.5"]
    try:
        plain = runner.invoke(app, [*base, "--insecure"], env={"SEASNAKE_CREDENTIALS": ""})
        assert plain.exit_code == 1 and "needs --credentials" in plain.output, plain.output
        missing = runner.invoke(app, [*base, "--credentials", str(tmp_path / "nope")])
        assert missing.exit_code == 2 and "no credentials folder" in missing.output
        reader = runner.invoke(app, [*base, "--credentials", str(tmp_path / "c" / "reader")])
        # connected (TLS accepted); nothing answers in namespace "nobody"
        assert reader.exit_code == 1 and "nothing answered" in reader.output, reader.output
    finally:
        router.close()


def test_an_actor_id_is_its_certificate_name(tmp_path: Path) -> None:
    make_credentials(tmp_path, actors=["actor-7"])
    bus = BusSettings(credentials=tmp_path / "actor-7")
    assert bound_actor_id("env", bus, None) == "actor-7"
    assert bound_actor_id("env", bus, "actor-7") == "actor-7"
    with pytest.raises(SystemExit, match="differs from the credentials' identity 'actor-7'"):
        bound_actor_id("env", bus, "someone-else")
    with pytest.raises(SystemExit, match="no credentials folder"):
        bound_actor_id("env", BusSettings(credentials=tmp_path / "nope"), None)
    assert bound_actor_id("env", BusSettings(credentials=None), "mine") == "mine"
