"""`oda up --preset NAME`: an env other than oda/UavNav-v0 with the settings that suit it.

A preset names the env, its depth source (gt: the observation itself) and the learner's,
actors' and ε schedule's settings; flags given explicitly on the command line win
(`oda up --preset cartpole --actors 4`). docs/LEARNER.md "Presets" says where each value
comes from; bench/bench_cartpole.py measures the result.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Preset:
    env: str
    actors: int = 2
    minutes: float = 8.0
    eps_decay_steps: int = 10_000
    learner_args: tuple[str, ...] = ()
    actor_args: tuple[str, ...] = ()


PRESETS: dict[str, Preset] = {
    # CleanRL's dqn.py CartPole-v1 settings (lr 2.5e-4, batch 128, a buffer of 10,000,
    # one update per 10 env steps = 12.8 samples per insert, the target synced every 500
    # env steps = 50 updates, ε down to 0.05), with a shorter warm-up and ε schedule
    # (1,000 transitions, 20,000 steps instead of 10,000 and 250,000) for minutes, not
    # hours, of training on a small CPU
    "cartpole": Preset(
        env="CartPole-v1",
        actors=2,
        minutes=8.0,
        eps_decay_steps=20_000,
        learner_args=(
            "--lr=2.5e-4",
            "--batch-size=128",
            "--capacity=10000",
            "--replay-ratio=12.8",
            "--target-sync=50",
            "--min-fill=1000",
        ),
        actor_args=("--eps-end=0.05",),
    ),
}
