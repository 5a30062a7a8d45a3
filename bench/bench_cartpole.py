"""oda's learner on CartPole-v1: greedy return against wall-clock and env steps, by actors.

For each actor count (`--actors 1,2,4`) this runs `oda up --preset cartpole` for
`--minutes` (the real CLI, real processes on loopback), fetches the learner's latest
weights over Zenoh every `--every-s` seconds (the weights queryable: version, the env
steps inserted so far, the net), and after the run flies every snapshot greedily for
`--episodes` episodes on fixed seeds (episode i: reset(seed=10⁹ + i)), so the evaluation
takes no CPU from training. The final checkpoint and best.safetensors are flown for
`--final-episodes`. CleanRL's DQN reaches 488.69 ± 16.11 on CartPole-v1 (its benchmark,
500,000 env steps) — the line every DQN library reports.

    .venv/bin/python bench/bench_cartpole.py --actors 2 --minutes 4   # → docs/bench_cartpole.json

Each actor count is merged into the JSON under its own key, so the counts can be run one
call at a time (keep each call within a few minutes on a shared machine).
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

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from actors.eval.gym_eval import GreedyQNet, fly_episodes, load_greedy  # noqa: E402
from actors.eval.targets import find_run_weights  # noqa: E402
from common import keys, wire  # noqa: E402
from common.zenoh_setup import ZenohOptions, free_port, loopback, open_session  # noqa: E402

ENV = "CartPole-v1"
SEED_BASE = 1_000_000_000
CLEANRL = {"mean": 488.69, "sd": 16.11, "env_steps": 500_000}


def snapshots(
    run: str, endpoint: str, proc: subprocess.Popen, every_s: float, t0: float
) -> list[dict]:
    """The latest weights every `every_s` while `oda up` runs: wall s since `t0` (the
    start of `oda up`), env steps inserted, version and the message itself."""
    found: list[dict] = []
    with open_session(ZenohOptions(connect=(endpoint,), connect_timeout_s=120)) as s:
        next_at = t0
        while proc.poll() is None:
            if time.monotonic() < next_at:
                time.sleep(0.2)
                continue
            next_at += every_s
            for reply in s.get(keys.weights(run), timeout=3.0):
                if reply.ok is None:
                    continue
                try:
                    msg = wire.decode(reply.ok.payload.to_bytes(), wire.Weights)
                except wire.WireError:
                    continue
                if not found or msg.version != found[-1]["version"]:
                    found.append({"wall_s": time.monotonic() - t0, "env_steps": msg.step,
                                  "version": msg.version, "msg": msg})  # fmt: skip
    return found


def greedy_of(msg: wire.Weights) -> GreedyQNet:
    from common.net_config import NetConfig
    from common.qnet import build_qnet
    from common.weights import load_net_bytes

    cfg = NetConfig.from_json(msg.net)
    net = build_qnet(cfg)
    load_net_bytes(net, msg.data)
    return GreedyQNet(net, cfg.stack, f"v{msg.version}")


def run_count(actors: int, args, tmp: Path) -> dict:
    run, port = f"cartpole-{actors}a", free_port()
    cmd = [sys.executable, "-m", "common.app.cli", "up", "--preset", "cartpole", "--run", run]
    cmd += ["--actors", str(actors), "--minutes", str(args.minutes), "--port", str(port)]
    cmd += ["--runs-dir", str(tmp), *args.up_arg]
    log = (tmp / f"{run}.log").open("wb")
    env = os.environ | {"OMP_NUM_THREADS": "1"}
    t0 = time.monotonic()
    proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, cwd=ROOT, env=env)
    try:
        snaps = snapshots(run, loopback(port), proc, args.every_s, t0)
    finally:
        proc.wait(timeout=300)
    curve = []
    for snap in snaps:
        r = fly_episodes(greedy_of(snap["msg"]), ENV, args.episodes, SEED_BASE)
        curve.append({k: snap[k] for k in ("wall_s", "env_steps", "version")}
                     | {"mean": r.mean, "sd": r.sd})  # fmt: skip
        print(f"{actors} actors  {snap['wall_s']:6.0f} s  {snap['env_steps']:>8} steps  "
              f"greedy {r.mean:6.1f} ± {r.sd:5.1f}", flush=True)  # fmt: skip
    finals = {}
    for label, path in (("last", find_run_weights(tmp / run)), ("best", tmp / run / "best.safetensors")):  # fmt: skip
        if path.is_file():
            r = fly_episodes(load_greedy(path), ENV, args.final_episodes, SEED_BASE)
            finals[label] = {"mean": r.mean, "sd": r.sd, "episodes": r.episodes}
    first_475 = next((c for c in curve if c["mean"] >= 475), None)
    return {
        "curve": curve,
        "final": finals,
        "first_mean_at_least_475": first_475,
        "exit_code": proc.returncode,
        "episodes_logged": sum(1 for _ in (tmp / run / "episodes.jsonl").open())
        if (tmp / run / "episodes.jsonl").exists() else 0,
    }  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--actors", default="1,2,4", help="Actor counts, comma-separated.")
    ap.add_argument("--minutes", type=float, default=4.0, help="Training minutes per count.")
    ap.add_argument("--every-s", type=float, default=15.0, help="Seconds between snapshots.")
    ap.add_argument("--episodes", type=int, default=10, help="Greedy episodes per snapshot.")
    ap.add_argument("--final-episodes", type=int, default=20, help="For last and best.")
    ap.add_argument("--up-arg", action="append", default=[],
                    help="One more `oda up` option (repeatable), e.g. --up-arg=--learner-arg=--lr=1e-3: "
                    "a variant of the preset.")  # fmt: skip
    ap.add_argument("--label", default="", help="Suffix of the JSON key (a variant's name).")
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "bench_cartpole.json")
    args = ap.parse_args()
    import torch

    torch.set_num_threads(1)
    doc = json.loads(args.out.read_text()) if args.out.exists() else {"runs": {}}
    doc |= {"env": ENV, "cleanrl_reference": CLEANRL, "seed_base": SEED_BASE}
    with tempfile.TemporaryDirectory(prefix="bench-cartpole-") as d:
        for n in (int(a) for a in args.actors.split(",")):
            res = run_count(n, args, Path(d))
            res["command"] = (
                f"python bench/bench_cartpole.py --actors {n} --minutes {args.minutes:g} "
                f"--every-s {args.every_s:g} --episodes {args.episodes}"
                + "".join(f" --up-arg={a}" for a in args.up_arg)
            )
            res["load_average_1min"] = os.getloadavg()[0]
            doc["runs"][f"{n}_actors{args.label}"] = res
            print(n, "actors:", json.dumps(res["final"]), flush=True)
    args.out.write_text(json.dumps(doc, indent=1))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
