"""Benchmark of vectorised actors (issue 18 part 3): `--envs 1` beside `--envs 4`.

    .venv/bin/python bench/bench_vec.py            # 4 block pairs of 400 env steps (gt), 2 of 160 (svc)
    .venv/bin/python bench/bench_vec.py --quick    # 2 pairs of 200 (gt), 1 of 80 (svc)

The real `Actor` loop on oda/UavNav-v0 acting with the thesis Q-network (ε = 0.1: the
learner step the stand-in weights carry), in one process, one torch thread. Blocks of
envs 1 and envs 4 alternate (who goes first alternates too) so both see the same machine
load; each block counts M env steps over all its envs. No learner subscribes: chunks are
built, encoded and kept in the bounded backlog (the same cost for both).

1. `--depth gt`: env steps/s (wall) and process CPU-seconds per env step. The machine is
   shared, so the CPU figure is the one to compare; the wall ratio is the median of
   adjacent block pairs.
2. `--depth svc`: the same with the depth service (the shipped model, one torch thread)
   in this process, and the service's mean batch in each block (its replies / batches).

Writes docs/bench_vec.json and prints a table.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

RUN = "bench-vec"


def thesis_weights() -> bytes:
    import torch

    from common import wire
    from common.net_config import uav_net_config
    from common.qnet import build_qnet
    from common.weights import net_to_bytes

    torch.manual_seed(0)
    cfg = uav_net_config()
    return wire.encode(
        wire.Weights(1, "dqn", cfg.to_json(), 1_000_000, net_to_bytes(build_qnet(cfg)))
    )


def run_block(session, envs: int, depth: str, steps: int, seed: int, service=None) -> dict:
    from actors.actor import Actor, ActorConfig

    cfg = ActorConfig(
        run=RUN, name=f"{depth}{envs}-{seed}", depth=depth, envs=envs, seed=seed,
        max_env_steps=steps, drain_s=0.0,
    )  # fmt: skip
    actor = Actor(cfg, session)
    before = service.metrics() if service else {}
    t0, c0 = time.perf_counter(), time.process_time()
    result = actor.run()
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    done = result["charts/env_steps"]
    row = {
        "envs": envs,
        "env_steps": done,
        "wall_s": round(wall, 3),
        "cpu_s": round(cpu, 3),
        "env_steps_per_s": round(done / wall, 2),
        "cpu_ms_per_env_step": round(1000 * cpu / done, 3),
        "policy_version": result.get("policy_version"),
    }
    if service:
        after = service.metrics()
        replies = after["depthsvc/replies"] - before["depthsvc/replies"]
        batches = after["depthsvc/batches"] - before["depthsvc/batches"]
        row["svc_batch_mean"] = round(replies / max(batches, 1), 3)
        row["depth_rtt_ms_p50"] = result.get("depth/rtt_ms_p50")
    return row


def side_by_side(session, depth: str, pairs: int, steps: int, service=None) -> dict:
    rows = []
    for b in range(pairs):
        order = (1, 4) if b % 2 == 0 else (4, 1)
        rows += [run_block(session, n, depth, steps, 100 + 10 * b + n, service) for n in order]
    by = {n: [r for r in rows if r["envs"] == n] for n in (1, 4)}

    def med(n: int, key: str) -> float:
        return statistics.median(r[key] for r in by[n])

    wall_ratios = [
        r4["env_steps_per_s"] / r1["env_steps_per_s"] for r1, r4 in zip(by[1], by[4], strict=True)
    ]
    summary = {
        f"envs{n}": {
            "env_steps_per_s_median": med(n, "env_steps_per_s"),
            "cpu_ms_per_env_step_median": med(n, "cpu_ms_per_env_step"),
            **({"svc_batch_mean_median": med(n, "svc_batch_mean")} if service else {}),
        }
        for n in (1, 4)
    }
    summary["wall_ratio_4_over_1_median_of_pairs"] = round(statistics.median(wall_ratios), 4)
    summary["cpu_per_step_ratio_4_over_1"] = round(
        med(4, "cpu_ms_per_env_step") / med(1, "cpu_ms_per_env_step"), 4
    )
    return {"summary": summary, "blocks": rows}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--out", type=Path, default=Path("docs/bench_vec.json"))
    args = ap.parse_args()
    import torch

    from common import keys
    from common.zenoh_setup import ZenohOptions, free_port, loopback, open_session
    from depthsvc.batcher import BatcherConfig
    from depthsvc.predictor import DepthPredictor
    from depthsvc.service import DepthService, ServiceConfig

    torch.set_num_threads(1)
    gt_pairs, gt_steps, svc_pairs, svc_steps = (2, 200, 1, 80) if args.quick else (4, 400, 2, 160)
    load_start = os.getloadavg()[0]
    weights = thesis_weights()
    opts = ZenohOptions(listen=(loopback(free_port()),))
    with open_session(opts) as s:
        q = s.declare_queryable(keys.weights(RUN), lambda q: q.reply(keys.weights(RUN), weights))
        run_block(s, 1, "gt", 30, 1)  # warm-up: imports, the first forward
        gt = side_by_side(s, "gt", gt_pairs, gt_steps)
        svc_config = ServiceConfig(run=RUN, replica="bench", batching=BatcherConfig())
        with DepthService(s, DepthPredictor.load(torch_threads=1), svc_config) as service:
            run_block(s, 4, "svc", 20, 2, service)  # warm-up
            svc = side_by_side(s, "svc", svc_pairs, svc_steps, service)
        q.undeclare()
    result = {
        "command": "python bench/bench_vec.py" + (" --quick" if args.quick else ""),
        "machine": {"cpus": os.cpu_count(), "python": platform.python_version()},
        "load_1m_start": load_start,
        "load_1m_end": os.getloadavg()[0],
        "gt": gt,
        "svc": svc,
    }
    args.out.write_text(json.dumps(result, indent=2) + "\n")
    print(f"{'depth':6} {'envs':>4} {'steps/s':>9} {'CPU ms/step':>12} {'svc batch':>10}")
    for name, part in (("gt", gt), ("svc", svc)):
        for n in (1, 4):
            row = part["summary"][f"envs{n}"]
            batch = row.get("svc_batch_mean_median", "")
            print(
                f"{name:6} {n:>4} {row['env_steps_per_s_median']:>9.1f} "
                f"{row['cpu_ms_per_env_step_median']:>12.2f} {batch!s:>10}"
            )
    print(f"load average {load_start:.1f} → {result['load_1m_end']:.1f}; wrote {args.out}")


if __name__ == "__main__":
    main()
