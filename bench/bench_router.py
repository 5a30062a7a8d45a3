"""What the router and its security cost: plain TCP vs TLS vs mutual TLS + usrpwd + ACL.

    .venv/bin/python bench/bench_router.py [--seconds 3] [--rounds 3]

In one run, `oda router` runs as a subprocess in each of three set-ups; a publisher client
puts experience-chunk-sized payloads (8 records × 19.2 KB ≈ 154 KB, DESIGN.md) and small
ones (1 KB) through it to a subscriber client, as fast as the reliable, blocking path
allows. Rounds alternate the set-ups so that all see the same machine load. Measured:
messages/s and MB/s delivered, and the router process's CPU seconds per delivered GB
(psutil). Shared memory is off, as between hosts (on one host Zenoh would hand the
payloads over in shared memory and the router would copy nothing), from which docs/SCALING.md derives how many actors one router core carries.
Writes docs/bench_router.json and prints a table.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import psutil
import zenoh

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from common import keys  # noqa: E402
from common.app import certs, security  # noqa: E402
from common.zenoh_setup import ZenohOptions, build_config  # noqa: E402

RUN = "bench-router"
SIZES = {"chunk_154KB": 8 * 19_200, "small_1KB": 1024}
SETUPS = ("tcp", "tls_mtls", "tls_mtls_usrpwd_acl")
# Zenoh hands same-host payloads over in shared memory; hosts apart have only the wire.
NO_SHM = {"transport": {"shared_memory": {"enabled": False}}}


def _setup_settings(
    setup: str, site: dict, users: dict[str, str], tmp: Path
) -> tuple[list[str], dict, dict]:
    """(router CLI args, publisher settings, subscriber settings) for one set-up."""
    if setup == "tcp":
        return [], {}, {}

    def tls(n: str) -> dict:
        return security.tls_settings(
            security.TlsFiles(site["ca"].cert, site[n].cert, site[n].key, mutual=True)
        )

    args = [
        "--tls-ca",
        str(site["ca"].cert),
        "--tls-cert",
        str(site["router"].cert),
        "--tls-key",
        str(site["router"].key),
        "--mtls",
    ]
    pub, sub = tls("actor-0"), tls("learner")
    if setup.endswith("acl"):
        args += ["--users", str(tmp / "users.txt"), "--acl", "--acl-run", RUN]
        pub |= security.usrpwd_settings("actor-0", users["actor-0"])
        sub |= security.usrpwd_settings("learner", users["learner"])
    return args, pub, sub


def _start_router(proto: str, args: list[str], tmp: Path) -> tuple[subprocess.Popen, str]:
    conf = tmp / "no-shm.json5"  # across hosts there is no shared memory: measure the wire
    conf.write_text(json.dumps(NO_SHM))
    argv = ["router", "--listen", f"{proto}/127.0.0.1:0", "--zenoh-config", str(conf), *args]
    proc = subprocess.Popen(
        [sys.executable, "-m", "common.app.cli", *argv],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        cwd=ROOT,
    )
    line = proc.stdout.readline()
    if not line.startswith("oda router listening on"):
        raise RuntimeError(f"router did not start: {line}{proc.stdout.read()}")
    return proc, line.split()[-1]


def _client(endpoint: str, settings: dict) -> zenoh.Session:
    conf = build_config(ZenohOptions(mode="client", connect=(endpoint,), connect_timeout_s=10))
    conf.insert_json5("transport/shared_memory/enabled", "false")
    return zenoh.open(security.apply_settings(conf, settings))


def _measure(
    pub: zenoh.Session, sub: zenoh.Session, size: int, seconds: float, router: psutil.Process
) -> dict:
    key = keys.exp(RUN, "actor-0")
    got = {"n": 0, "bytes": 0}
    lock = threading.Lock()

    def on_sample(sample: zenoh.Sample) -> None:
        with lock:
            got["n"] += 1
            got["bytes"] += len(sample.payload)

    subscriber = sub.declare_subscriber(key, on_sample)
    publisher = pub.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK)
    payload = bytes(size)
    deadline = time.monotonic() + 5
    while got["n"] == 0 and time.monotonic() < deadline:  # routed before timing starts
        publisher.put(payload)
        time.sleep(0.01)
    with lock:
        got.update(n=0, bytes=0)
    cpu0, t0 = sum(router.cpu_times()[:2]), time.perf_counter()
    sent = 0
    while time.perf_counter() - t0 < seconds:
        publisher.put(payload)
        sent += 1
    time.sleep(0.3)  # let the last in-flight messages land (counted, not timed against)
    elapsed = time.perf_counter() - t0
    cpu = sum(router.cpu_times()[:2]) - cpu0
    publisher.undeclare()
    subscriber.undeclare()
    with lock:
        n, nbytes = got["n"], got["bytes"]
    return {
        "sent": sent,
        "delivered": n,
        "msgs_per_s": n / elapsed,
        "mb_per_s": nbytes / elapsed / 1e6,
        "router_cpu_s_per_gb": cpu / max(nbytes / 1e9, 1e-12),
    }


def _round(setup: str, size: int, seconds: float, site: dict, users: dict, tmp: Path) -> dict:
    args, pub_s, sub_s = _setup_settings(setup, site, users, tmp)
    proc, endpoint = _start_router("tcp" if setup == "tcp" else "tls", args, tmp)
    try:
        pub, sub = _client(endpoint, pub_s), _client(endpoint, sub_s)
        try:
            return _measure(pub, sub, size, seconds, psutil.Process(proc.pid))
        finally:
            pub.close()
            sub.close()
    finally:
        proc.terminate()
        proc.wait(10)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=3.0, help="Timed seconds per round.")
    ap.add_argument("--rounds", type=int, default=3, help="Rounds per set-up and size.")
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "bench_router.json")
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="oda-bench-router-"))
    site = certs.make_site(tmp, ["router", "learner", "actor-0"])
    users = security.write_users_file(tmp / "users.txt", ["learner", "actor-0"])
    results: dict = {}
    for size_name, size in SIZES.items():
        runs: dict[str, list[dict]] = {s: [] for s in SETUPS}
        for _ in range(args.rounds):
            for setup in SETUPS:  # interleaved: every set-up sees the same load
                runs[setup].append(_round(setup, size, args.seconds, site, users, tmp))
        results[size_name] = {
            s: {k: statistics.median(r[k] for r in rs) for k in rs[0]} for s, rs in runs.items()
        }
    print(
        f"{'payload':<12} {'set-up':<22} {'msgs/s':>9} {'MB/s':>8} {'vs tcp':>7} {'router CPU s/GB':>16}"
    )
    for size_name, by_setup in results.items():
        base = by_setup["tcp"]["mb_per_s"]
        for setup, r in by_setup.items():
            r["ratio_vs_tcp"] = r["mb_per_s"] / base
            print(
                f"{size_name:<12} {setup:<22} {r['msgs_per_s']:>9.0f} {r['mb_per_s']:>8.1f} {r['ratio_vs_tcp']:>7.2f} {r['router_cpu_s_per_gb']:>16.2f}"
            )
    doc = {
        "what": "oda router throughput by security set-up (publisher → router → subscriber, loopback)",
        "command": "python bench/bench_router.py " + " ".join(sys.argv[1:]),
        "machine": {
            "cpus": psutil.cpu_count(),
            "platform": platform.platform(),
            "python": platform.python_version(),
        },
        "seconds_per_round": args.seconds,
        "rounds": args.rounds,
        "results": results,
    }
    args.out.write_text(json.dumps(doc, indent=2) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
