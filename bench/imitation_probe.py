"""How well can the thesis network imitate the planner? Behaviour cloning on recorded
demonstrations, then bare flights: the ceiling that DQfD's pre-training is measured against.

Trains the Q-network's outputs as logits of the planner's action (cross-entropy) on the
records of `--demos` files (`oda demos record`), holding out the flights of one file's
last `--val-flights` for the action accuracy, then flies the result bare, simulator
depth, on the validation seeds 10⁹ + i (tuning seeds: docs/RESULTS.md). One thread.
Files recorded with `--memory K` train a net with K map-memory sectors (all files alike).
DAgger files (`oda demos record --flown-by`) teach the planner's labels, not the flown actions.

    .venv/bin/python bench/imitation_probe.py --demos runs/demos/planner-a.safetensors \\
        runs/demos/planner-b.safetensors --epochs 10 --flights 30 --out runs/probe/bc.json
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

VALIDATION_SEED_BASE = 1_000_000_000


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--demos", type=Path, nargs="+", required=True)
    ap.add_argument("--epochs", type=int, default=10)
    ap.add_argument("--lr", type=float, default=3e-4)
    ap.add_argument("--algo", default="dqn", choices=("dqn", "dueling"))
    ap.add_argument("--val-flights", type=int, default=50, help="flights held out for accuracy")
    ap.add_argument("--flights", type=int, default=30, help="bare flights per scene")
    ap.add_argument("--scenes", default="random,crowded,horizontal")
    ap.add_argument("--out", type=Path, required=True, help="results JSON (+ .safetensors)")
    args = ap.parse_args()
    import torch

    from actors.eval.validate import bare_success
    from actors.policies import load_qnet_policy
    from common.demos import read_demos
    from common.net_config import uav_net_config, with_map_memory
    from common.qnet import build_qnet
    from common.weights import net_to_bytes

    torch.set_num_threads(1)
    files = [read_demos(p) for p in args.demos]
    memories = {int(d.meta.get("memory", 0)) for d in files}
    if len(memories) != 1:
        raise SystemExit(f"the files were recorded with different --memory: {sorted(memories)}")
    frames = np.concatenate([d.arrays["frames"] for d in files])  # [N, H, W] uint8
    vecs = np.concatenate([d.arrays["vecs"] for d in files])
    first = np.concatenate([d.arrays["first"] for d in files])
    # the label of each transition: the demonstrator's action, or a DAgger file's planner label
    actions = np.concatenate([d.arrays.get("expert", d.arrays["actions"]) for d in files])
    episode = np.cumsum(first) - 1  # the flight each record belongs to
    # state of transition i: the 4 records before it, within its flight (reset repeated)
    idx = np.flatnonzero(~first)
    starts = np.flatnonzero(first)[episode]
    stacks = np.stack([np.maximum(idx - k, starts[idx]) for k in (4, 3, 2, 1)], axis=1)
    val = episode[idx] >= episode.max() + 1 - args.val_flights
    train_i, val_i = np.flatnonzero(~val), np.flatnonzero(val)
    cfg = with_map_memory(uav_net_config(dueling=args.algo == "dueling"), memories.pop())
    net = build_qnet(cfg)
    opt = torch.optim.Adam(net.parameters(), lr=args.lr)
    rng = np.random.default_rng(0)

    def batch(rows):
        s = stacks[rows]
        return (torch.from_numpy(frames[s]), torch.from_numpy(vecs[s[:, -1]]),
                torch.from_numpy(actions[idx[rows]]))  # fmt: skip

    log, t0 = [], time.process_time()
    for epoch in range(args.epochs):
        net.train()
        losses = []
        order = rng.permutation(train_i)
        for k in range(0, len(order) - 63, 64):
            f, v, a = batch(np.sort(order[k : k + 64]))
            loss = torch.nn.functional.cross_entropy(net(f, v), a)
            opt.zero_grad()
            loss.backward()
            opt.step()
            losses.append(loss.item())
        net.eval()
        hits = 0
        with torch.no_grad():
            for k in range(0, len(val_i), 256):
                f, v, a = batch(val_i[k : k + 256])
                hits += int((net(f, v).argmax(1) == a).sum())
        log.append(
            {"epoch": epoch, "loss": float(np.mean(losses)), "val_accuracy": hits / len(val_i)}
        )
        print(log[-1], f"{time.process_time() - t0:.0f} CPU-s", flush=True)
    train_cpu_s = time.process_time() - t0
    weights = args.out.with_suffix(".safetensors")
    weights.parent.mkdir(parents=True, exist_ok=True)
    weights.write_bytes(net_to_bytes(net, {"net": json.dumps(cfg.to_json()), "algo": args.algo}))
    success = bare_success(
        load_qnet_policy(weights), tuple(args.scenes.split(",")), args.flights, VALIDATION_SEED_BASE
    )
    doc = {
        "command": "python bench/imitation_probe.py " + " ".join(sys.argv[1:]),
        "records": len(first),
        "transitions": len(idx),
        "train_cpu_s": train_cpu_s,
        "epochs": log,
        "bare_success_validation_seeds": success,
        "weights": str(weights),
    }
    args.out.write_text(json.dumps(doc, indent=1))
    print(json.dumps(success))


if __name__ == "__main__":
    main()
