"""Fly a shipped policy with oda as a library: load it, fly validation flights, read the row.

`actors.eval.targets.resolve_target` turns what `oda eval` takes on its command line (a
run folder, a .safetensors file, `random`, `apf`) into a policy; `evaluate_cell` flies one
policy on one scene on the validation seeds (flight i: reset(seed=10⁹ + i)) and returns
every flight and the summary row of tables 4.4–4.6. The depth is the simulator's here
(`oda eval --depth svc` flies the depth service's instead).

    .venv/bin/python examples/fly_policy.py --policy docs/policies/dqn-fast.safetensors \\
        --scene crowded --flights 20
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # run from a checkout


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--policy", default=str(ROOT / "docs/policies/dqn-fast.safetensors"),
                    help="A weights file, a run folder, random or apf.")  # fmt: skip
    ap.add_argument("--scene", default="crowded", help="random, crowded, horizontal, dynamic.")
    ap.add_argument("--flights", type=int, default=3, help="Validation flights per policy.")
    ap.add_argument("--max-steps", type=int, default=200, help="Step limit of a flight.")
    args = ap.parse_args()

    import torch

    from actors.eval.flights import EvalConfig, evaluate_cell, make_eval_env
    from actors.eval.targets import resolve_target

    torch.set_num_threads(1)
    cfg = EvalConfig(scenes=(args.scene,), flights=args.flights, max_steps=args.max_steps)
    for target in (args.policy, "apf"):  # the policy, then the reactive baseline beside it
        cell = evaluate_cell(make_eval_env, resolve_target(target), args.scene, cfg)
        s = cell.summary
        ends = ", ".join(f"{f.seed}: {f.event} after {f.steps}" for f in cell.flights)
        print(f"{s.policy} on scene-{s.scene}: success {s.success_pct:.0f}% of {s.flights}, "
              f"{s.decision_hz:.0f} decisions/s ({ends})")  # fmt: skip


if __name__ == "__main__":
    main()
