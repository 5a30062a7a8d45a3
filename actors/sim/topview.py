"""A top-down map of the arena as an RGB array (the env's render_mode="rgb_array").

Drawn with numpy masks, no plotting library: it is cheap enough to call every step.
x (flight direction) runs left to right, y = +7.5 m is the top row.
"""

from __future__ import annotations

import numpy as np

from actors.sim.scenes import ARENA_LENGTH_M, HALF_WIDTH_M

PX_PER_M = 20
MARGIN_M = 1.0
FLOOR = (235, 235, 228)
OUTSIDE = (200, 200, 200)
COLUMN = (90, 90, 110)
WALL = (60, 60, 60)
GOAL = (40, 170, 60)
START = (60, 110, 220)
PATH = (220, 60, 40)


class TopView:
    def __init__(self, px_per_m: int = PX_PER_M):
        self.s = px_per_m
        self.w = int((ARENA_LENGTH_M + 2 * MARGIN_M) * px_per_m)
        self.h = int((2 * HALF_WIDTH_M + 2 * MARGIN_M) * px_per_m)
        u, v = np.meshgrid(np.arange(self.w), np.arange(self.h))
        self.mx = (u + 0.5) / self.s - MARGIN_M  # metres at each pixel centre [H, W]
        self.my = HALF_WIDTH_M + MARGIN_M - (v + 0.5) / self.s

    def draw(self, columns: np.ndarray, walls: np.ndarray, start, goal, path) -> np.ndarray:
        """columns [N,3] (x, y, r), walls [M,5], path [K,2] → uint8 [H, W, 3]."""
        img = np.empty((self.h, self.w, 3), np.uint8)
        img[:] = OUTSIDE
        inside = (self.mx >= 0) & (self.mx <= ARENA_LENGTH_M) & (np.abs(self.my) <= HALF_WIDTH_M)
        img[inside] = FLOOR
        self._disc(img, goal[0], goal[1], 1.0, GOAL)
        for x, y, r in columns:
            self._disc(img, x, y, r, COLUMN)
        for x0, y0, x1, y1, th in walls:
            for t in np.linspace(0.0, 1.0, max(2, int(np.hypot(x1 - x0, y1 - y0) * 4))):
                self._disc(img, x0 + t * (x1 - x0), y0 + t * (y1 - y0), th / 2 + 0.05, WALL)
        self._disc(img, start[0], start[1], 0.25, START)
        for x, y in np.asarray(path, dtype=float).reshape(-1, 2):
            u, v = int((x + MARGIN_M) * self.s), int((HALF_WIDTH_M + MARGIN_M - y) * self.s)
            img[max(v - 1, 0) : v + 1, max(u - 1, 0) : u + 1] = PATH
        return img

    def _disc(self, img: np.ndarray, x: float, y: float, r: float, colour) -> None:
        """Fill a disc, touching only its bounding box (cheap for small discs)."""
        u0, u1 = int((x - r + MARGIN_M) * self.s), int((x + r + MARGIN_M) * self.s) + 2
        v0 = int((HALF_WIDTH_M + MARGIN_M - y - r) * self.s)
        v1 = int((HALF_WIDTH_M + MARGIN_M - y + r) * self.s) + 2
        u0, v0 = max(u0, 0), max(v0, 0)
        if u1 <= u0 or v1 <= v0:
            return
        mx, my = self.mx[v0:v1, u0:u1], self.my[v0:v1, u0:u1]
        img[v0:v1, u0:u1][(mx - x) ** 2 + (my - y) ** 2 <= r * r] = colour
