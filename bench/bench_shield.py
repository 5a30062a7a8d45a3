"""Decision cost of the depth shield (actors/avoid/shield.py) beside the bare policy.

Observations are recorded once from real flights of the env (simulator depth, scene-
random, the shipped Dueling DQN weights), then the same observations are decided by the
bare Q-network, by the shielded one and by one shielded without side memory (points out
of view from frames 4–6 back), interleaved block by block so that load on this noisy
machine falls on all alike; the figures to read are the ratios.

    .venv/bin/python bench/bench_shield.py       # writes docs/bench_shield.json
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def record(n: int) -> list[dict]:
    """n observations from flights of the APF baseline (it survives long enough)."""
    from actors.eval.flights import EvalConfig, eval_seeds, make_eval_env
    from actors.sim.baselines import ApfPolicy

    env = make_eval_env("random", EvalConfig(max_steps=200))
    policy, out = ApfPolicy(), []
    try:
        for seed in eval_seeds(1000):
            obs, _ = env.reset(seed=seed)
            policy.reset(seed)
            done = False
            while not done and len(out) < n:
                out.append(obs)
                obs, _, term, trunc, _ = env.step(policy.act(obs))
                done = term or trunc
            if len(out) >= n:
                return out
    finally:
        env.close()
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--decisions", type=int, default=400, help="recorded observations")
    ap.add_argument("--block", type=int, default=20, help="decisions per timed block")
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "bench_shield.json")
    args = ap.parse_args()

    import torch

    from actors.avoid.shield import ShieldConfig, ShieldedPolicy
    from actors.policies import load_qnet_policy

    torch.set_num_threads(1)
    observations = record(args.decisions)
    bare = load_qnet_policy(ROOT / "docs" / "policies" / "dueling-gt.safetensors")
    shielded = ShieldedPolicy(bare)
    no_side = ShieldedPolicy(bare, ShieldConfig(side_memory_frames=0))
    arms = {"bare": bare, "shielded": shielded, "no_side_memory": no_side}
    shielded.reset(0)
    no_side.reset(0)
    times: dict[str, list[float]] = {name: [] for name in arms}
    for start in range(0, len(observations), args.block):
        block = observations[start : start + args.block]
        for name, policy in arms.items():
            t0 = time.process_time()
            for obs in block:
                policy.act(obs)
            times[name].append((time.process_time() - t0) / len(block))
    bare_ms = 1000 * float(np.median(times["bare"]))
    shield_ms = 1000 * float(np.median(times["shielded"]))
    no_side_ms = 1000 * float(np.median(times["no_side_memory"]))
    doc = {
        "command": "python bench/bench_shield.py",
        "machine": f"{os.cpu_count()} vCPU, torch threads 1, CPU",
        "load_avg_1m": os.getloadavg()[0],
        "decisions": len(observations),
        "bare_ms_per_decision": bare_ms,
        "shielded_ms_per_decision": shield_ms,
        "shield_overhead_ms": shield_ms - bare_ms,
        "ratio": shield_ms / bare_ms,
        "no_side_memory_ms_per_decision": no_side_ms,
        "side_memory_ratio": shield_ms / no_side_ms,
        "note": "CPU time per decision, median over blocks; the shield adds its look-ahead "
        "over 125 action sequences to one Q-network forward pass",
    }
    args.out.write_text(json.dumps(doc, indent=2) + "\n")
    print(json.dumps(doc, indent=2))


if __name__ == "__main__":
    main()
