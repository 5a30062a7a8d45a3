"""ε for ε-greedy exploration: the thesis's linear schedule, or Ape-X fixed per-actor ε.

- `linear`: thesis eq. 4.12 / table 4.3: ε decays linearly from 1.0 to 0.1 over 10,000
  training steps, here on the learner's global step (the `step` of the weights an actor
  acts with), so every actor explores alike whatever the number of actors.
- `apex`: Horgan et al. 2018 (Ape-X): actor i of N keeps ε_i = ε^(1 + α·i/(N−1)),
  ε = 0.4, α = 7, for the whole run (a spread from 0.4 down to 0.4⁸ ≈ 0.0007).
"""

from __future__ import annotations

from dataclasses import dataclass

MODES = ("linear", "apex")


def linear_epsilon(
    step: int, start: float = 1.0, end: float = 0.1, decay_steps: int = 10_000
) -> float:
    """ε falls linearly from `start` to `end` over `decay_steps` training steps, then stays
    at `end` (thesis eq. 4.12, table 4.3: 1.0 → 0.1 over 10,000 steps). Eq. 4.12 as written
    subtracts 1.0/timestep a step, which would reach 0.1 at step 9,000; the slope here
    is (start − end)/decay_steps so that 0.1 is reached at 10,000 as table 4.3 states."""
    if decay_steps <= 0:
        return end
    frac = min(max(step, 0) / decay_steps, 1.0)
    return start + (end - start) * frac


def apex_epsilon(index: int, count: int, base: float = 0.4, alpha: float = 7.0) -> float:
    """Ape-X: ε_i = base^(1 + alpha·i/(N−1)); a single actor gets `base`."""
    if count <= 1:
        return base
    return base ** (1.0 + alpha * index / (count - 1))


@dataclass(frozen=True)
class Exploration:
    """How an actor picks ε; `epsilon(step)` is called with the learner's global step."""

    mode: str = "linear"
    """linear (thesis eq. 4.12 on the learner's step) or apex (fixed per actor)."""
    start: float = 1.0
    end: float = 0.1
    decay_steps: int = 10_000
    index: int = 0
    """This actor's index among `count` (Ape-X)."""
    count: int = 1

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ValueError(f"bad epsilon mode {self.mode!r}: one of {', '.join(MODES)}")

    def epsilon(self, step: int) -> float:
        if self.mode == "apex":
            return apex_epsilon(self.index, self.count)
        return linear_epsilon(step, self.start, self.end, self.decay_steps)
