"""Train Stable-Baselines3's DQN on oda's Gymnasium env, then fly it through oda's evaluation.

oda/UavNav-v0 is a plain Gymnasium env (`import actors.sim` registers it): any library
that takes a Gymnasium env trains on it unchanged. Its observation is a dict — the last
four depth frames ("depth", 4×120×160 uint8) and the goal vector ("goal", [v, ω, d, θ]) —
so SB3 wants its MultiInputPolicy. The trained model is then flown on oda's validation
seeds by `actors.eval` (the same flights `oda eval` flies).

    .venv/bin/python examples/train_sb3.py --timesteps 20000 --flights 20

Needs the `bench` extra: `pip install -e .[bench]` (stable-baselines3). The defaults are a
smoke run of a few seconds, far too short to learn anything: docs/RESULTS.md has SB3's
figures at 0.5 CPU-hours.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run from a checkout


class Sb3Greedy:
    """An SB3 model as an oda evaluation policy: reset(seed), act(obs), q_values(batch)."""

    def __init__(self, model, name: str = "sb3") -> None:
        self.model, self.name = model, name

    def reset(self, seed: int) -> None:
        pass

    def act(self, obs) -> int:
        action, _ = self.model.predict(obs, deterministic=True)
        return int(action)

    def q_values(self, batch):
        return None  # the escape layer would rank by these; SB3's are not exposed here


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--timesteps", type=int, default=300, help="SB3 training steps.")
    ap.add_argument("--buffer", type=int, default=500, help="Replay transitions (77 KB each).")
    ap.add_argument("--flights", type=int, default=2, help="Validation flights afterwards.")
    ap.add_argument("--scene", default="random", help="Validation scene.")
    ap.add_argument("--max-steps", type=int, default=200, help="Step limit of a flight.")
    ap.add_argument("--save", type=Path, default=None, help="Save the SB3 model here (.zip).")
    args = ap.parse_args()

    import gymnasium as gym
    import torch

    try:
        from stable_baselines3 import DQN
    except ImportError:
        sys.exit("stable-baselines3 is not installed: pip install -e .[bench]")

    import actors.sim  # noqa: F401  (registers oda/UavNav-v0)
    from actors.eval.flights import EvalConfig, evaluate_cell, make_eval_env

    torch.set_num_threads(1)
    env = gym.make("oda/UavNav-v0", scene="train")
    model = DQN(
        "MultiInputPolicy", env, buffer_size=args.buffer, learning_starts=min(100, args.timesteps),
        batch_size=32, train_freq=4, target_update_interval=250, verbose=0, seed=0,
    )  # fmt: skip
    model.learn(total_timesteps=args.timesteps)
    print(f"trained SB3 DQN for {model.num_timesteps} env steps")
    if args.save:
        model.save(args.save)  # SB3's own zip format: load it with DQN.load, never from strangers

    cfg = EvalConfig(scenes=(args.scene,), flights=args.flights, max_steps=args.max_steps)
    s = evaluate_cell(make_eval_env, Sb3Greedy(model), args.scene, cfg).summary
    print(
        f"scene-{args.scene}, {s.flights} flights: success {s.success_pct:.0f}%, collision "
        f"{s.collision_pct:.0f}%, out of bounds {s.out_of_bounds_pct:.0f}%, timeout "
        f"{s.timeout_pct:.0f}%, mean return {s.mean_return:.1f}"
    )


if __name__ == "__main__":
    main()
