"""`oda router`: a real router process on loopback; clients that wait for it; bad options."""

from __future__ import annotations

import json
import shutil
import signal
import subprocess
import sys
import threading
from pathlib import Path

import pytest
import zenoh
from secure_net import RUN, client
from typer.testing import CliRunner
from waiting import wait_until

from common import keys
from common.app.cli import app
from common.app.router import RouterOptions, router_config, run_router
from common.zenoh_setup import ZenohOptions, free_port, loopback, open_session

DEPLOY = Path(__file__).resolve().parents[1] / "deploy"


def _start_router_process(*args: str) -> tuple[subprocess.Popen, str]:
    proc = subprocess.Popen(
        [sys.executable, "-m", "common.app.cli", "router", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    line = proc.stdout.readline()  # the first line says where it listens
    assert line.startswith("oda router listening on "), line
    return proc, line.split()[-1]


def test_router_process_routes_between_clients_and_stops_on_sigterm():
    proc, endpoint = _start_router_process("--listen", "tcp/127.0.0.1:0")
    try:
        assert endpoint.startswith("tcp/127.0.0.1:")
        with client(endpoint, {}) as learner, client(endpoint, {}) as actor:
            got = []
            sub = actor.declare_subscriber(
                keys.weights(RUN), lambda s: got.append(s.payload.to_bytes())
            )
            assert wait_until(lambda: learner.put(keys.weights(RUN), b"w1") or bool(got))
            assert got[0] == b"w1"
            sub.undeclare()
        proc.send_signal(signal.SIGTERM)
        out, _ = proc.communicate(timeout=10)
        assert proc.returncode == 0
        assert "oda router stopped" in out
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


@pytest.mark.parametrize("how", ["--connect-timeout 10", "config timeout_ms -1"])
def test_client_started_first_waits_for_the_router(tmp_path, how):
    port = free_port()
    if how.startswith("config"):  # what deploy/*.json5 and the bundles say
        file = tmp_path / "client.json5"
        file.write_text('{ mode: "client", connect: { timeout_ms: -1 } }')
        opts = ZenohOptions(config_file=file, connect=(loopback(port),), connect_timeout_s=0)
    else:
        opts = ZenohOptions(mode="client", connect=(loopback(port),), connect_timeout_s=10.0)
    linked = threading.Event()

    def early_client() -> None:
        with open_session(opts) as session:
            if session.info.routers_zid():
                linked.set()

    thread = threading.Thread(target=early_client, daemon=True)
    thread.start()
    stop = threading.Event()
    rtr = threading.Thread(
        target=run_router, args=(RouterOptions(listen=(loopback(port),)), lambda _: None, stop)
    )
    assert not linked.wait(0.5)  # nothing to link to yet
    rtr.start()
    try:
        assert linked.wait(10.0), "the client gave up instead of waiting for the router"
    finally:
        stop.set()
        thread.join(10)
        rtr.join(10)


def test_router_config_listens_where_told_and_on_the_default_otherwise(tmp_path):
    conf = router_config(RouterOptions(listen=("tcp/127.0.0.1:7999",)))
    assert '"tcp/127.0.0.1:7999"' in conf.get_json("listen/endpoints")
    assert conf.get_json("mode") == '"router"'
    assert "tcp/0.0.0.0:7447" in router_config(RouterOptions()).get_json("listen/endpoints")
    file = tmp_path / "r.json5"
    file.write_text('{ listen: { endpoints: ["tcp/127.0.0.1:7998"] } }')
    assert "7998" in router_config(RouterOptions(config_file=file)).get_json("listen/endpoints")


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--acl"], "--acl needs identities"),
        (["--mtls"], "need --tls-ca"),
        (["--acl", "--acl-identity", "learner", "--acl-by", "ip"], "bad identify_by 'ip'"),
        (["--listen", "carrier-pigeon/1"], "bad Zenoh endpoint 'carrier-pigeon/1'"),
    ],
)
def test_bad_router_options_are_one_line_errors(args, message):
    result = CliRunner().invoke(app, ["router", *args])
    assert result.exit_code == 2
    assert message in result.output
    assert "Traceback" not in result.output


def test_certs_command_issues_the_named_roles_and_bundles(tmp_path):
    args = ["certs", "--out", str(tmp_path), "--actors", "1", "--router-host", "10.0.0.5"]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    names = {p.name for p in tmp_path.iterdir()}
    assert {"ca.pem", "router.pem", "learner-key.pem", "actor-0.pem", "users.txt"} <= names
    assert "actor-1.pem" not in names
    bundle = tmp_path / "bundles" / "actor-0"
    assert sorted(p.name for p in bundle.iterdir()) == [
        "actor-0-key.pem",
        "actor-0.json5",
        "actor-0.pem",
        "ca.pem",
    ]  # never the CA's key, nor another identity's
    assert "tls/10.0.0.5:7447" in (bundle / "actor-0.json5").read_text()


@pytest.mark.parametrize("name", ["router", "learner", "actor", "depthsvc"])
def test_deploy_configs_are_valid_zenoh_configs(name):
    conf = zenoh.Config.from_file(str(DEPLOY / f"{name}.json5"))
    assert conf.get_json("mode") in ('"router"', '"client"')


def _deployed(tmp: Path, name: str, passwords: dict[str, str]) -> Path:
    """deploy/<name>.json5 with its /etc/oda paths, router host and password filled in."""
    text = (DEPLOY / f"{name}.json5").read_text().replace("/etc/oda/certs", str(tmp))
    text = text.replace("tls/oda-router:7447", "tls/127.0.0.1:7447")
    for user, password in passwords.items():
        text = text.replace(
            f'user: "{user}", password: "CHANGE-ME"', f'user: "{user}", password: "{password}"'
        )
    out = tmp / f"{name}.json5"
    out.write_text(text)
    return out


def _config_files(tmp: Path, source: str) -> tuple[Path, Path, Path]:
    """(router, learner, actor) configs: the deploy/ templates filled in, or `oda certs` bundles."""
    from common.app import bundles, certs, security

    pairs = certs.make_site(tmp, ["router", "learner", "depthsvc", "actor-0"])
    pw = security.write_users_file(tmp / "users.txt", ["learner", "depthsvc", "actor-0"])
    if source == "templates":
        return tuple(_deployed(tmp, name, pw) for name in ("router", "learner", "actor"))
    etc = tmp / "etc"  # every bundle copied to one "host"
    files = bundles.write_bundles(tmp, pairs, pw, "127.0.0.1", install_dir=etc)
    for bundle in (tmp / "bundles").iterdir():
        shutil.copytree(bundle, etc, dirs_exist_ok=True)
    return tuple(etc / files[name].name for name in ("router", "learner", "actor-0"))


@pytest.mark.parametrize("source", ["templates", "bundles"])
def test_deploy_configs_make_a_secured_network(tmp_path, source):
    router_file, learner_file, actor_file = _config_files(tmp_path, source)
    proc, endpoint = _start_router_process(
        "--zenoh-config", str(router_file), "--listen", "tls/127.0.0.1:0", "--acl"
    )
    try:
        assert endpoint.startswith("tls/")
        conn = {"connect": (endpoint,), "connect_timeout_s": 5.0}
        with (
            open_session(ZenohOptions(config_file=learner_file, **conn)) as learner,
            open_session(ZenohOptions(config_file=actor_file, **conn)) as actor,
        ):
            exp, at_learner, at_actor = [], [], []
            learner.declare_subscriber(
                keys.exp_all(RUN), lambda s: exp.append(s.payload.to_bytes())
            )
            learner.declare_subscriber(
                keys.weights(RUN), lambda s: at_learner.append(s.payload.to_bytes())
            )
            actor.declare_subscriber(
                keys.weights(RUN), lambda s: at_actor.append(s.payload.to_bytes())
            )
            assert wait_until(lambda: actor.put(keys.exp(RUN, "actor-0"), b"e1") or b"e1" in exp)
            actor.put(keys.weights(RUN), b"forged")
            actor.put(keys.exp(RUN, "actor-0"), b"e2")
            assert wait_until(lambda: b"e2" in exp)
            assert wait_until(
                lambda: learner.put(keys.weights(RUN), b"good") or b"good" in at_actor
            )
            assert b"forged" not in at_learner
    finally:
        proc.terminate()
        proc.wait(10)


def test_print_config_is_the_full_router_config_with_access_control(tmp_path):
    users = tmp_path / "users.txt"
    users.write_text("learner:a\nactor-0:b\n")
    args = ["router", "--users", str(users), "--acl", "--acl-run", "r1", "--print-config"]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    conf = zenoh.Config.from_json5(result.output)  # what zenohd -c would read
    acl = json.loads(conf.get_json("access_control"))
    assert acl["enabled"] and acl["default_permission"] == "deny"
    assert [s["usernames"] for s in acl["subjects"]] == [["learner"], ["actor-0"]]
    assert json.loads(conf.get_json("mode")) == "router"
