"""Weight adoption latency: learner publish → every actor acting on the new version.

The learner's own broadcaster (learner/broadcast.py) puts the thesis Q-network's weights
(a new version every --period s) over Zenoh on loopback to N real actor processes flying
oda/UavNav-v0 with ground-truth depth. Each actor records the monotonic time at which it
adopted each version (between two env steps: the next action uses it); CLOCK_MONOTONIC
is shared by the processes of one machine, so latency = adoption − publish. Target
(issue 3): p99 ≤ 100 ms.

    .venv/bin/python bench/bench_weights.py           # writes docs/bench_weights.json
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

RUN = "bench-weights"


def child(port: int, name: str, out: Path) -> None:
    """One actor process: fly until the stop key, then write its adoption times."""
    import threading

    import torch

    from actors.actor import Actor, ActorConfig
    from common.zenoh_setup import ZenohOptions, loopback, open_session

    torch.set_num_threads(1)
    stop = threading.Event()
    with open_session(ZenohOptions(connect=(loopback(port),), connect_timeout_s=30)) as s:
        sub = s.declare_subscriber(f"oda/{RUN}/stop", lambda _s: stop.set())
        actor = Actor(ActorConfig(run=RUN, name=name, seed=1), s, stop)
        t0 = time.monotonic()
        actor.run()
        seconds = time.monotonic() - t0
        sub.undeclare()
    doc = {"adoptions": list(actor.weights.adoptions), "steps": actor.env_steps, "s": seconds}
    out.write_text(json.dumps(doc))


def probe(port: int, out: Path) -> None:
    """A process with no env: when Zenoh hands each version over (the network part alone)."""
    import threading

    from common import keys, wire
    from common.metrics import serve_metrics
    from common.zenoh_setup import ZenohOptions, loopback, open_session

    arrivals: list[tuple[int, float]] = []
    stop = threading.Event()

    def on_weights(sample) -> None:
        t = time.monotonic()
        arrivals.append((wire.decode_map(sample.payload.to_bytes())["version"], t))

    with open_session(ZenohOptions(connect=(loopback(port),), connect_timeout_s=30)) as s:
        subs = [
            s.declare_subscriber(keys.weights(RUN), on_weights),
            s.declare_subscriber(f"oda/{RUN}/stop", lambda _s: stop.set()),
        ]
        with serve_metrics(s, RUN, "actor", "probe", dict):
            stop.wait(600)
        for sub in subs:
            sub.undeclare()
    out.write_text(json.dumps(arrivals))


def weights_message(version: int):
    import torch

    from common import wire
    from common.net_config import uav_net_config
    from common.qnet import build_qnet
    from common.weights import net_to_bytes

    torch.manual_seed(version)
    cfg = uav_net_config()
    return wire.Weights(
        version, "dqn", cfg.to_json(), 1000 * version, net_to_bytes(build_qnet(cfg))
    )


def percentile(xs: list[float], q: float) -> float:
    xs = sorted(xs)
    return xs[min(len(xs) - 1, round(q / 100 * (len(xs) - 1)))]


def bench(actors: int, versions: int, period_s: float, tmp: Path) -> dict:
    from common import keys
    from common.metrics import alive_components
    from common.zenoh_setup import ZenohOptions, free_port, loopback, open_session
    from learner.broadcast import WeightsBroadcaster

    port = free_port()
    msgs = [weights_message(v) for v in range(1, versions + 1)]
    published: dict[int, float] = {}
    with open_session(ZenohOptions(listen=(loopback(port),))) as s:
        procs = [
            subprocess.Popen([sys.executable, __file__, "--child", str(port), f"w{i}", str(tmp / f"w{i}.json")])
            for i in range(actors)
        ]  # fmt: skip
        procs.append(
            subprocess.Popen([sys.executable, __file__, "--probe", str(port), str(tmp / "probe.json")])
        )  # fmt: skip
        deadline = time.monotonic() + 120
        while len(alive_components(s, RUN)) < actors + 1 and time.monotonic() < deadline:
            time.sleep(0.2)
        time.sleep(2.0)  # let every actor settle into its loop (first resets, imports)
        caster = WeightsBroadcaster(s, RUN)
        for m in msgs:
            published[m.version] = time.monotonic()
            caster.publish(m)
            time.sleep(period_s)
        time.sleep(1.0)
        s.put(f"oda/{RUN}/stop", b"")
        for p in procs:
            p.wait(60)
        caster.close()
        assert keys.weights(RUN)
    lat, missed, step_ms = [], 0, []
    arrivals = json.loads((tmp / "probe.json").read_text())
    transport = [1000 * (t - published[v]) for v, t in arrivals if v in published]
    for i in range(actors):
        doc = json.loads((tmp / f"w{i}.json").read_text())
        adopted = {v: t for v, t in doc["adoptions"]}
        step_ms.append(1000 * doc["s"] / max(doc["steps"], 1))
        for v, t_pub in published.items():
            if v in adopted:
                lat.append(1000 * (adopted[v] - t_pub))
            else:
                missed += 1
    return {
        "what": "learner WeightsBroadcaster.publish → actor adopted the version (acts with it "
        "at its next step); thesis Q-network (uav_net_config), oda/UavNav-v0 gt-depth actors, "
        "Zenoh loopback",
        "actors": actors,
        "versions": versions,
        "period_s": period_s,
        "weights_bytes": len(msgs[0].data),
        "samples": len(lat),
        "actor_ms_per_step": round(sum(step_ms) / len(step_ms), 1),
        "note": "adoption happens between env steps, so latency ≥ the rest of the current "
        "step; a version is 'missed' when a newer one replaced it in the ring of 1 first",
        "load_average_1min": round(os.getloadavg()[0], 1),
        "missed": missed,
        "p50_ms": round(percentile(lat, 50), 2),
        "p90_ms": round(percentile(lat, 90), 2),
        "p99_ms": round(percentile(lat, 99), 2),
        "max_ms": round(max(lat), 2),
        "transport_p50_ms": round(percentile(transport, 50), 2),
        "transport_p99_ms": round(percentile(transport, 99), 2),
        "transport_note": "publish → the payload handed to a subscriber callback in a probe "
        "process with no env (the network part alone, no env step to wait for)",
        "target_p99_ms": 100,
        "command": f"python bench/bench_weights.py --actors {actors} --versions {versions}",
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--actors", type=int, default=3)
    ap.add_argument("--versions", type=int, default=60)
    ap.add_argument("--period", type=float, default=0.25, help="seconds between versions")
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "bench_weights.json")
    ap.add_argument("--child", nargs=3, default=None, help=argparse.SUPPRESS)
    ap.add_argument("--probe", nargs=2, default=None, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.probe:
        probe(int(args.probe[0]), Path(args.probe[1]))
        return
    if args.child:
        child(int(args.child[0]), args.child[1], Path(args.child[2]))
        return
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        r = bench(args.actors, args.versions, args.period, Path(tmp))
    print(
        f"{r['samples']} adoptions ({r['actors']} actors × {r['versions']} versions, {r['missed']} missed)"
    )
    print(f"{'p50':>6}{'p90':>8}{'p99':>8}{'max':>8}   ms (target p99 ≤ 100)")
    print(f"{r['p50_ms']:>6.1f}{r['p90_ms']:>8.1f}{r['p99_ms']:>8.1f}{r['max_ms']:>8.1f}")
    print(f"transport alone: p50 {r['transport_p50_ms']} ms, p99 {r['transport_p99_ms']} ms")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(r, indent=2) + "\n")


if __name__ == "__main__":
    main()
