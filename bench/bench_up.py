"""A whole `oda up` run: the CPU each process used beside the work it did (issue 18, part 7).

Runs `oda up` for `--minutes` (learner + actors, `--depth gt` by default) once per
delivery mode — `adaptive` (issue 18: acks on receipt, credit, RFC 6298 resend timer,
pacing) and `fixed` (the delivery before it: fixed 2 s resend timeout, the inbox left
undrained while the learner is behind, acks after insertion), chosen through
`ODA_DELIVERY` in the children's environment, and with `--depth svc` the depth service's
forward pass (`fixed`: the eager torch module; `adaptive`: ONNX Runtime) — and reports
for each:

- CPU-seconds per process (psutil: user + system of every descendant of `oda up`,
  sampled every 2 s until it exits), grouped by role (learner, actor, depthsvc, other);
- the work done (the components' last metrics before the stop): env steps, chunks,
  resends, duplicates, drops, lost chunks, updates, inserts, paced seconds;
- the cost of that work measured alone in the same run (right after it, beside the same
  `--load`), on one torch thread: an env step with its depth frame, a greedy forward of
  the Q-network, encoding + decoding + storing a chunk, one update;
- useful fraction = Σ work × its cost alone / Σ CPU-seconds of all processes.

`--load` starts a CPU-heavy process (a busy loop) beside each run. `--adaptive-arg` adds
`oda up` options to the adaptive run only (today's settings beyond the delivery, e.g. the
learner's cheaper update: `--adaptive-arg=--learner-arg=--net-input=small
--adaptive-arg=--learner-arg=--compile`); the fixed run keeps the settings before issue 18,
and each run's calibration measures the update it ran.

    .venv/bin/python bench/bench_up.py --minutes 3 --depth gt   # writes docs/bench_up.json
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import psutil

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))
from common import metric_names as M  # noqa: E402

MODES = ("adaptive", "fixed")


def role_of(cmdline: list[str]) -> str:
    text = " ".join(cmdline)
    for role in ("learner", "depthsvc", "actor"):
        if f"common.app.cli {role}" in text or f" {role} " in f" {text} ":
            return role
    return "other"  # oda up itself, actor spawners' shells


def watch(proc: subprocess.Popen, every_s: float = 2.0) -> dict[int, dict]:
    """CPU-seconds of `proc` and its descendants, the last reading of each before it exits."""
    seen: dict[int, dict] = {}
    root = psutil.Process(proc.pid)
    while proc.poll() is None:
        try:
            procs = [root, *root.children(recursive=True)]
        except psutil.NoSuchProcess:
            break
        for p in procs:
            try:
                with p.oneshot():
                    t = p.cpu_times()
                    rec = seen.setdefault(p.pid, {"role": role_of(p.cmdline())})
                    rec["cpu_s"] = t.user + t.system  # children are read themselves
            except (psutil.NoSuchProcess, psutil.AccessDenied):
                continue
        time.sleep(every_s)
    return seen


def last_metrics(run_dir: Path, run: str, deadline: float) -> dict[str, dict]:
    """Poll every component's metrics until `deadline`; keep each one's newest answer."""
    from common.metrics import collect_metrics
    from common.zenoh_setup import ZenohOptions, open_session

    while not (run_dir / "up.json").exists():
        time.sleep(0.5)
    endpoint = json.loads((run_dir / "up.json").read_text())["endpoint"]
    out: dict[str, dict] = {}
    with open_session(ZenohOptions(connect=(endpoint,), connect_timeout_s=120)) as s:
        while time.monotonic() < deadline:
            for c in collect_metrics(s, run, timeout_s=2.0):
                out[f"{c.role}/{c.ident}"] = c.values
            time.sleep(3.0)
    return out


def run_mode(mode: str, args, tmp: Path) -> dict:
    run = f"bench-up-{mode}"
    cmd = [sys.executable, "-m", "common.app.cli", "up", "--run", run, "--runs-dir", str(tmp)]
    cmd += ["--minutes", str(args.minutes), "--actors", str(args.actors), "--env", args.env]
    cmd += ["--envs", str(args.envs)]
    cmd += ["--depth", args.depth, "--learner-arg=--checkpoint-every=0"]
    # today's settings before issue 18 also meant the eager depth forward
    cmd += ["--depth-backend", "eager" if mode == "fixed" else "onnx"]
    cmd += [] if mode == "fixed" else args.adaptive_arg
    env = os.environ | {"ODA_DELIVERY": mode, "OMP_NUM_THREADS": "1"}
    log = (tmp / f"{run}.log").open("wb")
    proc = subprocess.Popen(cmd, env=env, stdout=log, stderr=subprocess.STDOUT, cwd=ROOT)
    # metrics until just before `oda up` stops the actors (their counters are final then)
    import threading

    metrics: dict[str, dict] = {}
    t = threading.Thread(
        target=lambda: metrics.update(
            last_metrics(tmp / run, run, time.monotonic() + args.minutes * 60 - 2)
        ),
        daemon=True,
    )
    t.start()
    cpu = watch(proc)
    t.join(60)
    return {"cpu": cpu, "metrics": metrics, "exit_code": proc.returncode}


def update_switches(up_args: list[str]) -> dict:
    """The DQNConfig switches that change an update's cost, from `--learner-arg=` options."""
    learner = [a.removeprefix("--learner-arg=") for a in up_args if a.startswith("--learner-arg=")]
    switches: dict = {}
    for a in learner:
        if a.startswith("--net-input="):
            switches["net_input"] = a.split("=", 1)[1]
        elif a == "--compile":
            switches["compile"] = True
        else:
            raise SystemExit(f"bench_up calibrates no update with {a!r}: add it to update_switches")
    return switches


def calibrate(
    env_id: str,
    depth: str,
    backend: str = "onnx",
    switches: dict | None = None,
    n_steps: int = 300,
    n_updates: int = 15,
) -> dict:
    """CPU-seconds of each kind of work done alone, on one thread (this process). With the
    depth service (`svc`): the env step in rgb mode with the actor's own quantise and
    stacking, and the service's forward of one frame under `backend`, apart. `switches`:
    the run's DQNConfig switches (its net, so the actors' forward too, and its update)."""
    import numpy as np
    import torch

    from actors.actor import make_env
    from actors.depth_source import make_depth_source
    from actors.experience import ChunkBuilder
    from common import wire
    from common.qnet import build_qnet
    from learner.dqn import DQNAgent, DQNConfig
    from learner.envspec import net_config_for_env
    from learner.ingest import decode_chunk
    from learner.replay import ReplayBuffer

    torch.set_num_threads(1)
    oda_env = env_id.startswith("oda/")
    # the actor's own work per frame; with svc the frame's depth comes from the service,
    # whose forward is measured apart below (depth_frame_s), so gt in rgb mode stands in
    source = make_depth_source("gt" if depth == "svc" else depth, oda_env=oda_env)
    env = make_env(env_id, "train", "rgb" if depth == "svc" else source.obs_mode)
    obs, info = env.reset(seed=0)
    frame, vec = source.frame(obs, info)
    records, c0 = [], time.process_time()
    for _ in range(n_steps):
        obs, _, term, trunc, info = env.step(env.action_space.sample())
        frame, vec = source.frame(obs, info)
        records.append((frame, vec))
        if term or trunc:
            obs, info = env.reset()
    step_s = (time.process_time() - c0) / n_steps
    env.close()
    agent = DQNAgent(DQNConfig(**(switches or {})), net_config_for_env(env_id))
    net_cfg = agent.net_config
    net = build_qnet(net_cfg)
    stack = np.stack([frame] * net_cfg.stack)[None]
    f, v = torch.from_numpy(np.ascontiguousarray(stack)), torch.from_numpy(vec[None])
    with torch.inference_mode():
        net(f, v)
        c0 = time.process_time()
        for _ in range(100):
            int(net(f, v).argmax(dim=1).item())
    forward_s = (time.process_time() - c0) / 100
    buf = ReplayBuffer(capacity=4000, frame_shape=frame.shape, frame_dtype=net_cfg.frame_dtype,
                       vec_dim=net_cfg.vec_dim, stack=net_cfg.stack)  # fmt: skip
    b = ChunkBuilder("cal", 8)
    n_chunks, c0 = 0, time.process_time()
    for i, (fr, ve) in enumerate(records):
        b.add(fr, ve, i % 80 == 0, 0, 1, 0.0)
        if b.full:
            payload = wire.encode(b.take())
            chunk = decode_chunk(payload, frame.shape, net_cfg.frame_dtype, len(vec), 5)
            buf.add_chunk(chunk)
            n_chunks += 1
    chunk_s = (time.process_time() - c0) / max(n_chunks, 1)
    while buf.size < 600:  # enough for batches of 64 stacks
        for i, (fr, ve) in enumerate(records[:8]):
            b.add(fr, ve, i == 0, 0, 1, 0.0)
        buf.add_chunk(b.take())
    for _ in range(3):  # warm (and with --compile: compiled) before timing
        agent.update(buf.sample(64))
    c0 = time.process_time()
    for _ in range(n_updates):
        agent.update(buf.sample(64))
    update_s = (time.process_time() - c0) / n_updates
    cost = {"env_step_s": step_s, "forward_s": forward_s, "chunk_s": chunk_s, "update_s": update_s}
    if depth == "svc":
        from depthsvc.predictor import DepthPredictor

        predictor = DepthPredictor.load(torch_threads=1, backend=backend)
        rgb = np.asarray(obs["rgb"], dtype=np.uint8)[None]  # [1, 120, 160, 3]
        predictor.predict(rgb)
        c0 = time.process_time()
        for _ in range(50):
            predictor.predict(rgb)
        cost["depth_frame_s"] = (time.process_time() - c0) / 50
    return cost


def account(result: dict, cost: dict, chunk_steps: int = 8) -> dict:
    """Per role: CPU-seconds, work, and the useful CPU-seconds that work costs alone."""
    m = result["metrics"]
    actors = [v for k, v in m.items() if k.startswith("actor/")]
    learner = next((v for k, v in m.items() if k.startswith("learner/")), {})

    def total(key: str) -> float:
        return sum(float(a.get(key) or 0) for a in actors)

    eps = [float(a.get(M.EPSILON) or 0) for a in actors]
    greedy = 1 - (sum(eps) / len(eps) if eps else 0)
    steps, sent = total(M.ENV_STEPS), total(M.CHUNKS_SENT)
    work = {
        "env_steps": steps,
        "chunks_submitted": total(M.CHUNKS_SUBMITTED),
        "chunks_sent": sent,
        "chunks_resent": total(M.CHUNKS_RESENT),
        "chunks_dropped": total(M.CHUNKS_DROPPED),
        "chunks_abandoned": total(M.CHUNKS_ABANDONED),
        "transitions_dropped": total(M.TRANSITIONS_DROPPED),
        "paced_s": total(M.PACED_S),
        "learner_chunks": learner.get(M.CHUNKS_RECEIVED),
        "duplicates": learner.get(M.DUPLICATES),
        "lost_chunks": learner.get(M.LOST_CHUNKS),
        "inserts": learner.get(M.INSERTS),
        "updates": learner.get(M.UPDATES),
        "samples_per_insert": learner.get(M.SAMPLES_PER_INSERT),
        "rto_s": [a.get(M.RTO_S) for a in actors],
        "srtt_s": [a.get(M.SRTT_S) for a in actors],
    }
    # useful: each step once (a greedy forward where ε did not explore), each *new* chunk
    # encoded once and decoded + stored once, each update; resends and duplicates are not
    new_chunks = float(learner.get(M.CHUNKS_RECEIVED) or 0) - float(learner.get(M.DUPLICATES) or 0)
    useful = {
        "actor": steps * (cost["env_step_s"] + greedy * cost["forward_s"]),
        "learner": new_chunks * cost["chunk_s"]
        + float(learner.get(M.UPDATES) or 0) * cost["update_s"],
    }
    if "depth_frame_s" in cost:  # the depth service: each frame's forward once
        svc = [v for k, v in m.items() if k.startswith("depthsvc/")]
        work["depth_frames"] = sum(float(s.get(M.SVC_REPLIES) or 0) for s in svc)
        useful["depthsvc"] = work["depth_frames"] * cost["depth_frame_s"]
    cpu: dict[str, float] = {}
    for rec in result["cpu"].values():
        cpu[rec["role"]] = cpu.get(rec["role"], 0.0) + rec.get("cpu_s", 0.0)
    all_cpu = sum(cpu.values())
    resend_share = work["chunks_resent"] / sent if sent else 0.0
    gen = steps or 1.0
    return {
        "cpu_s": cpu,
        "useful_cpu_s": useful,
        "useful_fraction": sum(useful.values()) / all_cpu if all_cpu else None,
        "useful_fraction_by_role": {r: useful[r] / cpu[r] for r in useful if cpu.get(r)},
        "resends_per_put": resend_share,
        "duplicates_per_chunk": (work["duplicates"] or 0) / max(work["learner_chunks"] or 1, 1),
        "transitions_dropped_share": work["transitions_dropped"] / gen,
        "work": work,
        "exit_code": result["exit_code"],
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=3.0)
    ap.add_argument("--actors", type=int, default=2)
    ap.add_argument("--envs", type=int, default=1, help="envs per actor process (oda up --envs)")
    ap.add_argument("--env", default="oda/UavNav-v0")
    ap.add_argument("--depth", default="gt")
    ap.add_argument("--modes", default=",".join(MODES), help="adaptive,fixed (side by side)")
    ap.add_argument("--load", action="store_true", help="a CPU-heavy process beside each run")
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "bench_up.json")
    ap.add_argument(
        "--adaptive-arg", action="append", default=[],
        help="an `oda up` option for the adaptive run only (repeat): today's other settings",
    )  # fmt: skip
    args = ap.parse_args()
    out: dict = {"command": "python bench/bench_up.py " + " ".join(sys.argv[1:]), "runs": {}}
    with tempfile.TemporaryDirectory(prefix="bench-up-") as d:
        for mode in args.modes.split(","):
            load = (
                subprocess.Popen([sys.executable, "-c", "while True: pass"]) if args.load else None
            )
            try:
                load_before = os.getloadavg()[0]
                result = run_mode(mode, args, Path(d))
                fixed = mode == "fixed"
                switches = {} if fixed else update_switches(args.adaptive_arg)
                cost = calibrate(args.env, args.depth, "eager" if fixed else "onnx", switches)
            finally:
                if load is not None:
                    load.kill()
                    load.wait()
            acc = account(result, cost)
            acc |= {"cost_alone_s": cost, "load_average_1min": [load_before, os.getloadavg()[0]]}
            out["runs"][mode] = acc
            print(mode, json.dumps({k: acc[k] for k in ("useful_fraction", "resends_per_put",
                  "duplicates_per_chunk", "transitions_dropped_share")}), flush=True)  # fmt: skip
    out |= {"env": args.env, "depth": args.depth, "actors": args.actors, "envs": args.envs}
    out["adaptive_args"] = args.adaptive_arg
    out["minutes"] = args.minutes
    out["load"] = args.load
    args.out.write_text(json.dumps(out, indent=1))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
