"""A soak against `oda up` and its supervisor: kill its parts on a schedule, flood every key
with garbage, cut the links, and measure what training keeps (`bench/chaos.py --soak`).

`oda up` runs as its own process (UavNav, the depth service, `--restart-learner`), on
one loopback port in a network namespace of its own (`unshare -n`, when root may), so
that a "link cut" can take loopback down under every process of the run at once. Beside
it this driver:

- SIGKILLs an actor every `--actor-every` s (a random child of `oda actor --count N`),
  the depth service every `--depth-every` s and the learner once at `--learner-at` s,
  and lets the supervisors bring them back;
- cuts the links (loopback down) for `--cut-s` s at each `--cut-at` time;
- floods malformed messages on every key throughout (bench/chaos.py `flood`), plus
  weights signed with a key that is not the run's;
- reads every component's metrics every 2 s.

Reported (JSON): restarts per role, transitions lost per kill (a killed actor: what it
had submitted but not had acked, from its last metrics; the learner: inserts at the kill
less the resumed learner's), chunks resent, the final checkpoint checked against its
manifest, loaded and sampled, and the learner's net updates/s beside an undisturbed run
of the same length (`--baseline`: the same command without faults, first;
`--side-by-side`: that twin at the same time, in a namespace of its own).
"""

from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import psutil
import zenoh

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from actors.audit import AUDIT_ENV  # noqa: E402
from bench.chaos import RUN, flood  # noqa: E402
from bench.stack_audit import check_stacks  # noqa: E402
from common import keys, signing, wire  # noqa: E402
from common import metric_names as M  # noqa: E402
from common.metrics import collect_metrics  # noqa: E402
from common.zenoh_setup import ZenohOptions, build_config, free_port, loopback  # noqa: E402

CHUNK_STEPS = 8
LEARNER_ARGS = ("--capacity=4000", "--min-fill=200", "--batch-size=16",
                "--checkpoint-every=15", "--weights-every=10")  # fmt: skip


def up_command(runs: Path, port: int, minutes: float, actors: int) -> list[str]:
    cmd = [sys.executable, "-m", "common.app.cli", "up", "--run", RUN, "--runs-dir", str(runs)]
    cmd += ["--port", str(port), "--minutes", str(minutes), "--actors", str(actors)]
    cmd += ["--depth", "svc", "--restart-learner", "--max-restarts", "100"]
    cmd += [f"--learner-arg={a}" for a in LEARNER_ARGS]
    return [*cmd, f"--actor-arg=--chunk-steps={CHUNK_STEPS}"]


class Watch:
    """The run's metrics, read every 2 s: the latest of each component, and the learner's
    updates and the actors' resends accumulated across their restarts."""

    def __init__(self, session: zenoh.Session) -> None:
        self.session, self.latest = session, {}
        self.samples: list[tuple[float, int]] = []  # (monotonic, learner updates)
        self.resent: dict[str, tuple[int, int]] = {}  # actor → (done before restarts, now)

    def read(self) -> dict:
        found = {f"{c.role}/{c.ident}": c.values for c in collect_metrics(self.session, RUN, 1.5)}
        self.latest.update(found)
        learner = found.get("learner/main", {})
        if isinstance(learner.get(M.UPDATES), int):
            self.samples.append((time.monotonic(), learner[M.UPDATES]))
        for comp, v in found.items():
            if comp.startswith("actor/") and isinstance(v.get(M.CHUNKS_RESENT), int):
                done, last = self.resent.get(comp, (0, 0))
                now = v[M.CHUNKS_RESENT]
                self.resent[comp] = (done + last, now) if now < last else (done, now)
        return found

    def chunks_resent(self) -> int:
        return sum(done + now for done, now in self.resent.values())

    def actors(self) -> dict[str, dict]:
        return {c.split("/", 1)[1]: v for c, v in self.latest.items() if c.startswith("actor/")}


def _netns(pid: int | str) -> str | None:
    try:
        return os.readlink(f"/proc/{pid}/ns/net")
    except OSError:  # gone, or not ours to read
        return None


def _procs(endpoint: str, *words: str) -> list[psutil.Process]:
    """This run's processes: in this driver's network namespace (a twin beside it, in its
    own, may have drawn the same port), with every word (the endpoint among them)."""
    found, ours = [], _netns("self")
    for p in psutil.process_iter(["cmdline"]):
        cmd = p.info["cmdline"] or []
        if endpoint in " ".join(cmd) and all(w in cmd for w in words) and _netns(p.pid) == ours:
            found.append(p)
    return found


class Faults:
    def __init__(self, watch: Watch, endpoint: str, log: list) -> None:
        self.watch, self.endpoint, self.log = watch, endpoint, log

    def kill_actor(self, t: float) -> None:
        kids = _procs(self.endpoint, "actor", "--name")
        if not kids:
            return
        victim = random.choice(kids)
        name = victim.cmdline()[victim.cmdline().index("--name") + 1]
        seen = self.watch.read().get(f"actor/{name}", {})
        victim.send_signal(signal.SIGKILL)
        unacked = int(seen.get(M.CHUNKS_SUBMITTED, 0)) - int(seen.get(M.CHUNKS_ACKED, 0))
        self._note(t, "actor", name=name, transitions_lost=CHUNK_STEPS * unacked)

    def kill_depthsvc(self, t: float) -> None:
        for p in _procs(self.endpoint, "depthsvc"):
            p.send_signal(signal.SIGKILL)
            self._note(t, "depthsvc", transitions_lost=0)

    def kill_learner(self, t: float) -> None:
        seen = self.watch.read().get("learner/main", {})
        for p in _procs(self.endpoint, "learner"):
            p.send_signal(signal.SIGKILL)
        inserts = seen.get(M.INSERTS, 0)
        self._note(t, "learner", inserts_at_kill=inserts, updates_at_kill=seen.get(M.UPDATES))
        # the resumed learner answers with what its checkpoint held
        deadline = time.monotonic() + 180
        while time.monotonic() < deadline:
            back = self.watch.read().get("learner/main", {})
            if back and self._restarted():  # its first answer: what the checkpoint held
                resumed = int(back.get(M.INSERTS, 0))
                self.log[-1] |= {
                    "inserts_at_resume": resumed,
                    "updates_at_resume": back.get(M.UPDATES),
                    "transitions_lost": max(0, int(inserts) - resumed),
                    "back_after_s": round(time.monotonic() - self.log[-1]["mono"], 1),
                }
                return
            time.sleep(1.0)

    def _restarted(self) -> bool:
        sup = self.watch.latest.get(f"{M.SUPERVISOR}/up", {})
        return sup.get(f"{M.RESTARTS}/learner", 0) >= 1

    def cut_links(self, t: float, seconds: float) -> None:
        for link in NETNS_LINKS:  # every link of the namespace, as a pulled cable
            subprocess.run(["ip", "link", "set", link, "down"], check=True)
        time.sleep(seconds)
        for link in NETNS_LINKS:
            subprocess.run(["ip", "link", "set", link, "up"], check=True)
        self._note(t, "link_cut", seconds=seconds)

    def _note(self, t: float, what: str, **detail) -> None:
        self.log.append({"t_s": round(t, 1), "killed": what, "mono": time.monotonic(), **detail})
        print(f"[soak] {t:6.1f} s  {what} {detail}", flush=True)


def forged_weights() -> bytes:
    """Well-formed weights signed with a key that is not the run's (version 10⁹)."""
    with tempfile.TemporaryDirectory() as tmp:
        private, _ = signing.run_key(Path(tmp))
        signer = signing.signer_from(private)
    msg = wire.Weights(10**9, "dqn", {}, 0, b"\0" * 64, epoch=time.time_ns() // 10**6 + 10**9)
    return wire.encode(signer.sign(RUN, msg))


def flood_loop(session: zenoh.Session, watch: Watch, stop: threading.Event, sent: dict) -> None:
    forged = forged_weights()
    while not stop.wait(3.0):
        names = list(watch.actors())
        try:
            for key, n in flood(session, names, rounds=1).items():
                sent[key] = sent.get(key, 0) + n
            session.put(keys.weights(RUN), forged)
            sent["forged_weights"] = sent.get("forged_weights", 0) + 1
        except zenoh.ZError:  # the link is cut: the flood waits for it like everyone
            continue


def check_buffer(runs: Path, audit: Path | None = None) -> dict:
    """The final checkpoint: its manifest, then loaded, replay included, and sampled; with
    the actors' audit logs, every live transition checked against what its actor flew."""
    from learner import manifest
    from learner.checkpoint import load_sound_checkpoint

    loaded, skipped = load_sound_checkpoint(runs / RUN / "checkpoints")
    if loaded is None:
        return {"ok": False, "skipped": [(p.name, why) for p, why in skipped]}
    replay, finite = loaded.replay, True
    if replay is None or replay.size == 0:
        return {"ok": False, "checkpoint": loaded.path.name, "why": "an empty replay buffer"}
    for _ in range(20):
        b = replay.sample(64)
        finite &= bool(np.isfinite(b.rewards).all() and np.isfinite(b.obs_vec).all())
    ids = replay.ids[: replay.size]
    live = ids[(ids >= replay.floor) & (ids < replay.total)]
    slots = live % replay.capacity
    prev, moves = replay.prev[slots], replay.is_transition[slots]
    # every transition's s record came before its s' record (a reset record is its own)
    chained = bool(((prev < live) | ~moves).all() and (prev[~moves] == live[~moves]).all())
    stacks = check_stacks(replay, audit) if audit is not None else None
    return {
        "ok": finite and chained and not skipped and (stacks is None or stacks["ok"]),
        "stacks_equal_what_actors_saw": stacks,
        "checkpoint": loaded.path.name,
        "manifest": manifest.check(loaded.path) or "sound",
        "passed_over": [(p.name, why) for p, why in skipped],
        "replay_size": int(replay.size),
        "replay_total": int(replay.total),
        "samples_finite": finite,
        "chains_ordered": chained,
        "counters": loaded.state.get("counters"),
    }


def soak(args, faults_on: bool) -> dict:
    tmp = Path(tempfile.mkdtemp(prefix=f"oda-soak-{'faults' if faults_on else 'base'}-"))
    port = free_port()
    endpoint = loopback(port)
    cmd = up_command(tmp / "runs", port, args.soak_minutes, args.actors)
    env = {**os.environ, AUDIT_ENV: str(tmp / "audit")}  # the actors log what they fly
    with (tmp / "up.log").open("w") as log:
        up = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, cwd=ROOT, env=env)
    conf = build_config(ZenohOptions(connect=(endpoint,), connect_timeout_s=0))
    events: list[dict] = []
    sent: dict[str, int] = {}
    stop = threading.Event()
    with zenoh.open(conf) as session:
        watch = Watch(session)
        faults = Faults(watch, endpoint, events)
        start = time.monotonic()
        schedule = _schedule(args) if faults_on else []
        flooder = threading.Thread(target=flood_loop, args=(session, watch, stop, sent))
        if faults_on:
            flooder.start()
        while up.poll() is None:
            t = time.monotonic() - start
            while schedule and schedule[0][0] <= t:
                _, what = schedule.pop(0)
                if what == "cut":
                    faults.cut_links(t, args.cut_s)
                else:
                    getattr(faults, f"kill_{what}")(t)
            watch.read()
            time.sleep(2.0)
        stop.set()
        if flooder.is_alive():
            flooder.join(30)
    return _report(args, tmp, up.returncode, watch, events, sent, faults_on)


def _schedule(args) -> list[tuple[float, str]]:
    end = 60 * args.soak_minutes - 30  # nothing in the last 30 s: the stop drains cleanly
    plan = [(t, "actor") for t in np.arange(args.actor_every, end, args.actor_every)]
    plan += [(t, "depthsvc") for t in np.arange(args.depth_every, end, args.depth_every)]
    plan += [(args.learner_at, "learner")]
    if args.cut_at and os.geteuid() == 0 and args.in_netns:
        plan += [(t, "cut") for t in args.cut_at]
    return sorted((float(t), w) for t, w in plan)


def _report(args, tmp, code, watch: Watch, events, sent, faults_on) -> dict:
    samples = watch.samples
    first = next(((t, u) for t, u in samples if u > 0), samples[0] if samples else (0, 0))
    last = samples[-1] if samples else (0, 0)
    net_rate = (last[1] - first[1]) / (last[0] - first[0]) if last[0] > first[0] else 0.0
    sups = {c: v for c, v in watch.latest.items() if c.startswith(M.SUPERVISOR + "/")}
    restarts: dict[str, int] = {}
    for values in sups.values():
        for k, v in values.items():
            if k.startswith(M.RESTARTS + "/"):
                restarts[k] = restarts.get(k, 0) + int(v)
    lost = [e.get("transitions_lost") for e in events if e["killed"] in ("actor", "learner")]
    actor_rejects = {
        name: {k: v for k, v in m.items() if k.startswith(M.WEIGHTS_REJECTED)}
        for name, m in watch.actors().items()
    }
    learner = watch.latest.get("learner/main", {})
    return {
        "faults": faults_on,
        "up_exit_code": code,
        "logs": str(tmp),
        "minutes": args.soak_minutes,
        "restarts": restarts,
        "events": [{k: v for k, v in e.items() if k != "mono"} for e in events],
        "transitions_lost_per_kill": lost,
        "chunks_resent": watch.chunks_resent(),
        "flood_sent": sent,
        "actor_weights_rejected": actor_rejects,
        "learner_rejected": learner.get(M.REJECTED),
        "learner_lost_chunks": learner.get(M.LOST_CHUNKS),
        "updates_first_last": [first[1], last[1]],
        "net_updates_per_s": round(net_rate, 3),
        "buffer": check_buffer(tmp / "runs", tmp / "audit"),
    }


NETNS_LINKS = ("lo", "soak0", "soak1")


def _netns_links() -> None:
    """Loopback, and a veth pair with an address: Zenoh peers tell each other their
    non-loopback locators only, so without it the actors never meet the depth service."""
    for cmd in (
        ["ip", "link", "add", "soak0", "type", "veth", "peer", "name", "soak1"],
        ["ip", "addr", "add", "10.99.0.1/24", "dev", "soak0"],
        *(["ip", "link", "set", link, "up"] for link in NETNS_LINKS),
    ):
        subprocess.run(cmd, check=True)


def main(args) -> None:
    if args.in_netns:  # inside the fresh namespace: bring up loopback and a host address
        _netns_links()
    random.seed(args.seed)
    doc: dict = {"command": "python bench/chaos.py " + " ".join(sys.argv[1:])}
    if args.only:  # one half of --side-by-side: its parent merges the two
        doc[args.only] = soak(args, faults_on=args.only == "soak")
        args.out.write_text(json.dumps(doc, indent=2, default=str) + "\n")
        return
    doc["note"] = "one 2-vCPU machine shared with other jobs: rates are noisy; compare side by side"
    if args.baseline:
        doc["baseline"] = soak(args, faults_on=False)
    doc["soak"] = soak(args, faults_on=True)
    _finish(args, doc)


def side_by_side(args) -> None:
    """The soak and its undisturbed twin at the same time, each a child in a network
    namespace of its own (a link cut in one leaves the other alone): both share the
    machine's load, so their ratio does not depend on what else ran before or after."""
    tmp = Path(tempfile.mkdtemp(prefix="oda-soak-pair-"))
    argv = [a for a in sys.argv[1:] if a not in ("--side-by-side", "--baseline")]
    halves = {}
    for role in ("baseline", "soak"):  # argparse keeps the last --out
        cmd = [sys.executable, str(ROOT / "bench" / "chaos.py"), *argv, "--only", role]
        with (tmp / f"{role}.log").open("w") as log:
            halves[role] = subprocess.Popen(
                [*cmd, "--out", str(tmp / f"{role}.json")], stdout=log, stderr=subprocess.STDOUT
            )
    print(f"[soak] side by side: logs in {tmp}", flush=True)
    doc: dict = {"command": "python bench/chaos.py " + " ".join(sys.argv[1:])}
    doc["note"] = (
        "the undisturbed twin ran at the same time as the soak, each in its own network"
        " namespace, sharing the machine's 2 vCPUs"
    )
    for role, proc in halves.items():
        if proc.wait() != 0:
            raise SystemExit(f"the {role} half failed (exit {proc.returncode}): {tmp}/{role}.log")
        doc[role] = json.loads((tmp / f"{role}.json").read_text())[role]
    _finish(args, doc)


def _finish(args, doc: dict) -> None:
    if doc.get("baseline", {}).get("net_updates_per_s"):
        ratio = doc["soak"]["net_updates_per_s"] / doc["baseline"]["net_updates_per_s"]
        doc["updates_per_s_ratio"] = round(ratio, 3)
    args.out.write_text(json.dumps(doc, indent=2, default=str) + "\n")
    print(json.dumps({k: doc[k] for k in doc if k != "command"}, indent=1, default=str)[:4000])
    print(f"wrote {args.out}")
