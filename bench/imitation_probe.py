"""How well can the thesis network imitate the planner? Behaviour cloning on recorded
demonstrations, then bare flights: the ceiling that DQfD's pre-training is measured against.

Clones the `--demos` files into the thesis network as `oda demos clone` does
(learner/clone.py: cross-entropy on the planner's action, or a DAgger file's planner
label; the last `--val-flights` flights held out for the action accuracy), then flies the
result bare, simulator depth, on the validation seeds 10⁹ + i (tuning seeds:
docs/RESULTS.md). One thread.

    .venv/bin/python bench/imitation_probe.py --demos runs/demos/planner-a.safetensors \\
        runs/demos/planner-b.safetensors --epochs 10 --flights 30 --out runs/probe/bc.json
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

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
    from learner.clone import CloneConfig, clone

    torch.set_num_threads(1)
    cfg = CloneConfig(epochs=args.epochs, lr=args.lr, algo=args.algo, val_flights=args.val_flights)
    t0 = time.process_time()
    result = clone(args.demos, cfg, lambda row: print(row, f"{time.process_time() - t0:.0f} CPU-s", flush=True))  # fmt: skip
    weights = args.out.with_suffix(".safetensors")
    result.save(weights, args.algo, [str(p) for p in args.demos])
    success = bare_success(
        load_qnet_policy(weights), tuple(args.scenes.split(",")), args.flights, VALIDATION_SEED_BASE
    )
    doc = {
        "command": "python bench/imitation_probe.py " + " ".join(sys.argv[1:]),
        "records": result.records,
        "transitions": result.transitions,
        "train_cpu_s": result.cpu_s,
        "epochs": result.epochs,
        "bare_success_validation_seeds": success,
        "weights": str(weights),
    }
    args.out.write_text(json.dumps(doc, indent=1))
    print(json.dumps(success))


if __name__ == "__main__":
    main()
