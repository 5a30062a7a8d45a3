"""Decision cost of the map guide (actors/avoid/guide.py) beside the shield alone.

The guide keeps state a recorded observation cannot replay (its map, its route, the pose
it integrates from the actions it issued), so this flies: the same validation seeds of
scene-horizontal (simulator depth, the shipped Dueling DQN weights), each flight once
inside the shield and once inside the shield with the guide, alternating flight by flight
so that load on this noisy machine falls on both alike. Timed is the CPU time of each
decision (`act`), the simulator's step apart. The figures to read are the ratio of the
means, and the guide's worst decisions (a full A* over the map).

    .venv/bin/python bench/bench_guide.py       # writes docs/bench_guide.json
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


def timed_flight(env, policy, seed: int) -> tuple[list[float], str]:
    """Per-decision CPU seconds of one flight, and how it ended."""
    policy.reset(seed)
    obs, _ = env.reset(seed=seed)
    times, done, info = [], False, {}
    while not done:
        t0 = time.process_time()
        action = policy.act(obs)
        times.append(time.process_time() - t0)
        obs, _, term, trunc, info = env.step(action)
        done = term or trunc
    return times, info.get("event") or "timeout"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--flights", type=int, default=10, help="validation seeds flown")
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "bench_guide.json")
    args = ap.parse_args()

    import torch

    from actors.avoid.guide import GuidedPolicy
    from actors.avoid.shield import ShieldedPolicy
    from actors.eval.flights import EvalConfig, eval_seeds, make_eval_env
    from actors.policies import load_qnet_policy

    torch.set_num_threads(1)
    net = load_qnet_policy(ROOT / "docs" / "policies" / "dueling-gt.safetensors")
    variants = {"shielded": ShieldedPolicy(net), "guided": ShieldedPolicy(GuidedPolicy(net))}
    env = make_eval_env("horizontal", EvalConfig(max_steps=200))
    times: dict[str, list[float]] = {name: [] for name in variants}
    events: dict[str, list[str]] = {name: [] for name in variants}
    try:
        for seed in eval_seeds(args.flights):
            for name, policy in variants.items():
                t, event = timed_flight(env, policy, seed)
                times[name] += t
                events[name].append(event)
    finally:
        env.close()
    ms = {name: 1000 * np.asarray(t) for name, t in times.items()}
    doc = {
        "command": "python bench/bench_guide.py",
        "machine": f"{os.cpu_count()} vCPU, torch threads 1, CPU",
        "load_avg_1m": os.getloadavg()[0],
        "scene": "horizontal",
        "flights": args.flights,
        **{
            f"{name}_ms": {
                "decisions": len(v),
                "mean": round(float(v.mean()), 3),
                "median": round(float(np.median(v)), 3),
                "p99": round(float(np.percentile(v, 99)), 3),
                "max": round(float(v.max()), 3),
                "goals": events[name].count("goal"),
            }
            for name, v in ms.items()
        },
        "guided_over_shielded_mean": round(float(ms["guided"].mean() / ms["shielded"].mean()), 2),
    }
    args.out.write_text(json.dumps(doc, indent=2) + "\n")
    print(json.dumps(doc, indent=2))


if __name__ == "__main__":
    main()
