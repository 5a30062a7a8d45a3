"""The ε-greedy exploration schedule, shared by the learner (which owns the global step)
and the actors (which act with it)."""

from __future__ import annotations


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
