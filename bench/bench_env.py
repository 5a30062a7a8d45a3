"""Benchmark of oda/UavNav-v0: env step rate beside the raw renderer, reset time, memory.

    .venv/bin/python bench/bench_env.py            # full: 10,000 episodes for the RSS check
    .venv/bin/python bench/bench_env.py --quick    # a minute: 1,000 episodes

1. Step rate: blocks alternate M env steps (gym.make, wrappers included) with M raw
   `p.getCameraImage` 160×120 calls at the same poses, in the same world and with the same
   arguments, so both see the same machine load; wall-clock and process-CPU ratios are reported.
   Target: env ≥ 0.85 × raw (the renderer is the limit).
2. Reset: wall time of `env.reset()` (a new layout placed from the pooled bodies, new
   textures and lighting, the first frame rendered). Target ≤ 10 ms. Wall time on a
   shared machine includes waiting for a core, so process CPU time is reported beside it.
3. Memory: RSS after a warm-up of 200 episodes and after N more (reset + up to 3 steps
   each). Target: growth < 50 MB over 10,000 episodes.

Writes docs/bench_env.json and prints a table.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import statistics
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import psutil
import pybullet as p

import actors.sim  # noqa: F401  (registers oda/UavNav-v0)
from actors.sim.spec import ENV_ID

ACTIONS = (2, 2, 3, 2, 1, 2, 4, 2, 0)  # a wandering flight; resets when it ends


def _raw_renders(u, poses) -> None:
    """Exactly the renderer call the camera makes, at the given poses, nothing else."""
    cam = u.camera
    cfg, light = cam.config, u.world.lighting.kwargs()
    for x, y, yaw in poses:
        view = p.computeViewMatrix(
            [x, y, cfg.altitude_m], [x + math.cos(yaw), y + math.sin(yaw), cfg.altitude_m],
            [0, 0, 1], physicsClientId=u.world.client,
        )  # fmt: skip
        p.getCameraImage(
            cfg.width, cfg.height, view, cam._proj, renderer=p.ER_TINY_RENDERER,
            flags=p.ER_NO_SEGMENTATION_MASK, physicsClientId=u.world.client, **light,
        )  # fmt: skip


def step_rates(env, blocks: int, block: int) -> dict:
    """Env steps/s and raw getCameraImage/s, measured in alternating blocks of `block`
    calls (wall clock and process CPU time), so both see the same machine load."""
    u = env.unwrapped
    clocks = {"wall": time.perf_counter, "cpu": time.process_time}
    env_t = dict.fromkeys(clocks, 0.0)
    raw_t = dict.fromkeys(clocks, 0.0)
    ratios, n_reset, k = [], 0, 0
    env.reset(seed=0)
    for b in range(blocks):
        poses, t_env = [], {}
        start = {c: f() for c, f in clocks.items()}
        for _ in range(block):
            _, _, term, trunc, info = env.step(ACTIONS[k % len(ACTIONS)])
            poses.append(info["pose"])
            k += 1
            if term or trunc:  # resets are timed separately: pause the clocks
                pause = {c: f() for c, f in clocks.items()}
                env.reset(seed=1000 + b)
                n_reset += 1
                for c, f in clocks.items():
                    start[c] += f() - pause[c]
        t_env = {c: f() - start[c] for c, f in clocks.items()}
        start = {c: f() for c, f in clocks.items()}
        _raw_renders(u, poses)
        t_raw = {c: f() - start[c] for c, f in clocks.items()}
        for c in clocks:
            env_t[c] += t_env[c]
            raw_t[c] += t_raw[c]
        ratios.append(t_raw["wall"] / t_env["wall"])
    n = blocks * block
    return {
        "env_steps_per_s": n / env_t["wall"],
        "raw_render_per_s": n / raw_t["wall"],
        "ratio": raw_t["wall"] / env_t["wall"],
        "ratio_cpu_time": raw_t["cpu"] / env_t["cpu"],
        "ratio_block_median": statistics.median(ratios),
        "env_step_cpu_ms": env_t["cpu"] / n * 1e3,
        "raw_render_cpu_ms": raw_t["cpu"] / n * 1e3,
        "blocks": blocks,
        "steps_per_block": block,
        "resets_during": n_reset,
    }


def reset_times(env, n: int) -> dict:
    times = []
    cpu0 = time.process_time()
    for i in range(n):
        t0 = time.perf_counter()
        env.reset(seed=50_000 + i)
        times.append(time.perf_counter() - t0)
    cpu_ms = (time.process_time() - cpu0) / n * 1e3
    ms = np.array(times) * 1e3
    world = env.unwrapped.world
    lay = env.unwrapped.layout
    rng = np.random.default_rng(0)
    t0 = time.perf_counter()
    for _ in range(n):
        world.place(lay, rng)
    place_ms = (time.perf_counter() - t0) / n * 1e3
    return {
        "reset_ms_mean": float(ms.mean()),
        "reset_ms_p50": float(np.percentile(ms, 50)),
        "reset_ms_p95": float(np.percentile(ms, 95)),
        "reset_cpu_ms_mean": cpu_ms,
        "place_bodies_ms_mean": place_ms,
        "resets": n,
        "pooled_bodies": world.body_count,
    }


def rss_growth(env, episodes: int, warmup: int = 200) -> dict:
    proc = psutil.Process()
    rss0 = proc.memory_info().rss

    def run(n: int, base: int) -> None:
        for i in range(n):
            env.reset(seed=base + i)
            for k in range(3):
                _, _, term, trunc, _ = env.step(ACTIONS[k])
                if term or trunc:
                    break

    run(warmup, 100_000)
    rss_warm = proc.memory_info().rss
    t0 = time.perf_counter()
    run(episodes, 200_000)
    rss_end = proc.memory_info().rss
    mb = 1024 * 1024
    return {
        "episodes": episodes,
        "rss_start_mb": rss0 / mb,
        "rss_after_warmup_mb": rss_warm / mb,
        "rss_end_mb": rss_end / mb,
        "rss_growth_mb": (rss_end - rss_warm) / mb,
        "seconds": time.perf_counter() - t0,
        "pooled_bodies": env.unwrapped.world.body_count,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="fewer rounds and 1,000 episodes")
    ap.add_argument("--scene", default="random", help="scene to benchmark (default random)")
    ap.add_argument("--episodes", type=int, default=None, help="episodes for the RSS check")
    ap.add_argument("--out", type=Path, default=Path("docs/bench_env.json"))
    args = ap.parse_args()
    blocks, block = (20, 25) if args.quick else (80, 25)
    episodes = args.episodes or (1_000 if args.quick else 10_000)
    load_start = os.getloadavg()[0]  # the machine is shared: wall times depend on it
    env = gym.make(ENV_ID, scene=args.scene)
    rates = step_rates(env, blocks, block)
    resets = reset_times(env, 200 if args.quick else 1000)
    memory = rss_growth(env, episodes)
    env.close()
    result = {
        "command": "python bench/bench_env.py" + (" --quick" if args.quick else ""),
        "scene": args.scene,
        "machine": {
            "cpus": os.cpu_count(),
            "platform": platform.platform(),
            "load_1m_start": load_start,
            "load_1m_end": os.getloadavg()[0],
        },
        "step": rates,
        "reset": resets,
        "memory": memory,
        "targets": {
            "ratio_ge_0.85": rates["ratio"] >= 0.85,
            "reset_le_10ms": resets["reset_ms_mean"] <= 10.0,
            "reset_cpu_le_10ms": resets["reset_cpu_ms_mean"] <= 10.0,
            "rss_growth_lt_50mb": memory["rss_growth_mb"] < 50.0,
        },
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n")
    rows = [
        ("env steps/s (step only)", f"{rates['env_steps_per_s']:.0f}"),
        ("raw getCameraImage 160×120 /s", f"{rates['raw_render_per_s']:.0f}"),
        ("ratio env / raw (target ≥ 0.85)", f"{rates['ratio']:.3f}"),
        ("ratio on process CPU time", f"{rates['ratio_cpu_time']:.3f}"),
        (
            "env step / raw render CPU ms",
            f"{rates['env_step_cpu_ms']:.2f} / {rates['raw_render_cpu_ms']:.2f}",
        ),
        (
            "reset ms mean / p95 (target ≤ 10)",
            f"{resets['reset_ms_mean']:.2f} / {resets['reset_ms_p95']:.2f}",
        ),
        ("reset CPU ms mean", f"{resets['reset_cpu_ms_mean']:.2f}"),
        ("  of which placing bodies, ms", f"{resets['place_bodies_ms_mean']:.3f}"),
        (f"RSS growth over {episodes} episodes, MB (< 50)", f"{memory['rss_growth_mb']:.1f}"),
    ]
    width = max(len(r[0]) for r in rows)
    for name, value in rows:
        print(f"{name:<{width}}  {value}")
    print(f"targets met: {result['targets']}  → {args.out}")


if __name__ == "__main__":
    main()
