"""`oda depth dataset`: render depth-training flights from the actors' camera.

Each scene is one layout (scene type, columns, walls), texture bank and lighting drawn from
its scene seed, flown along a plausible path: forward at a speed drawn per scene, yaw
rates of table 4.1 held for a few frames, a slow sideways drift (a quadrotor can
crab), steering away when the point 1.5 m ahead comes within 0.8 m of a surface (the
defaults; `--look-ahead`, `--turn-within` and `--min-clearance` render closer approaches).
Frames are written every `dt` seconds with the camera pose and K; the val/test splits
also keep ground-truth depth.

With `thin_*_scenes`, each split also holds scene-thin layouts (poles of 0.05–0.2 m
radius, oblique walls, boxes: what the validation scenes do not hold), seeds 50000… above
the split's base, after the others, so the other scenes render as they do without them;
the val/test splits then keep, per pixel, the width of the obstacle it shows (`width`, m:
a column's diameter, a box's shorter side, a wall's length; 0 for floor and sky).

Splits are by scene seed (train 0…, val 100000…, test 200000…); the test split also uses
a texture bank (seed 999) that no training scene wears, so the numbers measure
generalisation to unseen surfaces. The file format is depthsvc/data.py's docstring.
Resumable: a scene is written to a temporary folder and renamed when complete, and
scenes already on disk are skipped.
"""

from __future__ import annotations

import json
import math
import os
import shutil
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from actors.sim.camera import Camera
from actors.sim.scenes import ARENA_LENGTH_M, HALF_WIDTH_M, Layout, point_segment_distance

SPLIT_SEED_BASE = {"train": 0, "val": 100_000, "test": 200_000}
TRAIN_TEXTURE_SEEDS = (11, 12, 13, 14)  # banks the training (and val) scenes wear
TEST_TEXTURE_SEED = 999  # held out: only the test split wears it
MAX_TEXTURE_BANKS = TEST_TEXTURE_SEED - TRAIN_TEXTURE_SEEDS[0]  # banks 11, 12, … stop short of it
SCENE_TYPES = ("train", "random", "crowded", "horizontal")
THIN_SEED_OFFSET = 50_000  # scene-thin's seeds within each split
YAW_RATES = (-math.pi / 4, -math.pi / 8, 0.0, math.pi / 8, math.pi / 4)  # table 4.1


@dataclass(frozen=True)
class DatasetConfig:
    """What `oda depth dataset` renders."""

    out: str
    train_scenes: int = 60
    val_scenes: int = 4
    test_scenes: int = 10
    frames: int = 40  # frames per scene
    dt: float = 0.5  # seconds between frames
    speed: tuple[float, float] = (0.5, 1.0)  # m/s, drawn per scene
    look_ahead_m: float = 1.5  # the point ahead whose clearance decides a turn away
    turn_within_m: float = 0.8  # turn away when that point is this close to a surface
    min_clearance_m: float = 0.6  # no pose closer than this to a surface
    thin_train_scenes: int = 0  # scene-thin layouts added to each split (issue 22)
    thin_val_scenes: int = 0
    thin_test_scenes: int = 0
    # texture banks the training and val scenes wear in turn (seeds 11, 12, …): 4 is the
    # first data sets'; more gives the depth net more looks to learn what is texture and
    # what is distance (docs/DEPTH.md "The fifth round"). The test split keeps its own bank.
    texture_banks: int = len(TRAIN_TEXTURE_SEEDS)

    def __post_init__(self) -> None:
        if not 1 <= self.texture_banks <= MAX_TEXTURE_BANKS:
            raise ValueError(f"texture_banks must be 1–{MAX_TEXTURE_BANKS}, got {self.texture_banks}")  # fmt: skip
        if self.min_clearance_m <= 0.0:
            raise ValueError(f"min_clearance_m must be > 0, got {self.min_clearance_m}")
        if self.look_ahead_m < 0 or self.turn_within_m < 0:
            raise ValueError("look_ahead_m and turn_within_m must be ≥ 0")


def clearance(layout: Layout, x: float, y: float) -> float:
    """Distance from (x, y) to the nearest column or wall surface, or the open arena end."""
    d = min((math.hypot(c.x - x, c.y - y) - c.r for c in layout.columns), default=1e9)
    walls = (point_segment_distance(x, y, w) - w.thickness / 2 for w in layout.walls)
    return min(d, min(walls, default=1e9), x, ARENA_LENGTH_M - x)


def turn_to_centre(x: float, y: float, yaw: float) -> float:
    """The table 4.1 hard turn (±π/4 rad/s) towards the arena centre."""
    bearing = math.atan2(-y, ARENA_LENGTH_M / 2 - x) - yaw
    return math.copysign(math.pi / 4, math.sin(bearing))


def camera_pose(x: float, y: float, yaw: float, altitude: float) -> np.ndarray:
    """Camera→world 4×4 in OpenCV axes (x right, y down, z forward) for the UAV at (x, y, yaw)."""
    c, s = math.cos(yaw), math.sin(yaw)
    pose = np.eye(4, dtype=np.float32)
    pose[:3, 0] = (s, -c, 0.0)  # right
    pose[:3, 1] = (0.0, 0.0, -1.0)  # down
    pose[:3, 2] = (c, s, 0.0)  # forward
    pose[:3, 3] = (x, y, altitude)
    return pose


def fly(layout: Layout, rng: np.random.Generator, cfg: DatasetConfig) -> list[tuple]:
    """A path of cfg.frames poses (x, y, yaw) that keeps ≥ cfg.min_clearance_m from every
    surface, turning away when the point cfg.look_ahead_m ahead comes within
    cfg.turn_within_m of one."""
    x, y, yaw = layout.start
    speed = rng.uniform(*cfg.speed)
    rate, drift, path = 0.0, 0.0, []
    while len(path) < cfg.frames:
        path.append((x, y, yaw))
        if rng.random() < 0.25:
            rate = float(rng.choice(YAW_RATES, p=(0.1, 0.2, 0.4, 0.2, 0.1)))
            drift = float(rng.uniform(-0.3, 0.3))
        look = cfg.look_ahead_m
        ahead = clearance(layout, x + look * math.cos(yaw), y + look * math.sin(yaw))
        near_side = abs(y) > HALF_WIDTH_M - 1.5
        if ahead < cfg.turn_within_m or near_side:  # turn away: towards the arena centre
            rate = turn_to_centre(x, y, yaw)
        for _ in range(10):  # try the step; on a near miss, turn harder instead
            nyaw = yaw + rate * cfg.dt
            vx = speed * (math.cos(nyaw) - drift * math.sin(nyaw))
            vy = speed * (math.sin(nyaw) + drift * math.cos(nyaw))
            nx, ny = x + vx * cfg.dt, y + vy * cfg.dt
            if clearance(layout, nx, ny) > cfg.min_clearance_m:
                break
            rate, drift = math.pi / 4 * (1 if rng.random() < 0.5 else -1), 0.0
        else:
            nx, ny, nyaw = x, y, yaw + math.pi / 2  # boxed in: turn on the spot
        x, y, yaw = nx, ny, nyaw
    return path


def train_texture_seed(i: int, cfg: DatasetConfig) -> int:
    """The bank the i-th training or val scene of its kind wears: 11, 12, … in turn."""
    return TRAIN_TEXTURE_SEEDS[0] + i % cfg.texture_banks


def scene_plan(cfg: DatasetConfig) -> list[tuple[str, int, int, str]]:
    """(split, scene seed, texture seed, scene type) for every scene of the data set."""
    plan = []
    for split, count in (
        ("train", cfg.train_scenes),
        ("val", cfg.val_scenes),
        ("test", cfg.test_scenes),
    ):
        for i in range(count):
            seed = SPLIT_SEED_BASE[split] + i
            tex = TEST_TEXTURE_SEED if split == "test" else train_texture_seed(i, cfg)
            plan.append((split, seed, tex, SCENE_TYPES[i % len(SCENE_TYPES)]))
    for split, count in (
        ("train", cfg.thin_train_scenes),
        ("val", cfg.thin_val_scenes),
        ("test", cfg.thin_test_scenes),
    ):
        for i in range(count):
            seed = SPLIT_SEED_BASE[split] + THIN_SEED_OFFSET + i
            tex = TEST_TEXTURE_SEED if split == "test" else train_texture_seed(i, cfg)
            plan.append((split, seed, tex, "thin"))
    return plan


def render_scene(split: str, seed: int, tex: int, kind: str, cfg: DatasetConfig, dest: Path):
    """Render one scene into `dest` (written to a temporary folder, then renamed)."""
    cam = Camera(scene=kind, seed=seed, texture_seed=tex)
    try:
        path = fly(cam.layout, np.random.default_rng(seed + 1), cfg)
        rgb, depth, widths, poses = [], [], [], []
        for x, y, yaw in path:
            frame, d, width = cam.render_widths(x, y, yaw)
            rgb.append(frame)
            depth.append(d)
            widths.append(width)
            poses.append(camera_pose(x, y, yaw, cam.config.altitude_m))
        k = cam.intrinsics.tolist()
    finally:
        cam.close()
    arrays = {"rgb": np.stack(rgb), "poses": np.stack(poses)}
    if split != "train":  # ground truth only where it is used: evaluation
        arrays["depth"] = np.stack(depth).astype(np.float32)
        arrays["width"] = np.stack(widths).astype(np.float32)
    tmp = dest.with_name(dest.name + ".partial")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    np.savez_compressed(tmp / "frames.npz", **arrays)
    meta = {
        "K": k,
        "n_frames": len(path),
        "scene_seed": seed,
        "texture_seed": tex,
        "scene": kind,
        "split": split,
        "dt": cfg.dt,
        "altitude_m": 1.0,
    }
    (tmp / "meta.json").write_text(json.dumps(meta, indent=1))
    os.replace(tmp, dest)


def build_dataset(cfg: DatasetConfig, on_scene=None) -> Path:
    """Render every scene not yet on disk, then write dataset.json. Returns the root."""
    root = Path(cfg.out)
    root.mkdir(parents=True, exist_ok=True)
    plan = scene_plan(cfg)
    splits: dict[str, list[str]] = {"train": [], "val": [], "test": []}
    for split, seed, tex, kind in plan:
        rel = f"{split}/scene_{seed:06d}"
        dest = root / rel
        if not (dest / "frames.npz").is_file():
            dest.parent.mkdir(parents=True, exist_ok=True)
            render_scene(split, seed, tex, kind, cfg, dest)
        splits[split].append(rel)
        if on_scene is not None:
            on_scene(rel)
    index = {
        "format": "oda-depth-dataset",
        "version": 1,
        "height": 120,
        "width": 160,
        "splits": splits,
        "summary": {**asdict(cfg), "held_out_texture_seed": TEST_TEXTURE_SEED},
    }
    (root / "dataset.json").write_text(json.dumps(index, indent=1))
    return root
