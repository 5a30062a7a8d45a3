"""Decisions per CPU-second of the whole stack, bare and shielded beside it, by stage.

RGB in → depth → policy → guide → shield → action, beside the bare policy and the shield
alone, with each stage's share.

The guide and the shield keep state a recorded observation cannot replay (the map, the
route, the pose integrated from the actions issued, the shield's memory), so this flies:
the same validation seeds of one scene (scene-horizontal by default), each flight once
bare, once inside the shield and once inside the shield with the guide, alternating
flight by flight so that load on this noisy machine falls on all alike. The env renders
RGB; depth comes from the shipped depth model in this process (`--backend`, ONNX Runtime
by default, the depth service's fastest forward, one thread) or, with `--depth gt`, from
the simulator. Every stage is timed on the process's CPU clock (what one core gives):

- depth: the forward pass, quantisation and the frame stack;
- policy: the Q-network's `act` and the `q_values` the shield asks for;
- guide: `GuidedPolicy`'s own work (map, costs, A*, virtual goal, fence points);
- shield: `ShieldedPolicy`'s own work (surface points, memory, the look-ahead);
- sim: the env's step (physics, collision check, rendering), which a real UAV does not
  wait for.

Decision Hz = decisions ÷ (depth + policy + guide + shield); the goal is ≥ 100.
`--actions PATH` writes every flight's action sequence; `--check PATH` compares them with
a file written before (the equivalence check of an optimisation: exit status 1 and the
first difference when any action differs).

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

STAGES = ("depth", "policy", "guide", "shield", "sim")
DECISION_STAGES = STAGES[:-1]


class Timed:
    """A policy whose `act`, `q_values` and `fence_points` calls add their CPU time to
    `spent`; everything else is the wrapped policy's own."""

    def __init__(self, inner) -> None:
        self.inner = inner
        self.spent = 0.0

    def __getattr__(self, name: str):
        value = getattr(self.inner, name)
        if name != "fence_points":
            return value

        def timed(*args, **kwargs):
            t0 = time.process_time()
            try:
                return value(*args, **kwargs)
            finally:
                self.spent += time.process_time() - t0

        return timed

    def reset(self, seed: int) -> None:
        self.inner.reset(seed)

    def act(self, obs) -> int:
        t0 = time.process_time()
        try:
            return self.inner.act(obs)
        finally:
            self.spent += time.process_time() - t0

    def q_values(self, batch):
        t0 = time.process_time()
        try:
            return self.inner.q_values(batch)
        finally:
            self.spent += time.process_time() - t0


class Stack:
    """One variant of the stack: the timed layers from the outside in."""

    def __init__(self, net, layers: str) -> None:
        from actors.avoid.guide import GuidedPolicy
        from actors.avoid.shield import ShieldedPolicy

        self.net = Timed(net)
        self.guide = Timed(GuidedPolicy(self.net)) if "guide" in layers else None
        inner = self.guide or self.net
        self.shield = Timed(ShieldedPolicy(inner)) if "shield" in layers else None
        self.outer = self.shield or self.guide or self.net

    def spent(self) -> dict[str, float]:
        """CPU seconds of each layer's own work so far."""
        net = self.net.spent
        guide = self.guide.spent - net if self.guide else 0.0
        inner = self.guide.spent if self.guide else net
        shield = self.shield.spent - inner if self.shield else 0.0
        return {"policy": net, "guide": guide, "shield": shield}


class LearnedDepth:
    """The shipped depth model in this process: RGB → uint8 inverse depth (what the depth
    service sends back)."""

    name, obs_mode = "learned", "rgb"

    def __init__(self, backend: str) -> None:
        from depthsvc.predictor import DepthPredictor

        self.predictor = DepthPredictor.load(backend=backend)

    def frame(self, obs, info):
        from common.depth_codec import quantize

        depth = self.predictor.predict(np.asarray(obs["rgb"], dtype=np.uint8)[None])[0]
        return quantize(depth), np.asarray(obs["goal"], dtype=np.float32)


def timed_flight(env, stack: Stack, depth, seed: int) -> tuple[dict, list[int], str]:
    """One flight: per-stage CPU seconds (and the decision count), the actions, how it ended."""
    clock = time.process_time
    stack.outer.reset(seed)
    before = stack.spent()
    sim = depth_s = 0.0
    t0 = clock()
    raw, info = env.reset(seed=seed)
    t1 = clock()
    obs = depth.reset(raw, info)
    depth_s += clock() - t1
    actions, done = [], False
    while not done:
        action = stack.outer.act(obs)
        actions.append(int(action))
        t0 = clock()
        raw, _, term, trunc, info = env.step(action)
        t1 = clock()
        sim += t1 - t0
        done = term or trunc
        if not done:
            obs = depth.step(raw, info)
            depth_s += clock() - t1
    after = stack.spent()
    spent = {k: after[k] - before[k] for k in after}
    return (
        {"depth": depth_s, **spent, "sim": sim, "decisions": len(actions)},
        actions,
        info.get("event") or "timeout",
    )


def first_difference(recorded: dict, flown: dict) -> str | None:
    """Where the flights flown first differ from a record of {variant: {seed: actions}}
    (None: identical; the record may hold more seeds than were flown)."""
    for variant, flights in flown.items():
        for seed, y in flights.items():
            x = recorded.get(variant, {}).get(seed)
            if x is None:
                return f"{variant} seed {seed}: not in the record"
            if x != y:
                pairs = zip(x, y, strict=False)  # a flight may end earlier
                n = next((i for i, (p, q) in enumerate(pairs) if p != q), min(len(x), len(y)))
                return f"{variant} seed {seed}: step {n} differs ({len(x)} vs {len(y)} actions)"
    return None


def stage_row(total: dict[str, float], decisions: int, goals: int) -> dict:
    decide = sum(total[s] for s in DECISION_STAGES)
    everything = decide + total["sim"]
    return {
        "decisions": decisions,
        "goals": goals,
        "ms_per_decision": {s: round(1000 * total[s] / decisions, 3) for s in STAGES},
        "share_of_decision": {s: round(total[s] / decide, 3) for s in DECISION_STAGES},
        "share_with_sim": {s: round(total[s] / everything, 3) for s in STAGES},
        "decision_hz": round(decisions / decide, 1),
        "loop_hz_cpu": round(decisions / everything, 1),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--flights", type=int, default=10, help="validation seeds flown")
    ap.add_argument(
        "--scene", default="horizontal", help="validation scene flown (random, crowded, horizontal)"
    )
    ap.add_argument("--max-steps", type=int, default=200, help="step limit of a flight")
    ap.add_argument(
        "--depth",
        choices=("learned", "gt"),
        default="learned",
        help="learned: the shipped depth model from RGB, in this process; gt: the simulator's",
    )
    ap.add_argument(
        "--backend",
        default="onnx",
        help="the depth forward: eager, folded, compile, onnx (the service's default and the "
        "fastest here), onnx-int8 (depthsvc/inference.py)",
    )
    ap.add_argument(
        "--weights",
        type=Path,
        default=None,
        help="Q-network (default: docs/policies/dueling-svc3 for learned depth, dueling-gt for gt)",
    )
    ap.add_argument(
        "--variants",
        default="bare,shielded,guided",
        help="comma-separated: bare, shielded (shield), guided (guide + shield)",
    )
    ap.add_argument("--actions", type=Path, help="write every flight's actions here (JSON)")
    ap.add_argument("--check", type=Path, help="compare the actions with this file (JSON)")
    ap.add_argument(
        "--out",
        type=Path,
        default=ROOT / "docs" / "bench_guide.json",
        help="the figures (JSON)",
    )
    args = ap.parse_args()

    import torch

    from actors.depth_source import GroundTruthDepth
    from actors.eval.depth import StackedDepth
    from actors.eval.flights import EvalConfig, eval_seeds, make_eval_env
    from actors.policies import load_qnet_policy
    from depthsvc import BACKENDS

    if args.backend not in BACKENDS:
        ap.error(f"--backend must be one of {', '.join(BACKENDS)}, got {args.backend!r}")
    layers = {"bare": "", "shielded": "shield", "guided": "guide+shield"}
    names = args.variants.split(",")
    unknown = [n for n in names if n not in layers]
    if unknown:
        ap.error(f"--variants: unknown {unknown}; choose from {', '.join(layers)}")
    torch.set_num_threads(1)
    weights = args.weights or ROOT / "docs" / "policies" / (
        "dueling-svc3.safetensors" if args.depth == "learned" else "dueling-gt.safetensors"
    )
    net = load_qnet_policy(weights)
    stacks = {name: Stack(net, layers[name]) for name in names}
    source = LearnedDepth(args.backend) if args.depth == "learned" else GroundTruthDepth()
    depth = StackedDepth(source)
    env = make_eval_env(args.scene, EvalConfig(max_steps=args.max_steps, depth="svc"))  # RGB
    totals = {name: dict.fromkeys(STAGES, 0.0) for name in names}
    decisions = dict.fromkeys(names, 0)
    goals = dict.fromkeys(names, 0)
    flown: dict[str, dict[str, list[int]]] = {name: {} for name in names}
    try:
        for seed in eval_seeds(args.flights):
            for name, stack in stacks.items():
                spent, actions, event = timed_flight(env, stack, depth, seed)
                for s in STAGES:
                    totals[name][s] += spent[s]
                decisions[name] += spent["decisions"]
                goals[name] += event == "goal"
                flown[name][str(seed)] = actions
    finally:
        env.close()
    doc = {
        "command": "python bench/bench_guide.py " + " ".join(sys.argv[1:]),
        "machine": f"{os.cpu_count()} vCPU (shared), torch threads 1, CPU time per stage",
        "load_avg_1m": round(os.getloadavg()[0], 2),
        "scene": args.scene,
        "flights": args.flights,
        "depth": args.depth if args.depth == "gt" else f"learned ({args.backend})",
        "weights": str(weights.relative_to(ROOT) if weights.is_relative_to(ROOT) else weights),
        **{name: stage_row(totals[name], decisions[name], goals[name]) for name in names},
    }
    args.out.write_text(json.dumps(doc, indent=2) + "\n")
    print(json.dumps(doc, indent=2))
    if args.actions:
        args.actions.write_text(json.dumps(flown) + "\n")
    if args.check:
        diff = first_difference(json.loads(args.check.read_text()), flown)
        print(f"actions against {args.check}: " + (diff or "identical"))
        if diff:
            sys.exit(1)


if __name__ == "__main__":
    main()
