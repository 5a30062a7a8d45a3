"""The UAV's forward camera: TinyRenderer in p.DIRECT (no display, no GPU), 160×120.

`render(x, y, yaw)` returns the RGB frame and the ground-truth metric depth from the
depth buffer. Depth is z-depth (distance along the optical axis, metres), the quantity a
pinhole model K·T·D·K⁻¹ warps with (thesis eq. 3.3–3.7); the sky reads as the far plane.

Usable without the env, e.g. for a depth data set:

    cam = Camera(scene="random", seed=3)
    rgb, depth_m = cam.render(5.0, 0.0, 0.1)   # uint8 [120,160,3], float32 [120,160]
    K = cam.intrinsics                           # 3×3, pixel centres at integer coords
    cam.close()
"""

from __future__ import annotations

import math

import numpy as np
import pybullet as p

from actors.sim.scenes import Layout, load_scene_file, make_layout
from actors.sim.spec import CAMERA, CameraConfig, intrinsics
from actors.sim.world import World


def rgb_of(rgba: np.ndarray) -> np.ndarray:
    """RGBA [H, W, 4] → a fresh RGB [H, W, 3]; per channel is ~5× faster than a strided copy."""
    rgb = np.empty((*rgba.shape[:2], 3), np.uint8)
    for c in range(3):
        rgb[..., c] = rgba[..., c]
    return rgb


class Camera:
    """Renders a World. Pass `world=` to share one (the env does), or let it open its own
    from `scene`/`seed` (or `scene_file`), and `reset(seed)` for another layout."""

    def __init__(
        self,
        scene: str = "random",
        seed: int | None = 0,
        *,
        scene_file: str | None = None,
        density: float | None = None,
        texture_seed: int | None = None,
        world: World | None = None,
        config: CameraConfig = CAMERA,
    ):
        self.config = config
        self.intrinsics = intrinsics(config)
        self._owns_world = world is None
        self.world = World(texture_seed) if world is None else world
        self._proj = p.computeProjectionMatrixFOV(
            config.vfov_deg, config.width / config.height, config.near_m, config.far_m
        )
        # z-depth from the [0, 1] depth buffer: d = f·n / (f − (f − n)·b)
        self._fn = config.far_m * config.near_m
        self._f_minus_n = config.far_m - config.near_m
        self._scene, self._scene_file, self._density = scene, scene_file, density
        self.layout: Layout | None = None
        if self._owns_world:
            self.reset(seed)

    def reset(self, seed: int | None = None) -> Layout:
        """(Own world only) draw and show a new layout, textures and lighting from `seed`."""
        if not self._owns_world:
            raise RuntimeError("this camera renders a shared world (the env's): reset the env")
        rng = np.random.default_rng(seed)
        if self._scene_file is not None:
            self.layout = load_scene_file(self._scene_file)
        else:
            self.layout = make_layout(self._scene, rng, self._density)
        self.world.place(self.layout, rng)
        return self.layout

    def render(self, x: float, y: float, yaw: float) -> tuple[np.ndarray, np.ndarray]:
        """RGB uint8 [H, W, 3] and z-depth float32 [H, W] metres, seen from pose (x, y, yaw)."""
        rgba, zbuf = self.render_raw(x, y, yaw)
        return rgb_of(rgba), self.depth_from_buffer(zbuf)

    def render_depth(self, x: float, y: float, yaw: float) -> np.ndarray:
        """Only the z-depth float32 [H, W] metres (skips the RGB copy)."""
        return self.depth_from_buffer(self.render_raw(x, y, yaw)[1])

    def render_raw(self, x: float, y: float, yaw: float) -> tuple[np.ndarray, np.ndarray]:
        """The renderer's own arrays: RGBA uint8 [H, W, 4] and depth buffer float32 [H, W]."""
        rgba, zbuf, _ = self._camera_image(x, y, yaw, segmentation=False)
        return rgba, zbuf

    def render_widths(self, x: float, y: float, yaw: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:  # fmt: skip
        """render() and, per pixel, the width in metres of the obstacle it shows (a
        column's diameter, a box's shorter side, a wall's length; 0: floor or sky), from
        the renderer's segmentation mask: the depth data set's labels for thin things."""
        rgba, zbuf, seg = self._camera_image(x, y, yaw, segmentation=True)
        bodies = self.world.widths
        table = np.zeros(max(bodies, default=0) + 2, np.float32)  # body id + 1 → width
        table[np.fromiter(bodies, np.int64) + 1] = np.fromiter(bodies.values(), np.float32)
        width = table[np.clip(seg + 1, 0, len(table) - 1)]  # −1 (sky) → 0, the floor → 0
        width[seg + 1 >= len(table)] = 0.0  # a body placed after the widths were taken
        return rgb_of(rgba), self.depth_from_buffer(zbuf), width

    def _camera_image(self, x: float, y: float, yaw: float, segmentation: bool):
        """(RGBA uint8 [H, W, 4], depth buffer float32 [H, W], body id per pixel int64
        [H, W] with −1 for none, or None without `segmentation`)."""
        cfg, z = self.config, self.config.altitude_m
        view = p.computeViewMatrix(
            [x, y, z],
            [x + math.cos(yaw), y + math.sin(yaw), z],
            [0, 0, 1],
            physicsClientId=self.world.client,
        )
        _, _, rgba, zbuf, seg = p.getCameraImage(
            cfg.width,
            cfg.height,
            view,
            self._proj,
            renderer=p.ER_TINY_RENDERER,
            flags=0 if segmentation else p.ER_NO_SEGMENTATION_MASK,
            physicsClientId=self.world.client,
            **self.world.lighting.kwargs(),
        )
        shape = (cfg.height, cfg.width)
        rgba = np.asarray(rgba, np.uint8).reshape(*shape, 4)
        zbuf = np.asarray(zbuf, np.float32).reshape(shape)
        return rgba, zbuf, np.asarray(seg, np.int64).reshape(shape) if segmentation else None

    def depth_from_buffer(self, zbuf: np.ndarray) -> np.ndarray:
        """OpenGL depth buffer → metric z-depth, float32 [H, W]."""
        return (self._fn / (self.config.far_m - self._f_minus_n * zbuf)).astype(np.float32)

    def close(self) -> None:
        if self._owns_world:
            self.world.close()
