"""The 4.0e9 held-out round's guided + shielded flights of dqn-memory (docs/RESULTS.md; the bare
ones flew with oda eval). Needs `oda depthsvc --run evalh4 --listen tcp/127.0.0.1:7493`."""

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

torch.set_num_threads(1)
policy = ShieldedPolicy(GuidedPolicy(load_qnet_policy("docs/policies/dqn-memory.safetensors")))
cfg = EvalConfig(
    scenes=("random", "crowded", "horizontal"),
    flights=100,
    seed_base=4_000_000_000,
    depth="svc",
    keep_paths=0,
)
out = {}
with open_session(ZenohOptions(connect=("tcp/127.0.0.1:7493",), connect_timeout_s=10)) as s:
    source = ServiceDepth(s, "evalh4", "eval-guided")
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
Path("runs/eval-heldout-4e9-memory/guided.json").write_text(json.dumps(out, indent=1))
