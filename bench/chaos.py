"""Chaos on one machine: kill, restart and flood a real oda run, and count what survives.

    .venv/bin/python bench/chaos.py [--actors 2] [--out docs/chaos.json]
    .venv/bin/python bench/chaos.py --soak-minutes 60 --side-by-side --netns   # the soak

With `--soak-minutes` it is the soak instead (bench/soak.py): `oda up` and its supervisor
under scheduled SIGKILLs, link cuts and a flood, beside an undisturbed run (`--baseline`).
Without it, the fault sequence below:

Real processes (`oda router`, `oda learner`, `oda depthsvc`, `oda actor --depth svc`),
all Zenoh clients of the router on loopback, so that any of them can die and come back.
Once the learner trains, in order:

1. flood: malformed messages on every key (exp, episodes, weights, ack, depth queries,
   metrics queries): garbage bytes, msgpack that is not a map, wrong version or kind,
   missing fields, wrong dtypes and shapes, non-finite numbers, weights whose data is not
   safetensors. Every receiver must count and drop them, and keep working;
2. an actor SIGKILLed at random and restarted under the same name (as a supervisor with a
   fixed identity would);
3. the learner SIGKILLed and resumed from its latest checkpoint (`--resume`);
4. the depth service restarted;
5. another actor SIGKILLed and restarted;
6. the depth service away for `--outage-s` seconds, then back.

Then every component's metrics are read (`oda metrics` does the same query), the learner
is stopped cleanly, and its last checkpoint is loaded back (replay buffer included) and
sampled. Prints a table; writes docs/chaos.json (figures in docs/RELIABILITY.md).
No access control here on purpose: the flood must reach every receiver.
"""

from __future__ import annotations

import argparse
import json
import os
import random
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import msgpack
import numpy as np
import zenoh

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from actors.audit import AUDIT_ENV  # noqa: E402
from common import keys, wire  # noqa: E402
from common import metric_names as M  # noqa: E402
from common.app.progress import flatten  # noqa: E402
from common.metrics import collect_metrics  # noqa: E402
from common.zenoh_setup import ZenohOptions, build_config  # noqa: E402

RUN = "chaos"
LEARNER_ARGS = ["--capacity", "4000", "--min-fill", "200", "--batch-size", "16",
                "--checkpoint-every", "8", "--weights-every", "10"]  # fmt: skip


class Cluster:
    """The run's processes, each restartable; logs in `tmp`."""

    def __init__(self, tmp: Path, endpoint: str) -> None:
        self.tmp, self.endpoint, self.procs = tmp, endpoint, {}

    def start(self, name: str, argv: list[str]) -> subprocess.Popen:
        log = open(self.tmp / f"{name}.log", "a")  # noqa: SIM115 (the process owns it)
        cmd = ["nice", "-n", "10", sys.executable, "-m", "common.app.cli", *argv]
        env = {**os.environ, AUDIT_ENV: str(self.tmp / "audit")}  # the actors log what they fly
        self.procs[name] = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, cwd=ROOT, env=env)  # fmt: skip
        return self.procs[name]

    def client_args(self) -> list[str]:
        return ["--run", RUN, "--mode", "client", "--connect", self.endpoint]

    def learner(self, resume: bool) -> None:
        extra = ["--resume", RUN] if resume else []
        self.start("learner", ["learner", *self.client_args(), "--runs-dir", str(self.tmp / "runs"),
                               "--connect-timeout", "30", *LEARNER_ARGS, *extra])  # fmt: skip

    def depthsvc(self) -> None:
        self.start("depthsvc", ["depthsvc", *self.client_args(), "--replica", "r0"])

    def actor(self, name: str) -> None:
        self.start(name, ["actor", *self.client_args(), "--name", name, "--depth", "svc",
                          "--connect-timeout", "30"])  # fmt: skip

    def kill(self, name: str, sig: str = "KILL") -> float:
        proc = self.procs[name]
        t0 = time.monotonic()
        proc.send_signal(9 if sig == "KILL" else 15)
        proc.wait(60)
        return time.monotonic() - t0

    def stop_all(self) -> dict[str, float]:
        """SIGTERM in dependency order (actors, learner, depthsvc, router); seconds each took."""
        order = sorted(
            self.procs,
            key=lambda n: ("actor", "learner", "depthsvc", "router").index(n.split("-")[0]),
        )
        took = {}
        for name in order:
            proc, t0 = self.procs[name], time.monotonic()
            if proc.poll() is None:
                proc.terminate()
            try:
                proc.wait(90)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
            took[name] = round(time.monotonic() - t0, 1)
        return took


def malformed_exp(actor: str) -> list[tuple[str, bytes]]:
    """Experience chunks broken in every way the wire format checks for."""
    n = 4
    good = wire.ExpChunk(
        actor=actor, seq=10**6, policy_version=0,
        frames=np.zeros((n, 120, 160), np.uint8), vecs=np.zeros((n, 4), np.float32),
        first=np.zeros(n, bool), actions=np.zeros(n, np.int64), rewards=np.zeros(n, np.float32),
        terminated=np.zeros(n, bool), truncated=np.zeros(n, bool),
    )  # fmt: skip
    base = msgpack.unpackb(wire.encode(good))
    variants = {
        "garbage": random.randbytes(200),
        "not_a_map": msgpack.packb([1, 2, 3]),
        "bad_version": msgpack.packb(base | {"v": 99}),
        "bad_kind": msgpack.packb(base | {"kind": "nope"}),
        "missing_field": msgpack.packb({k: v for k, v in base.items() if k != "rewards"}),
        "bad_dtype": msgpack.packb(base | {"rewards": base["rewards"] | {"dtype": "float64"}}),
        "bad_size": msgpack.packb(base | {"frames": base["frames"] | {"shape": [n, 120, 161]}}),
        "non_finite": msgpack.packb(
            base | {"rewards": wire.pack_array(np.full(n, np.nan, np.float32))}
        ),
        "wrong_frame_shape": msgpack.packb(
            base | {"frames": wire.pack_array(np.zeros((n, 7), np.uint8))}
        ),
    }
    return list(variants.items())


def flood(session: zenoh.Session, actors: list[str], rounds: int) -> dict[str, int]:
    """Put / query malformed messages on every key; returns how many were sent, by key."""
    sent: dict[str, int] = {}
    bad_weights = msgpack.packb({"v": 1, "kind": "weights", "version": 10**9, "algo": "dqn",
                                 "net": {}, "step": 0, "data": b"not safetensors"})  # fmt: skip
    junk = [random.randbytes(64), msgpack.packb("str"), msgpack.packb({"v": 1, "kind": "ack"})]
    for _ in range(rounds):
        for actor in [*actors, "intruder"]:
            for _variant, payload in malformed_exp(actor):
                session.put(keys.exp(RUN, actor), payload)
                sent["exp"] = sent.get("exp", 0) + 1
            for payload in junk:
                session.put(keys.episodes(RUN, actor), payload)
                session.put(keys.ack(RUN, actor), payload)
                sent["episodes"] = sent.get("episodes", 0) + 1
                sent["ack"] = sent.get("ack", 0) + 1
        for payload in [bad_weights, *junk]:
            session.put(keys.weights(RUN), payload)
            sent["weights"] = sent.get("weights", 0) + 1
        for payload in junk:
            list(session.get(keys.depth_all(RUN), payload=payload, timeout=1.0))
            list(session.get(keys.metrics_all(RUN), payload=payload, timeout=1.0))
            sent["depth_query"] = sent.get("depth_query", 0) + 1
            sent["metrics_query"] = sent.get("metrics_query", 0) + 1
    return sent


def metrics_of(session: zenoh.Session) -> dict[str, dict]:
    return {f"{c.role}/{c.ident}": c.values for c in collect_metrics(session, RUN, timeout_s=3.0)}


def wait_for(predicate, timeout_s: float, poll_s: float = 0.5) -> float | None:
    """Seconds until `predicate()` held, or None after `timeout_s`."""
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout_s:
        if predicate():
            return time.monotonic() - t0
        time.sleep(poll_s)
    return None


WATCH = (
    "reject",
    "error",
    "lost",
    "dup",
    "fail",
    "outage",
    "drop",
    "resent",
    "abandon",
    "inserts",
    "chunks",
)


def counters_delta(before: dict[str, dict], after: dict[str, dict]) -> dict[str, dict]:
    """Per component, how much each fault-related counter grew (names containing WATCH;
    rates left out). A component that restarted in between shows negative growth."""
    out = {}
    for comp, raw in after.items():
        values, old = flatten(raw), flatten(before.get(comp, {}))
        grew = {
            k: v - old.get(k, 0)
            for k, v in values.items()
            if isinstance(v, int | float)
            and not isinstance(v, bool)
            and "_per_s" not in k
            and any(w in k for w in WATCH)
            and v != old.get(k, 0)
        }
        if grew:
            out[comp] = grew
    return out


def learner_value(session: zenoh.Session, key: str) -> float:
    m = metrics_of(session)
    vals = [v.get(key) for c, v in m.items() if c.startswith("learner/")]
    return float(vals[0]) if vals and vals[0] is not None else -1.0


def actor_value(session: zenoh.Session, name: str, key: str) -> float:
    value = metrics_of(session).get(f"actor/{name}", {}).get(key)
    return float(value) if isinstance(value, int | float) else -1.0


def phase(report: dict, name: str, session: zenoh.Session, action) -> None:
    """Run one fault, and record what the counters did and whether training went on."""
    before = metrics_of(session)
    t0 = time.monotonic()
    detail = action() or {}
    updates0 = learner_value(session, M.UPDATES)
    recovered = wait_for(lambda: learner_value(session, M.UPDATES) > updates0 + 5, 120)
    after = metrics_of(session)
    report[name] = {
        **detail,
        "seconds": round(time.monotonic() - t0, 1),
        "training_resumed_after_s": None if recovered is None else round(recovered, 1),
        "counters": counters_delta(before, after),
        "components_answering": sorted(after),
    }
    print(f"[chaos] {name}: {json.dumps(report[name])[:400]}", flush=True)


def verify_checkpoint(runs: Path, audit: Path | None = None) -> dict:
    """Load the checkpoint `--resume` would (the newest that matches its manifest), replay
    included, and sample from it; with the actors' audit logs, check every live transition
    against what its actor flew."""
    from learner.checkpoint import load_sound_checkpoint

    loaded, skipped = load_sound_checkpoint(runs / RUN / "checkpoints", with_replay=True)
    passed_over = [f"{p.name}: {why}" for p, why in skipped]
    if loaded is None:
        return {"ok": False, "why": "no sound checkpoint", "passed_over": passed_over}
    path, replay = loaded.path, loaded.replay
    batch = replay.sample(16) if replay is not None and replay.size > 0 else None
    finite = all(np.isfinite(t.float()).all().item() for t in loaded.model.values())
    stacks = None
    if audit is not None and replay is not None:
        from bench.stack_audit import check_stacks

        stacks = check_stacks(replay, audit)
    return {
        "ok": bool(batch is not None and finite) and (stacks is None or stacks["ok"]),
        "stacks_equal_what_actors_saw": stacks,
        "path": str(path.name),
        "passed_over": passed_over,
        "replay_size": None if replay is None else int(replay.size),
        "model_tensors": len(loaded.model),
        "model_finite": finite,
        "state_counters": loaded.state.get("counters"),
    }


class Faults:
    """The faults, each returning what it did (for the report)."""

    def __init__(
        self, cluster: Cluster, session: zenoh.Session, actors: list[str], outage_s: float
    ):
        self.cluster, self.session, self.actors, self.outage_s = cluster, session, actors, outage_s

    def kill_actor(self) -> dict:
        """SIGKILL a random actor; restart it under the same id, as a supervisor would."""
        victim = random.choice(self.actors)
        self.cluster.kill(victim)
        time.sleep(2.0)  # a supervisor's restart delay
        self.cluster.actor(victim)
        back = wait_for(lambda: actor_value(self.session, victim, M.CHUNKS_SUBMITTED) >= 10, 120)
        return {"victim": victim, "restarted_as": victim,
                "restarted_actor_sent_10_chunks_after_s": back and round(back + 2.0, 1)}  # fmt: skip

    def kill_learner(self) -> dict:
        """SIGKILL the learner once it has a checkpoint; resume it from there."""
        wait_for(lambda: (self.cluster.tmp / "runs" / RUN / "checkpoints").exists(), 60)
        at_kill = {k: learner_value(self.session, k) for k in (M.UPDATES, M.INSERTS)}
        self.cluster.kill("learner")
        time.sleep(2.0)
        self.cluster.learner(resume=True)
        back = wait_for(lambda: learner_value(self.session, M.UPDATES) >= 0, 120)
        resumed = {k: learner_value(self.session, k) for k in (M.UPDATES, M.INSERTS)}
        return {"at_kill": at_kill, "at_resume": resumed,
                "learner_back_after_s": None if back is None else round(back + 2.0, 1)}  # fmt: skip

    def restart_depth(self) -> dict:
        took = self.cluster.kill("depthsvc", "TERM")
        self.cluster.depthsvc()
        return {"stop_s": round(took, 2)}

    def depth_outage(self) -> dict:
        self.cluster.kill("depthsvc", "TERM")
        time.sleep(self.outage_s)  # the fault: the depth service away this long
        alive = {a: self.cluster.procs[a].poll() is None for a in self.actors}
        self.cluster.depthsvc()
        return {"outage_s": self.outage_s, "actors_alive_at_end_of_outage": alive}


def run_faults(
    report: dict, cluster: Cluster, session: zenoh.Session, args, actors: list[str]
) -> None:
    warm = wait_for(lambda: learner_value(session, M.UPDATES) > 20, 600)
    report["warm_up_s"] = None if warm is None else round(warm, 1)
    if warm is None:
        raise SystemExit(f"the learner never trained; logs in {cluster.tmp}")
    faults = Faults(cluster, session, actors, args.outage_s)
    phase(report, "flood", session, lambda: {"sent": flood(session, actors, args.flood_rounds)})
    phase(report, "actor_sigkill", session, faults.kill_actor)
    phase(report, "learner_sigkill_resume", session, faults.kill_learner)
    phase(report, "depthsvc_restart", session, faults.restart_depth)
    phase(report, "actor_sigkill_2", session, faults.kill_actor)
    phase(report, "depthsvc_long_outage", session, faults.depth_outage)
    report["alive_before_stop"] = {n: p.poll() is None for n, p in cluster.procs.items()}
    report["final_metrics"] = metrics_of(session)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--actors", type=int, default=2, help="Actor processes.")
    ap.add_argument("--flood-rounds", type=int, default=30, help="Rounds of malformed messages.")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--outage-s", type=float, default=20.0, help="Long depth-service outage.")
    ap.add_argument(
        "--out", type=Path, default=None, help="Default docs/chaos.json (soak: docs/soak.json)."
    )
    soak = ap.add_argument_group("soak (bench/soak.py): oda up under scheduled faults")
    soak.add_argument(
        "--soak-minutes", type=float, default=0.0, help="Soak this long (0: no soak)."
    )
    soak.add_argument(
        "--actor-every", type=float, default=120.0, help="SIGKILL an actor every N s."
    )
    soak.add_argument(
        "--depth-every", type=float, default=600.0, help="SIGKILL the depth service every N s."
    )
    soak.add_argument(
        "--learner-at", type=float, default=1800.0, help="SIGKILL the learner once, at N s."
    )
    soak.add_argument(
        "--cut-at",
        type=float,
        nargs="*",
        default=[1200.0, 2400.0],
        help="Cut the links at these s.",
    )
    soak.add_argument("--cut-s", type=float, default=12.0, help="How long each link cut lasts.")
    soak.add_argument("--baseline", action="store_true", help="First an undisturbed run as long.")
    soak.add_argument(
        "--netns", action="store_true", help="Run in a new network namespace (root): link cuts."
    )
    soak.add_argument(
        "--side-by-side",
        action="store_true",
        help="The undisturbed twin at the same time as the soak, each in its own namespace.",
    )
    soak.add_argument("--in-netns", action="store_true", help=argparse.SUPPRESS)
    soak.add_argument("--only", choices=("baseline", "soak"), help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.soak_minutes and args.side_by_side and not args.only:
        from bench import soak as soak_bench

        args.out = args.out or ROOT / "docs" / "soak.json"
        return soak_bench.side_by_side(args)
    if args.soak_minutes:
        if args.netns and not args.in_netns:  # re-run inside a namespace of its own
            argv = ["unshare", "-n", sys.executable, __file__, *sys.argv[1:], "--in-netns"]
            os.execvp("unshare", argv)
        from bench import soak as soak_bench

        args.out = args.out or ROOT / "docs" / "soak.json"
        return soak_bench.main(args)
    args.out = args.out or ROOT / "docs" / "chaos.json"
    random.seed(args.seed)
    tmp = Path(tempfile.mkdtemp(prefix="oda-chaos-"))
    from common.zenoh_setup import free_port

    endpoint = f"tcp/127.0.0.1:{free_port()}"
    cluster = Cluster(tmp, endpoint)
    cluster.start("router", ["router", "--listen", endpoint])
    actors = [f"actor-{i}" for i in range(args.actors)]
    cluster.depthsvc()
    cluster.learner(resume=False)
    for a in actors:
        cluster.actor(a)
    conf = build_config(ZenohOptions(mode="client", connect=(endpoint,), connect_timeout_s=30))
    report: dict = {"command": "python bench/chaos.py " + " ".join(sys.argv[1:]), "logs": str(tmp)}
    t_start = time.monotonic()
    with zenoh.open(conf) as session:
        try:
            run_faults(report, cluster, session, args, actors)
        finally:
            report["stop_seconds"] = cluster.stop_all()
    report["exit_codes"] = {n: p.returncode for n, p in cluster.procs.items()}
    report["checkpoint"] = verify_checkpoint(tmp / "runs", tmp / "audit")
    report["total_s"] = round(time.monotonic() - t_start, 1)
    args.out.write_text(json.dumps(report, indent=2, default=str) + "\n")
    summary = {k: report[k] for k in ("alive_before_stop", "exit_codes", "checkpoint")}
    print(json.dumps(summary, indent=1))
    print(f"wrote {args.out}; logs in {tmp}")


if __name__ == "__main__":
    main()
