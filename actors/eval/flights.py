"""Validation flights: the thesis's 100 flights per scene (sec. 4.2), on fixed seeds.

**Seed rule.** Flight i (i = 0, 1, …) of every scene, every policy and every density uses
`reset(seed=EVAL_SEED_BASE + i)`, EVAL_SEED_BASE = 1,000,000,000. Every policy meets the
very same layouts (a table compares like with like). `oda eval --seed-base B` flies B + i instead (B ≥ EVAL_SEED_BASE), for a check on
layouts nobody has looked at. Training never meets them: actors
train on scene `train` and seed from OS entropy or, with `--seed S`, S + 1000·index +
episode, far below 10⁹.

**Step limit.** Training truncates at 80 steps (table 4.3). The thesis's validation mean
steps exceed 80 on scene-horizontal (83–87), so it flew validation with a longer limit it
does not name. We fly with `max_steps` = 200 by default (DEFAULT_MAX_STEPS): 2.5× the
training limit and about 4× the straight start–goal flight (26 m at 0.5 m per step is 52
steps), long enough for a detour round a barrier, short enough that a UAV circling in a
trap is counted as a timeout rather than flying for ever.

Depth: `gt` flies on the simulator's depth observation; `svc` flies on RGB frames whose
depth comes from the depth service (see `actors.eval.depth`).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from contextlib import AbstractContextManager, nullcontext
from dataclasses import dataclass, replace

import numpy as np

from actors.avoid.escape import EscapeConfig, TemporaryGoalEscape
from actors.eval.report import FlightResult, Summary, summarize
from actors.map_memory import MapMemory
from actors.policies import Obs, Policy
from actors.sim.spec import ARENA_LENGTH_M, ARENA_WIDTH_M, ENV_ID, goal_vector

EVAL_SEED_BASE = 1_000_000_000
DEFAULT_MAX_STEPS = 200
VALIDATION_SCENES = ("random", "crowded", "horizontal")
SWEEP_COLUMNS = (10, 20, 30, 40)
ARENA_AREA_M2 = ARENA_LENGTH_M * ARENA_WIDTH_M  # 450 m² (thesis sec. 4.1 G)


def eval_seeds(flights: int, base: int = EVAL_SEED_BASE) -> list[int]:
    """The validation seeds: base + i for flight i (the module's seed rule; another base,
    ≥ EVAL_SEED_BASE, gives fresh layouts for a held-out check)."""
    return [base + i for i in range(flights)]


def columns_to_density(columns: int) -> float:
    """Columns in the arena → the env's density option (columns per 100 m²)."""
    return columns * 100.0 / ARENA_AREA_M2


@dataclass(frozen=True)
class EvalConfig:
    """What one evaluation flies."""

    scenes: tuple[str, ...] = VALIDATION_SCENES
    """Validation scenes (scene-random, scene-crowded, scene-horizontal by default)."""
    flights: int = 100
    """Flights per scene and policy (the thesis flew 100)."""
    max_steps: int = DEFAULT_MAX_STEPS
    """Step limit of a validation flight (see the module docstring for why 200)."""
    depth: str = "gt"
    """'gt': the simulator's depth; 'svc': the depth service's estimate from RGB."""
    escape: bool = False
    """Fly with the temporary-goal escape (thesis sec. 4.2)."""
    escape_reading: str = "goal-line"
    """How the escape reads the thesis's angles (actors.avoid.escape.EscapeConfig.reading)."""
    density_columns: int | None = None
    """Column count for the density sweep (None: the scene's own density)."""
    keep_paths: int = 1
    """Flights per (scene, policy) whose path is kept for the top-view figures."""
    seed_base: int = EVAL_SEED_BASE
    """Flight i flies seed_base + i."""


def retarget(obs: Obs, pose: Sequence[float], goal_xy: Sequence[float]) -> Obs:
    """The observation with its goal vector pointed at `goal_xy` (for the escape)."""
    goal = np.asarray(obs["goal"], dtype=np.float32)
    return {**obs, "goal": goal_vector(float(goal[0]), float(goal[1]), pose, goal_xy)}


DepthHook = Callable[[dict, dict], Obs]  # (raw obs, info) → thesis obs {"depth", "goal"}
StepHook = Callable[[Obs, int, dict], None]  # (obs acted on, action, info of its pose): videos
Recorder = Callable[[int, object], AbstractContextManager[StepHook | None]]  # (flight i, env)


def remember(obs: Obs, memory: MapMemory | None) -> Obs:
    """The observation with the map memory's vector under "memory" (none: unchanged)."""
    if memory is None:
        return obs
    return {**obs, "memory": memory.observe(np.asarray(obs["depth"])[-1], obs["goal"])}


def fly(
    env,
    policy: Policy,
    seed: int,
    escape: TemporaryGoalEscape | None = None,
    depth_reset: DepthHook | None = None,
    depth_step: DepthHook | None = None,
    on_step: StepHook | None = None,
) -> FlightResult:
    """One validation flight from `reset(seed=seed)` to the end of the episode.

    The time spent deciding (depth estimation via the hooks, the map memory a policy may
    want, the escape logic, the policy) is measured apart from the simulator's step.
    """
    policy.reset(seed)
    sectors = getattr(policy, "memory_sectors", 0)
    memory = MapMemory(sectors) if sectors else None  # built from the flight's own depth
    t_start = time.perf_counter()
    raw, info = env.reset(seed=seed)
    t0 = time.perf_counter()
    obs = remember(depth_reset(raw, info) if depth_reset else raw, memory)
    decide_s = time.perf_counter() - t0
    if escape is not None:
        escape.reset(np.random.default_rng(seed))
    goal_xy = tuple(env.unwrapped.layout.goal)
    xy = [tuple(info["pose"][:2])]
    ret, steps, event = 0.0, 0, None
    while event is None:
        t0 = time.perf_counter()
        acting_obs = obs
        if escape is not None:
            acting_obs = escape.observation(obs, info["pose"], goal_xy, policy.q_values)
        action = policy.act(acting_obs)
        decide_s += time.perf_counter() - t0
        if on_step is not None:  # before the step: the frame at the pose it was decided at
            on_step(acting_obs, action, info)
        raw, reward, terminated, truncated, info = env.step(action)
        ret += float(reward)
        steps += 1
        xy.append(tuple(info["pose"][:2]))
        if terminated or truncated:
            event = info.get("event") or ("timeout" if truncated else "collision")
            break
        t0 = time.perf_counter()
        obs = remember(depth_step(raw, info) if depth_step else raw, memory)
        decide_s += time.perf_counter() - t0
    path = getattr(env.unwrapped, "path", None)  # the env's 5 cm path, finer than per step
    if path is not None and len(path):
        xy = path
    layout = getattr(env.unwrapped, "layout", None)
    return FlightResult(
        seed=seed,
        event=event,
        steps=steps,
        ret=ret,
        decide_s=decide_s,
        wall_s=time.perf_counter() - t_start,
        escapes=escape.escapes if escape else 0,
        overrides=getattr(policy, "overrides", 0),  # a ShieldedPolicy counts per flight
        columns=len(layout.columns) if layout is not None else -1,
        xy=np.asarray(xy, dtype=np.float64),
    )


@dataclass(frozen=True)
class CellResult:
    """The flights of one (scene, policy, setting) and their summary row."""

    summary: Summary
    flights: tuple[FlightResult, ...]
    layout: object = None  # the scene layout of the first seed (for the top-view figure)


def evaluate_cell(
    make_env: Callable[[str, EvalConfig], object],
    policy: Policy,
    scene: str,
    cfg: EvalConfig,
    hooks: tuple[DepthHook | None, DepthHook | None] = (None, None),
    on_flight: Callable[[FlightResult], None] | None = None,
    escape_cfg: EscapeConfig | None = None,
    recorder: Recorder | None = None,
) -> CellResult:
    """All flights of one policy on one scene (one env, reset per seed); `recorder(i, env)`
    gives flight i a step hook (a video) or None."""
    env = make_env(scene, cfg)
    escape_cfg = escape_cfg or EscapeConfig(reading=cfg.escape_reading)
    escape = TemporaryGoalEscape(escape_cfg, retarget) if cfg.escape else None
    results, layout = [], None
    try:
        for i, seed in enumerate(eval_seeds(cfg.flights, cfg.seed_base)):
            with recorder(i, env) if recorder else nullcontext() as on_step:
                r = fly(env, policy, seed, escape, *hooks, on_step=on_step)
            if i == 0:
                layout = getattr(env.unwrapped, "layout", None)
            if i >= cfg.keep_paths:
                r = replace(r, xy=np.zeros((0, 2)))  # keep memory flat over many flights
            results.append(r)
            if on_flight is not None:
                on_flight(r)
    finally:
        env.close()
    summary = summarize(
        results,
        scene=scene,
        policy=policy.name,
        max_steps=cfg.max_steps,
        depth=cfg.depth,
        escape=cfg.escape,
        escape_reading=escape_cfg.reading if cfg.escape else None,
        density=cfg.density_columns,
    )
    return CellResult(summary, tuple(results), layout)


def make_eval_env(scene: str, cfg: EvalConfig):
    """`oda/UavNav-v0` for validation: the scene, the step limit, depth or RGB observations."""
    import gymnasium as gym

    import actors.sim  # noqa: F401  (registers oda/UavNav-v0)

    density = None if cfg.density_columns is None else columns_to_density(cfg.density_columns)
    return gym.make(
        ENV_ID,
        scene=scene,
        obs_mode="rgb" if cfg.depth == "svc" else "depth",
        density=density,
        max_steps=cfg.max_steps,
        max_episode_steps=cfg.max_steps,
    )
