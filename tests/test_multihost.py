"""Three hosts made of network namespaces, secured by mutual TLS + usrpwd + access control.

Host A: `oda router` and the learner; host B: the depth service; host C: two actors, an
attacker holding actor-0's credentials, and a client without credentials. Host C's link
is cut for 5 s and restored. The processes are stand-ins (tests/multihost_roles.py) that
speak the real keys over real secured sessions, small enough for a 2-core machine.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import pytest
from netns_lab import Lab, unavailable_reason
from waiting import wait_until

from common.app import certs, security

pytestmark = pytest.mark.slow
ROLES = Path(__file__).with_name("multihost_roles.py")
LEASE_MS = 2000  # shorter than the cut, so the cut really drops the sessions
NAMES = ["learner", "depthsvc", "actor-0", "actor-1"]

_reason = unavailable_reason()
if _reason:
    pytest.skip(f"multi-host test skipped: {_reason}", allow_module_level=True)


def _status(path: Path) -> dict:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return {}


def _write_settings(tmp: Path, name: str, pairs: dict, users: dict[str, str]) -> Path:
    settings = security.tls_settings(
        security.TlsFiles(pairs["ca"].cert, pairs[name].cert, pairs[name].key, mutual=True)
    )
    settings |= security.usrpwd_settings(name, users[name]) | {"transport/link/tx/lease": LEASE_MS}
    path = tmp / f"{name}.settings.json"
    path.write_text(json.dumps(settings))
    return path


def _start_router(lab: Lab, tmp: Path, pairs: dict) -> str:
    endpoint = f"tls/{lab.addrs['A']}:7447"
    conf = tmp / "router.json5"
    conf.write_text(json.dumps({"transport": {"link": {"tx": {"lease": LEASE_MS}}}}))
    proc = lab.popen(
        "A",
        [
            sys.executable,
            "-m",
            "common.app.cli",
            "router",
            "--listen",
            endpoint,
            "--zenoh-config",
            str(conf),
            "--tls-ca",
            str(pairs["ca"].cert),
            "--tls-cert",
            str(pairs["router"].cert),
            "--tls-key",
            str(pairs["router"].key),
            "--mtls",
            "--users",
            str(tmp / "users.txt"),
            "--acl",
            "--acl-run",
            "mh",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    assert proc.stdout.readline().startswith("oda router listening on"), "router did not start"
    return endpoint


def _start_role(
    lab: Lab, host: str, role: str, endpoint: str, settings: Path, name: str, *extra: str
) -> Path:
    """A stand-in process (tests/multihost_roles.py) on `host`; returns its status file."""
    status = settings.parent / f"{name}.status.json"
    argv = [sys.executable, str(ROLES), role, "--connect", endpoint, "--name", name, *extra]
    lab.popen(host, [*argv, "--status", str(status), "--settings", str(settings)])
    return status


def test_three_hosts_tls_acl_and_a_cut_link(tmp_path):
    with Lab(["A", "B", "C"]) as lab:
        pairs = certs.make_site(tmp_path, ["router", *NAMES], hosts=(lab.addrs["A"],))
        users = security.write_users_file(tmp_path / "users.txt", NAMES)
        endpoint = _start_router(lab, tmp_path, pairs)

        def start(host: str, role: str, ident: str, name: str) -> Path:
            settings = _write_settings(tmp_path, ident, pairs, users)
            return _start_role(lab, host, role, endpoint, settings, name)

        learner = start("A", "learner", "learner", "learner")
        depth = start("B", "depth", "depthsvc", "depth")
        actors = [start("C", "actor", n, n) for n in ("actor-0", "actor-1")]
        attacker = start("C", "attacker", "actor-0", "attacker")
        bare = tmp_path / "nocreds.settings.json"  # the CA only: no certificate, no password
        bare.write_text(json.dumps(security.tls_settings(security.TlsFiles(pairs["ca"].cert))))
        nocreds = _start_role(lab, "C", "nocreds", endpoint, bare, "nocreds")

        # Weights reach host C, depth answers there, experience reaches host A.
        assert wait_until(lambda: all(_status(a).get("version", 0) >= 3 for a in actors), 20), [
            _status(a) for a in actors
        ]
        assert wait_until(lambda: all(_status(a).get("depth_ok", 0) >= 2 for a in actors), 10)
        assert wait_until(lambda: len(_status(learner).get("actors", {})) == 2, 10)
        assert wait_until(lambda: _status(attacker).get("puts", 0) >= 20, 10)

        lab.cut("C")
        cut_at = _status(learner)["version"]
        time.sleep(5.0)  # the fault itself lasts 5 s; nothing to synchronise on
        during = [_status(a).get("version", 0) for a in actors]
        lab.restore("C")
        assert max(during) <= cut_at + 1, "weights crossed a cut link"
        # Reconnected by themselves: new weights arrive at C, and the learner hears C again.
        assert wait_until(
            lambda: all(_status(a).get("version", 0) > cut_at + 4 for a in actors), 20
        )
        before = {k: v["chunks"] for k, v in _status(learner)["actors"].items()}
        assert wait_until(
            lambda: all(v["chunks"] > before[k] + 5 for k, v in _status(learner)["actors"].items()),
            10,
        )

        final = _status(learner)
        lost = {k: v["lost"] for k, v in final["actors"].items()}
        assert all(n > 0 for n in lost.values()), (
            f"chunks put during the cut should count as lost: {lost}"
        )
        assert sorted(final["actors"]) == ["actor-0", "actor-1"]  # the attacker's id never appears
        for a in actors:
            s = _status(a)
            assert s["forged_adopted"] == 0 and s["version"] < 10**6, s
        assert _status(nocreds).get("connected") is False, _status(nocreds)
        assert _status(depth).get("served", 0) > 0  # host B answered host C's depth queries
        assert _status(attacker).get("puts", 0) > 0  # the forgeries were really sent
        (tmp_path / "summary.json").write_text(json.dumps({"lost": lost, "learner": final}))
        print("multihost lost chunks during the 5 s cut:", lost)


def _client_config(tmp: Path, name: str, pairs: dict, users: dict[str, str], endpoint: str) -> Path:
    """A complete Zenoh config file for a real `oda` process of identity `name`."""
    settings = json.loads(_write_settings(tmp, name, pairs, users).read_text())
    settings |= {"mode": "client", "connect/endpoints": [endpoint]}
    path = tmp / f"{name}.json5"
    path.write_text(json.dumps(security.as_document(settings)))
    return path


LEARNER_ARGS = (
    "--min-fill 48 --batch-size 16 --capacity 2000 --weights-every 2 --connect-timeout 60"
)


def _start_real_processes(lab: Lab, tmp: Path, conf: dict[str, str]) -> dict[str, subprocess.Popen]:
    """`oda learner` on A, `oda depthsvc` on B, two `oda actor --depth svc` on C; logs in tmp."""
    oda = [sys.executable, "-m", "common.app.cli"]

    def start(host: str, name: str, *args: str) -> subprocess.Popen:
        log = open(tmp / f"{name}.log", "w")  # noqa: SIM115 (the process writes it)
        argv = [*oda, *args, "--run", "mh", "--torch-threads", "1", "--zenoh-config", conf[name]]
        return lab.popen(host, argv, stdout=log, stderr=subprocess.STDOUT)

    start("A", "learner", "learner", "--runs-dir", str(tmp / "runs"), *LEARNER_ARGS.split())
    start("B", "depthsvc", "depthsvc", "--replica", "b0")
    actor = ("--depth", "svc", "--connect-timeout", "60")
    return {n: start("C", n, "actor", "--name", n, *actor) for n in ("actor-0", "actor-1")}


def test_real_learner_depthsvc_and_actors_train_across_hosts(tmp_path):
    """The real processes: training progresses, weights reach host C, a cut heals."""
    names = [*NAMES, "observer"]
    with Lab(["A", "B", "C"]) as lab:
        pairs = certs.make_site(tmp_path, ["router", *names], hosts=(lab.addrs["A"],))
        users = security.write_users_file(tmp_path / "users.txt", names)
        endpoint = _start_router(lab, tmp_path, pairs)
        conf = {n: str(_client_config(tmp_path, n, pairs, users, endpoint)) for n in names}
        actors = _start_real_processes(lab, tmp_path, conf)
        seen = tmp_path / "observer.status.json"
        observer = ["observer", "--connect", endpoint, "--status", str(seen)]
        settings = ["--settings", str(_write_settings(tmp_path, "observer", pairs, users))]
        lab.popen("C", [sys.executable, str(ROLES), *observer, *settings])
        forger = _start_role(
            lab, "C", "attacker", endpoint, tmp_path / "actor-0.settings.json", "forger"
        )

        def metric(comp: str, key: str) -> float:
            value = _status(seen).get("metrics", {}).get(comp, {}).get(key)
            return float(value) if isinstance(value, int | float) else -1.0

        def versions() -> list[float]:
            return [metric(f"actor/{n}", "policy_version") for n in actors]

        # Training progresses and its weights reach host C.
        t0 = time.monotonic()
        assert wait_until(lambda: min(versions()) >= 1, 75, 0.5), _status(seen)
        first_weights_s = time.monotonic() - t0
        updates = metric("learner/main", "charts/updates")
        lab.cut("C")
        time.sleep(5.0)  # the fault
        lab.restore("C")
        v_cut = max(versions())
        t1 = time.monotonic()
        assert wait_until(lambda: min(versions()) > v_cut, 60, 0.5), _status(seen)
        healed_s = time.monotonic() - t1
        assert metric("learner/main", "charts/updates") > updates
        assert all(p.poll() is None for p in actors.values()), "an actor died"
        # Valid weights forged with actor-0's credentials, sent all along: never adopted.
        assert _status(forger).get("well_formed", 0) > 0, _status(forger)
        assert max(versions()) < 10**6
        final = _status(seen)["metrics"]
        print(
            f"real multihost: first weights at C after {first_weights_s:.1f} s,"
            f" new weights at C {healed_s:.1f} s after the link came back;",
            {
                c: {
                    k: v
                    for k, v in m.items()
                    if "lost" in k or "resent" in k or "policy_version" in k
                }
                for c, m in final.items()
            },
        )
