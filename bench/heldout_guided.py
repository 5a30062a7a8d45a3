"""A held-out round's guided + shielded flights of one policy (docs/RESULTS.md; its bare flights
fly with `oda eval`, which would fly them again beside the guided ones). Needs a depth
service: `oda depthsvc --run RUN --listen ENDPOINT`.

    .venv/bin/python bench/heldout_guided.py --policy docs/policies/dueling-recipe.safetensors \\
        --seed-base 2700000000 --run evalh45 --connect tcp/127.0.0.1:7511 \\
        --out runs/eval-heldout-2e7-dueling/guided.json

(The 4.0·10⁹ round flew dqn-memory with --run evalh4 --connect tcp/127.0.0.1:7493.)
"""

import argparse
import json
from pathlib import Path

import torch

from actors.avoid.guide import GuidedPolicy
from actors.avoid.shield import ShieldedPolicy
from actors.eval.depth import StackedDepth
from actors.eval.flights import EvalConfig, evaluate_cell, make_eval_env
from actors.policies import load_qnet_policy
from actors.svc_depth import ServiceDepth
from common.zenoh_setup import ZenohOptions, open_session

ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
ap.add_argument("--policy", type=Path, required=True, help="a .safetensors Q-network")
ap.add_argument("--seed-base", type=int, required=True, help="the round's held-out base")
ap.add_argument("--flights", type=int, default=100, help="per scene")
ap.add_argument("--run", required=True, help="the depth service's run")
ap.add_argument("--connect", required=True, help="the depth service's endpoint")
ap.add_argument("--out", type=Path, required=True, help="where the JSON goes")
args = ap.parse_args()
torch.set_num_threads(1)
policy = ShieldedPolicy(GuidedPolicy(load_qnet_policy(args.policy)))
cfg = EvalConfig(
    scenes=("random", "crowded", "horizontal"),
    flights=args.flights,
    seed_base=args.seed_base,
    depth="svc",
    keep_paths=0,
)
out = {}
with open_session(ZenohOptions(connect=(args.connect,), connect_timeout_s=10)) as s:
    source = ServiceDepth(s, args.run, "eval-guided")
    for scene in cfg.scenes:
        hooks = StackedDepth(source)
        cell = evaluate_cell(make_eval_env, policy, scene, cfg, (hooks.reset, hooks.step))
        sm = cell.summary
        out[scene] = {
            k: getattr(sm, k)
            for k in ("success_pct", "collision_pct", "out_of_bounds_pct", "timeout_pct")
        }
        print(scene, out[scene], flush=True)
    source.close()
args.out.parent.mkdir(parents=True, exist_ok=True)
args.out.write_text(json.dumps(out, indent=1))
