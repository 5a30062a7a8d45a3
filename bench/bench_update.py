"""The learner's training cost: DQN updates per CPU-second on the thesis network.

    .venv/bin/python bench/bench_update.py [--updates 60] [--algo double-dueling]

One `DQNAgent.update` (forward of s and s', TD target, backward, Adam step) on a batch of
64 random 4×120×160 uint8 stacks, torch threads 1, CPU. With the default replay ratio
(8 samples per inserted transition) this bounds how many transitions per second one
learner core can keep up with: updates/s × 64 / 8. Writes docs/bench_update.json.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from common.qnet import uav_net_config  # noqa: E402
from learner.dqn import DQNAgent, DQNConfig  # noqa: E402
from learner.replay import Batch  # noqa: E402


def random_batch(n: int, rng: np.random.Generator) -> Batch:
    frames = lambda: rng.integers(0, 256, (n, 4, 120, 160), dtype=np.uint8)  # noqa: E731
    vecs = lambda: rng.standard_normal((n, 4)).astype(np.float32)  # noqa: E731
    return Batch(
        obs=frames(), obs_vec=vecs(), actions=rng.integers(0, 5, n), rewards=rng.standard_normal(n).astype(np.float32),
        next_obs=frames(), next_vec=vecs(), terminated=np.zeros(n, bool), truncated=np.zeros(n, bool),
    )  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--updates", type=int, default=60, help="Timed updates.")
    ap.add_argument("--algo", default="dqn", help="dqn | double | dueling | double-dueling.")
    ap.add_argument("--device", default="cpu", help="cpu, cuda or auto (a GPU learner host).")
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "bench_update.json")
    args = ap.parse_args()
    torch.set_num_threads(1)
    config = DQNConfig(algo=args.algo)
    agent = DQNAgent(config, uav_net_config(), device=args.device)
    batches = [random_batch(config.batch_size, np.random.default_rng(i)) for i in range(4)]
    for b in batches[:2]:  # warm-up: allocator, autograd graph
        agent.update(b)
    cpu0, wall0 = time.process_time(), time.perf_counter()
    for i in range(args.updates):
        agent.update(batches[i % len(batches)])
    cpu, wall = time.process_time() - cpu0, time.perf_counter() - wall0
    doc = {
        "what": "DQNAgent.update on the thesis network, batch of 64 4x120x160 stacks, 1 torch thread",
        "command": "python bench/bench_update.py " + " ".join(sys.argv[1:]),
        "algo": args.algo, "device": args.device, "batch_size": config.batch_size, "replay_ratio": config.replay_ratio,
        "updates": args.updates, "updates_per_s": args.updates / wall, "updates_per_cpu_s": args.updates / cpu,
        "ms_per_update_cpu": cpu / args.updates * 1e3,
        "transitions_per_cpu_s_at_replay_ratio": args.updates / cpu * config.batch_size / config.replay_ratio,
        "machine": {"platform": platform.platform(), "torch": torch.__version__},
    }  # fmt: skip
    args.out.write_text(json.dumps(doc, indent=2) + "\n")
    print(f"{doc['updates_per_cpu_s']:.1f} updates per CPU-s ({doc['ms_per_update_cpu']:.0f} ms each); "
          f"{doc['transitions_per_cpu_s_at_replay_ratio']:.0f} transitions/s at replay ratio {config.replay_ratio:g}")  # fmt: skip
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
