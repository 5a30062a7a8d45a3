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

With a `student` (DAgger, Ross et al. 2011: `oda demos record --flown-by WEIGHTS`) the
student flies instead — a clone, say, on its own mistakes — and the planner labels every
state it visits: the records keep the actions the student flew (so TD on them is sound)
and the planner's label of each in `expert`, which cloning learns from instead.

The map memory is a function of the recorded frames and goal vectors alone, so
`remember_demos` adds it to a file recorded without it (`oda demos remember`): the same
vectors a `--memory` recording of the same flights would have stored, without flying
them again.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from actors.depth_source import DepthSource, GroundTruthDepth
from actors.eval.flights import EVAL_SEED_BASE
from actors.experience import ChunkBuilder
from actors.frame_stack import FrameStack
from actors.map_memory import MapMemory, with_memory
from actors.teacher import PlannerTeacher, PrivilegedError
from common.demos import DTYPES, Demos, write_demos
from common.task import ENV_ID, GOAL_DIM, STACK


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
    student=None,
    beta: float = 0.0,
) -> dict:
    """Fly `flights` planner episodes on seeds seed_base + i, write them to `out`, and
    return the file's metadata (`on_flight(event, records so far)` after each flight).
    `source`: where the frames come from (default: the simulator's depth); `memory`: map
    memory sectors appended to each vector (0: none); `student` (an actors.policies
    Policy): it flies, the planner labels (DAgger), and with probability `beta` a step
    flies the planner's action instead."""
    from actors.actor import make_env

    check_seed_range(seed_base, flights)
    source = source or GroundTruthDepth()
    env = make_env(ENV_ID, scene, source.obs_mode, reward)
    teacher = PlannerTeacher(env)
    remembered = MapMemory(memory) if memory else None
    # one builder for the whole file: its records are exactly a teacher actor's chunks
    labels = student is not None
    builder = ChunkBuilder("recorder", chunk_steps=1 << 62, demo=True, png=False, labels=labels)
    stack, rng = FrameStack(STACK), np.random.default_rng(seed_base)
    events: dict[str, int] = {}
    agree = steps = 0
    t0 = time.process_time()
    try:
        for seed in range(seed_base, seed_base + flights):
            teacher.reset(seed)
            obs, info = env.reset(seed=seed)
            if remembered is not None:
                remembered.reset()
            if student is not None:
                student.reset(seed)
            frame, vec = source.frame(obs, info)
            vec = with_memory(vec, remembered, frame)
            stack.reset(frame)
            builder.add(frame, vec, first=True, policy_version=0)
            while True:
                label = teacher.act(obs)  # the planner's action here (reads the true layout)
                action = label
                if student is not None:
                    flown = student.act(_student_obs(stack.stack(), vec))
                    agree, steps = agree + (flown == label), steps + 1
                    action = label if rng.random() < beta else flown
                obs, reward_, terminated, truncated, info = env.step(action)
                frame, vec = source.frame(obs, info)
                vec = with_memory(vec, remembered, frame)
                stack.push(frame)
                builder.add(frame, vec, False, 0, action, float(reward_), terminated, truncated,
                            expert=label)  # fmt: skip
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
    arrays = {name: getattr(chunk, name) for name in DTYPES}
    if labels:  # DAgger: who flew, and how often it did what the planner would have
        arrays["expert"] = chunk.expert
        meta |= {"flown_by": student.name, "beta": str(beta), "agreement": f"{agree / max(steps, 1):.3f}"}  # fmt: skip
    write_demos(out, arrays, meta)
    return meta


def remember_demos(demos: Demos, sectors: int) -> tuple[dict[str, np.ndarray], dict[str, str]]:
    """`demos`' arrays and metadata with `sectors` of map memory appended to every vector,
    rebuilt record by record as a `--memory` actor builds it (reset at each `first`).
    ValueError if the file already carries memory, or is not a UavNav file."""
    if int(demos.meta.get("memory", 0)):
        raise ValueError(f"{demos.name}: already recorded with --memory {demos.meta['memory']}")
    if demos.meta.get("env") != ENV_ID or demos.arrays["vecs"].shape[1] != GOAL_DIM:
        raise ValueError(f"{demos.name}: the map memory needs {ENV_ID} records with a goal vector")
    a = demos.arrays
    remembered = MapMemory(sectors)
    vecs = np.empty((len(demos), GOAL_DIM + sectors), np.float32)
    for i, (frame, goal, first) in enumerate(zip(a["frames"], a["vecs"], a["first"], strict=True)):
        if first:
            remembered.reset()
        vecs[i] = with_memory(goal, remembered, frame)
    meta = demos.meta | {"memory": str(sectors), "memory_added": "oda demos remember"}
    return a | {"vecs": vecs}, meta


def _student_obs(stack: np.ndarray, vec: np.ndarray) -> dict:
    """What a policy acts on (actors/policies.py): the frame stack, the goal, the memory."""
    obs = {"depth": stack, "goal": vec[:GOAL_DIM]}
    return obs | ({"memory": vec[GOAL_DIM:]} if len(vec) > GOAL_DIM else {})
