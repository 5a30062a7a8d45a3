"""`oda demos record`: fly the planner teacher on training layouts and keep its flights.

The records are what a teacher actor (`oda actor --teacher planner`) sends the learner,
chunk after chunk, but written to one demonstration file (common/demos.py) that a run
loads whole at its start (`oda learner --demos FILE --pretrain-updates K`; DQfD's
pre-training, Hester et al. 2018). The planner reads the simulator's true layout, so the
seeds must be training seeds (< 10⁹): `PlannerTeacher.reset` refuses any other. The
frames are the simulator's depth (`gt`, what `--depth gt` actors see), or with a depth
source from the service (`actors/svc_depth.py`) the learned depth that `--depth svc`
actors and `oda eval --depth svc` see: the planner flies the true pose either way, so
only what the student will learn from changes. With `memory` sectors, each record's vector
carries the map memory after the goal (actors/map_memory.py), built from the recorded
frames as a `--memory` actor builds it, for a student with the same `--memory`.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

from actors.depth_source import DepthSource, GroundTruthDepth
from actors.eval.flights import EVAL_SEED_BASE
from actors.experience import ChunkBuilder
from actors.map_memory import MapMemory, with_memory
from actors.teacher import PlannerTeacher, PrivilegedError
from common.demos import DTYPES, write_demos
from common.task import ENV_ID


def check_seed_range(seed_base: int, flights: int) -> None:
    """PrivilegedError unless seeds seed_base … seed_base + flights − 1 are training seeds."""
    if seed_base < 0 or seed_base + flights > EVAL_SEED_BASE:
        raise PrivilegedError(
            f"seeds {seed_base:,} … {seed_base + flights - 1:,}: the planner reads the true "
            f"layout, so it records training seeds only (0 … {EVAL_SEED_BASE - 1:,})"
        )


def record_demos(
    out: Path,
    flights: int,
    seed_base: int = 0,
    scene: str = "train",
    reward: str = "thesis",
    on_flight: Callable[[str, int], None] | None = None,
    source: DepthSource | None = None,
    memory: int = 0,
) -> dict:
    """Fly `flights` planner episodes on seeds seed_base + i, write them to `out`, and
    return the file's metadata (`on_flight(event, records so far)` after each flight).
    `source`: where the frames come from (default: the simulator's depth); `memory`: map
    memory sectors appended to each vector (0: none)."""
    from actors.actor import make_env

    check_seed_range(seed_base, flights)
    source = source or GroundTruthDepth()
    env = make_env(ENV_ID, scene, source.obs_mode, reward)
    teacher = PlannerTeacher(env)
    remembered = MapMemory(memory) if memory else None
    # one builder for the whole file: its records are exactly a teacher actor's chunks
    builder = ChunkBuilder("recorder", chunk_steps=1 << 62, demo=True, png=False)
    events: dict[str, int] = {}
    t0 = time.process_time()
    try:
        for seed in range(seed_base, seed_base + flights):
            teacher.reset(seed)
            obs, info = env.reset(seed=seed)
            if remembered is not None:
                remembered.reset()
            frame, vec = source.frame(obs, info)
            builder.add(frame, with_memory(vec, remembered, frame), first=True, policy_version=0)
            while True:
                action = teacher.act(obs)
                obs, reward_, terminated, truncated, info = env.step(action)
                frame, vec = source.frame(obs, info)
                vec = with_memory(vec, remembered, frame)
                builder.add(frame, vec, False, 0, action, float(reward_), terminated, truncated)
                if terminated or truncated:
                    event = str(info.get("event") or ("timeout" if truncated else "terminated"))
                    events[event] = events.get(event, 0) + 1
                    break
            if on_flight is not None:
                on_flight(event, len(builder))
    finally:
        env.close()
    chunk = builder.take()
    meta = {
        "env": ENV_ID,
        "teacher": "planner",
        "depth": source.name,
        "scene": scene,
        "reward": reward,
        "memory": str(memory),
        "seeds": f"{seed_base}..{seed_base + flights - 1}",
        "flights": str(flights),
        "successes": str(events.get("goal", 0)),
        "events": ",".join(f"{k}={v}" for k, v in sorted(events.items())),
        "records": str(len(chunk)),
        "cpu_s": f"{time.process_time() - t0:.1f}",
    }
    write_demos(out, {name: getattr(chunk, name) for name in DTYPES}, meta)
    return meta
