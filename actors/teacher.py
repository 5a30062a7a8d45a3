"""Teachers that fly at training time, and the depth shield in the training loop.

A teacher is a `Policy` (actors/policies.py) that a teacher actor (`oda actor --teacher`)
flies instead of its ε-greedy Q-network; every chunk it sends is a demonstration
(`ExpChunk.demo`), which the learner keeps apart and learns from with DQfD's margin loss
(docs/LEARNER.md "Teachers and the training shield"). Two teachers:

- `guide` — `ShieldedPolicy(GuidedPolicy(base))`, the layers that fly 90–100 % of the
  validation flights, over `base`: the actor's current Q-network (greedy), or APF
  (actors.sim.baselines) before weights arrive or with `--teacher-base apf`. It sees what
  the student sees: the depth stack and the goal vector.
- `planner` — **privileged**: it reads the simulator's true layout and pose
  (actors/sim/planner.py). It may fly training episodes only: it refuses an episode seed
  of the validation range (≥ EVAL_SEED_BASE), so no evaluation flight can fly it, and
  `oda eval` has no name for it. Its success is measured on the tuning seeds
  (1,500,000,000 + i) only, by `teacher_flight` with `measuring=True`.

`TrainingShield` is `oda actor --train-shield`: the student proposes an action, the depth
shield (actors/avoid/shield.py, from the depth stack alone) replaces an unsafe one with a
safe one, and the actor stores the executed transition with `veto_penalty` taken off its
reward (Krasowski et al. 2022: action replacement plus a penalty on each intervention).
The shield flies an episode with probability p(step) = max(0, 1 − step / anneal_steps) on
the learner's global step (the weights' `step`, as ε uses it), drawn once per episode: the
shield's memory of the frames must follow every action flown, so it is on or off for a
whole flight.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from actors.avoid.guide import GuidedPolicy
from actors.avoid.shield import ShieldConfig, ShieldedPolicy
from actors.eval.flights import EVAL_SEED_BASE  # validation seeds start here
from actors.policies import Obs, Policy, q_forward
from actors.sim.baselines import ApfPolicy
from actors.sim.planner import LayoutPlanner, PlannerConfig, env_obstacles
from actors.sim.spec import ENV_ID
from common import metric_names as M

TEACHERS = ("none", "guide", "planner")
TEACHER_BASES = ("qnet", "apf")
TUNING_SEED_BASE = 1_500_000_000  # the seeds the layers were tuned on (docs/EVALUATION.md)
HELD_OUT_SEED_BASE = 2_000_000_000  # held-out checks: never flown by a teacher


class PrivilegedError(RuntimeError):
    """A privileged teacher asked to fly where only the observation may be used."""


class LiveQNetPolicy:
    """Greedy in the actor's current local Q-network (`net_of()`), APF while it is None."""

    def __init__(self, net_of: Callable[[], Any], fallback: Policy | None = None) -> None:
        self.net_of = net_of
        self.fallback = fallback or ApfPolicy()
        self.name = "qnet"

    def reset(self, seed: int) -> None:
        self.fallback.reset(seed)

    def q_values(self, batch: list[Obs]) -> np.ndarray | None:
        net = self.net_of()
        if net is None:
            return self.fallback.q_values(batch)
        return q_forward(net, batch)

    def act(self, obs: Obs) -> int:
        if self.net_of() is None:
            self.name = self.fallback.name
            return self.fallback.act(obs)
        self.name = "qnet"
        return int(np.argmax(self.q_values([obs])[0]))


def guide_teacher(base: Policy) -> ShieldedPolicy:
    """The guide and shield over `base`: what evaluation flies with `--guide`."""
    teacher = ShieldedPolicy(GuidedPolicy(base))
    teacher.name = "guide"
    return teacher


class PlannerTeacher:
    """Privileged: the true layout's planner (actors/sim/planner.py) flies the env's own pose.

    `env` is the env the actor steps; the plan is made at the first decision of each
    episode (the layout object changes at every reset). `reset(seed)` refuses validation
    seeds (≥ EVAL_SEED_BASE); `measuring=True` admits the tuning seeds
    [TUNING_SEED_BASE, HELD_OUT_SEED_BASE), to measure the teacher itself."""

    name = "planner"
    privileged = True

    def __init__(self, env: Any, cfg: PlannerConfig | None = None, measuring: bool = False):
        self.env, self.cfg, self.measuring = env, cfg or PlannerConfig(), measuring
        self._layout: Any = None
        self.planner: LayoutPlanner | None = None

    def reset(self, seed: int | None) -> None:
        check_training_seed(seed, self.measuring)
        self._layout, self.planner = None, None

    def q_values(self, batch: list[Obs]) -> None:
        return None

    def act(self, obs: Obs) -> int:
        u = self.env.unwrapped
        if self.planner is None or u.layout is not self._layout:
            self._layout = u.layout
            self.planner = LayoutPlanner(env_obstacles(u), u.goal, self.cfg)
        else:
            self.planner.obstacles = env_obstacles(u)  # moving columns: where they are now
        return self.planner.action((u.x, u.y, u.yaw))


def check_training_seed(seed: int | None, measuring: bool = False) -> None:
    """A privileged teacher's episode seed: training only (None: OS entropy; < 10⁹), or
    with `measuring` the tuning range; the validation and held-out seeds never."""
    if seed is None or seed < EVAL_SEED_BASE:
        return
    if measuring and TUNING_SEED_BASE <= seed < HELD_OUT_SEED_BASE:
        return
    raise PrivilegedError(
        f"the planner teacher reads the simulator's true layout: it flies training episodes "
        f"only, never a validation seed (seed {seed} ≥ {EVAL_SEED_BASE:,})"
    )


def make_teacher(
    name: str, env: Any, net_of: Callable[[], Any], base: str = "qnet"
) -> Policy | None:
    """A teacher by name (None for `none`); an unknown name is a ValueError naming it."""
    if name == "none":
        return None
    if name == "guide":
        if base not in TEACHER_BASES:
            raise ValueError(f"unknown teacher base {base!r}; choose one of {TEACHER_BASES}")
        return guide_teacher(LiveQNetPolicy(net_of) if base == "qnet" else ApfPolicy())
    if name == "planner":
        return PlannerTeacher(env)
    raise ValueError(f"unknown teacher {name!r}; choose one of {', '.join(TEACHERS)}")


# ---------------------------------------------------------------- the training shield


def shield_probability(step: int, anneal_steps: int) -> float:
    """p(step) = max(0, 1 − step / anneal_steps): 1 at the start, 0 from anneal_steps on."""
    if anneal_steps <= 0:
        return 0.0
    return max(0.0, 1.0 - step / anneal_steps)


def penalised(reward: float, vetoed: bool, penalty: float) -> float:
    """The stored reward: r − penalty for a step whose proposal the shield vetoed."""
    return float(reward) - penalty if vetoed else float(reward)


class _Proposal:
    """The student's proposal as a Policy for the shield: its action, its Q-values."""

    name = "student"

    def __init__(self, q_values: Callable[[list[Obs]], np.ndarray | None]) -> None:
        self.action = 0
        self._q = q_values

    def reset(self, seed: int) -> None:
        pass

    def act(self, obs: Obs) -> int:
        return self.action

    def q_values(self, batch: list[Obs]) -> np.ndarray | None:
        return self._q(batch)


@dataclass(frozen=True)
class TrainingShieldConfig:
    """`oda actor --train-shield`."""

    anneal_steps: int = 20_000
    """The shield flies an episode with p = 1 − step/anneal_steps (the learner's step)."""
    veto_penalty: float = 10.0
    """Taken off the reward of a step whose proposal was vetoed (a collision is −100)."""


class TrainingShield:
    """The depth shield over the student's proposals, annealed off over training."""

    def __init__(
        self,
        cfg: TrainingShieldConfig,
        q_values: Callable[[list[Obs]], np.ndarray | None],
        rng: np.random.Generator,
    ) -> None:
        self.cfg, self.rng = cfg, rng
        self._proposal = _Proposal(q_values)
        # A veto only where the proposal is unsafe: no goal capture (a safe proposal that
        # misses a path onto the goal is not penalised).
        self.policy = ShieldedPolicy(self._proposal, ShieldConfig(goal_capture=False))
        self.active = False
        self.probability = 1.0
        self.vetoes = self.episode_vetoes = self.episodes_shielded = 0

    def start_episode(self, step: int) -> bool:
        """Draw whether the shield flies this episode (p(step)); True if it does."""
        self.probability = shield_probability(step, self.cfg.anneal_steps)
        self.active = bool(self.rng.random() < self.probability)
        self.policy.reset(0)
        self.episode_vetoes = 0
        self.episodes_shielded += int(self.active)
        return self.active

    def filter(self, obs: Obs, proposed: int) -> tuple[int, bool]:
        """(the action to fly, whether the proposal was vetoed); the proposal as is while
        the shield is off for this episode."""
        if not self.active:
            return proposed, False
        self._proposal.action = int(proposed)
        action = self.policy.act(obs)
        vetoed = action != proposed
        self.vetoes += int(vetoed)
        self.episode_vetoes += int(vetoed)
        return action, vetoed

    def snapshot(self) -> dict:
        return {
            M.SHIELD_VETOES: self.vetoes,
            M.SHIELD_EPISODE_VETOES: self.episode_vetoes,
            M.SHIELD_P: round(self.probability, 4),
            M.SHIELD_EPISODES: self.episodes_shielded,
        }


# ---------------------------------------------------------------- measuring a teacher


def teacher_flight(env: Any, teacher: Policy, seed: int) -> str:
    """One episode of `teacher` on `env` from `reset(seed=seed)`: its end event. For
    measuring a teacher on the tuning seeds (a planner teacher made with `measuring=True`)."""
    teacher.reset(seed)
    obs, info = env.reset(seed=seed)
    while True:
        obs, _, terminated, truncated, info = env.step(teacher.act(obs))
        if terminated or truncated:
            return str(info.get("event") or ("timeout" if truncated else "terminated"))


def measure_teacher(name: str, scene: str, flights: int, max_steps: int) -> dict[str, int]:
    """A teacher's end events over `flights` episodes on the tuning seeds
    TUNING_SEED_BASE + i (the guide over APF: no weights), counted by event."""
    import gymnasium as gym

    import actors.sim  # noqa: F401  (registers oda/UavNav-v0)

    env = gym.make(ENV_ID, scene=scene, max_steps=max_steps, max_episode_steps=max_steps)
    try:
        teacher = PlannerTeacher(env, measuring=True) if name == "planner" else guide_teacher(ApfPolicy())  # fmt: skip
        events = [teacher_flight(env, teacher, TUNING_SEED_BASE + i) for i in range(flights)]
    finally:
        env.close()
    return {e: events.count(e) for e in sorted(set(events))}
