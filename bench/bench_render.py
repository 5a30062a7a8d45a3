"""Where an actor's render time goes (issue 18): TinyRenderer's CPU per frame by what is
in view and by frame size, all in one process, the settings alternated block by block so
that each sees the same machine load.

- what is in view, at the camera's 160×120: the episode's whole scene; the floor alone
  (every obstacle parked out of sight); nothing (the floor parked too): a frame's fixed
  cost beside what filling its pixels costs;
- frame size, the whole scene: 160×120 (what the depth model reads) and 80×60.

    .venv/bin/python bench/bench_render.py          # writes docs/bench_render.json

Process CPU time (one thread), the median over blocks, at the env's own poses after reset.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time
from pathlib import Path

import pybullet as p

from actors.sim import world as world_mod
from actors.sim.env import UavNavEnv

ROOT = Path(__file__).resolve().parents[1]


def frame_cpu_ms(env: UavNavEnv, size: tuple[int, int], frames: int) -> float:
    """CPU ms of one getCameraImage at `size` (w, h), the camera's own pose and lighting."""
    cam = env.camera
    w, h = size
    proj = p.computeProjectionMatrixFOV(cam.config.vfov_deg, w / h, cam.config.near_m, cam.config.far_m)  # fmt: skip
    z = cam.config.altitude_m
    view = p.computeViewMatrix(
        [env.x, env.y, z], [env.x + 1, env.y, z], [0, 0, 1], physicsClientId=cam.world.client
    )
    t0 = time.process_time()
    for _ in range(frames):
        p.getCameraImage(w, h, view, proj, renderer=p.ER_TINY_RENDERER,
                         flags=p.ER_NO_SEGMENTATION_MASK, physicsClientId=cam.world.client,
                         **cam.world.lighting.kwargs())  # fmt: skip
    return (time.process_time() - t0) / frames * 1e3


def show(env: UavNavEnv, what: str) -> None:
    """Place the episode's layout again, then park what `what` leaves out."""
    wd = env.camera.world
    wd.place(env.layout)
    if what in ("floor only", "nothing"):
        for _, body in wd._in_use:
            wd._move(body, world_mod._PARK, 0.0)
    if what == "nothing":
        wd._move(wd.floor, world_mod._PARK, 0.0)
    else:
        half = world_mod.ARENA_LENGTH_M / 2
        p.resetBasePositionAndOrientation(wd.floor, [half, 0, -0.005], [0, 0, 0, 1],
                                          physicsClientId=wd.client)  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--blocks", type=int, default=8, help="alternations of all settings")
    ap.add_argument("--frames", type=int, default=25, help="frames per setting per block")
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "bench_render.json")
    args = ap.parse_args()
    settings = [
        ("whole scene, 160x120", "whole scene", (160, 120)),
        ("floor only, 160x120", "floor only", (160, 120)),
        ("nothing, 160x120", "nothing", (160, 120)),
        ("whole scene, 80x60", "whole scene", (80, 60)),
    ]
    env = UavNavEnv(obs_mode="rgb", scene="random")
    times: dict[str, list[float]] = {name: [] for name, _, _ in settings}
    for block in range(args.blocks):
        env.reset(seed=block)
        for name, what, size in settings:
            show(env, what)
            times[name].append(frame_cpu_ms(env, size, args.frames))
    env.close()
    out = {name: statistics.median(v) for name, v in times.items()}
    result = {
        "cpu_ms_per_frame": out,
        "blocks": args.blocks,
        "frames_per_block": args.frames,
        "load_average_1min": os.getloadavg()[0],
    }
    for name, ms in out.items():
        print(f"{name:24s} {ms:6.2f} CPU-ms a frame")
    args.out.write_text(json.dumps(result, indent=1) + "\n")
    print("wrote", args.out)


if __name__ == "__main__":
    main()
