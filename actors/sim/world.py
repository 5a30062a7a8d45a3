"""The PyBullet world: one p.DIRECT client holding the floor and a pool of bodies.

Only the renderer uses PyBullet (collision is 2-D geometry in `actors.sim.env`), so bodies
are visual-only. A reset must be fast (≤ 10 ms), so bodies are never destroyed: a pool
keyed by shape and size hands out a body per obstacle, creating one only the first time a
size is needed, and parks the unused ones far below the floor.
"""

from __future__ import annotations

import math
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pybullet as p

from actors.sim import textures
from actors.sim.scenes import ARENA_LENGTH_M, ARENA_WIDTH_M, Column, Layout, Wall

COLUMN_HEIGHT_M = 3.0
WALL_HEIGHT_M = 2.5
TEXTURE_TILE_M = 2.0  # one texture repeat per 2 m of surface
CYLINDER_SEGMENTS = 16
_PARK = (0.0, 0.0, -500.0)  # parked bodies: far below the floor, outside every view


@dataclass(frozen=True)
class Lighting:
    """getCameraImage light arguments (TinyRenderer's single directional light)."""

    direction: tuple[float, float, float] = (0.4, 0.3, 1.0)
    color: tuple[float, float, float] = (1.0, 1.0, 1.0)
    ambient: float = 0.6
    diffuse: float = 0.5
    specular: float = 0.05

    def kwargs(self) -> dict:
        return {
            "lightDirection": list(self.direction),
            "lightColor": list(self.color),
            "lightAmbientCoeff": self.ambient,
            "lightDiffuseCoeff": self.diffuse,
            "lightSpecularCoeff": self.specular,
            "shadow": 0,
        }


def random_lighting(rng: np.random.Generator) -> Lighting:
    """Sun from a random azimuth and elevation, random strength and a slight tint."""
    az, el = rng.uniform(0, 2 * math.pi), rng.uniform(math.radians(25), math.radians(75))
    direction = (math.cos(az) * math.cos(el), math.sin(az) * math.cos(el), math.sin(el))
    tint = tuple(float(c) for c in rng.uniform(0.85, 1.0, size=3))
    return Lighting(
        direction, tint, *(float(v) for v in rng.uniform((0.35, 0.3, 0.0), (0.8, 0.7, 0.2)))
    )


def _box_mesh(hx: float, hy: float, hz: float) -> dict:
    """A box as 5 quads (no bottom) with UVs tiled every TEXTURE_TILE_M. Centred at 0."""
    faces = [  # (corner, edge u, edge v, normal)
        ((-hx, -hy, -hz), (2 * hx, 0, 0), (0, 0, 2 * hz), (0, -1, 0)),
        ((hx, hy, -hz), (-2 * hx, 0, 0), (0, 0, 2 * hz), (0, 1, 0)),
        ((hx, -hy, -hz), (0, 2 * hy, 0), (0, 0, 2 * hz), (1, 0, 0)),
        ((-hx, hy, -hz), (0, -2 * hy, 0), (0, 0, 2 * hz), (-1, 0, 0)),
        ((-hx, -hy, hz), (2 * hx, 0, 0), (0, 2 * hy, 0), (0, 0, 1)),
    ]
    return _quads(faces)


def _quads(faces) -> dict:
    verts, uvs, normals, idx = [], [], [], []
    for corner, eu, ev, n in faces:
        c, u, v = np.array(corner), np.array(eu), np.array(ev)
        su, sv = np.linalg.norm(u) / TEXTURE_TILE_M, np.linalg.norm(v) / TEXTURE_TILE_M
        base = len(verts)
        verts += [c, c + u, c + u + v, c + v]
        uvs += [(0, 0), (su, 0), (su, sv), (0, sv)]
        normals += [n] * 4
        idx += [base, base + 1, base + 2, base, base + 2, base + 3]
    return {
        "vertices": [list(map(float, v)) for v in verts],
        "uvs": uvs,
        "normals": normals,
        "indices": idx,
    }


def _cylinder_mesh(r: float, h: float) -> dict:
    """Side of a vertical cylinder (the top is never in view from 1 m altitude)."""
    n = CYLINDER_SEGMENTS
    around = round(2 * math.pi * r / TEXTURE_TILE_M * 2) / 2 or 0.5  # whole half-repeats
    verts, uvs, normals, idx = [], [], [], []
    for k in range(n + 1):
        a = 2 * math.pi * k / n
        ca, sa = math.cos(a), math.sin(a)
        verts += [[r * ca, r * sa, -h / 2], [r * ca, r * sa, h / 2]]
        uvs += [(around * k / n, 0.0), (around * k / n, h / TEXTURE_TILE_M)]
        normals += [[ca, sa, 0.0]] * 2
    for k in range(n):
        a, b, c, d = 2 * k, 2 * k + 2, 2 * k + 3, 2 * k + 1
        idx += [a, b, c, a, c, d]
    return {"vertices": verts, "uvs": uvs, "normals": normals, "indices": idx}


def obstacle_width(w: Wall) -> float:
    """How wide a wall body looks across: its footprint's shorter side for a box
    (scene-thin's boxes are walls as thick as they are long, or nearly), else its length."""
    length = math.hypot(w.x1 - w.x0, w.y1 - w.y0) + w.thickness
    return min(length, w.thickness) if w.thickness >= 0.3 else length


class World:
    """The rendered scene. `place(layout, rng)` moves pooled bodies; nothing is rebuilt."""

    def __init__(self, texture_seed: int | None = None):
        self.client = p.connect(p.DIRECT)
        self._tmp = Path(tempfile.mkdtemp(prefix="oda-textures-"))
        bank = textures.make_bank(texture_seed, self._tmp)
        self._tex = {
            s: [p.loadTexture(str(f), physicsClientId=self.client) for f in fs]
            for s, fs in bank.items()
        }
        shutil.rmtree(self._tmp, ignore_errors=True)  # loaded into the client; files not needed
        self._pool: dict[tuple, list[int]] = {}
        self._in_use: list[tuple[tuple, int]] = []
        self.column_bodies: list[int] = []  # layout.columns[i] → body, for moving columns
        self.widths: dict[int, float] = {}  # body → obstacle width, m (depth labels)
        self.lighting = Lighting()
        self.floor = self._body(
            _box_mesh(ARENA_LENGTH_M / 2 + 5, ARENA_WIDTH_M / 2 + 5, 0.005), "floor"
        )
        p.resetBasePositionAndOrientation(
            self.floor, [ARENA_LENGTH_M / 2, 0, -0.005], [0, 0, 0, 1], physicsClientId=self.client
        )

    def _body(self, mesh: dict, surface: str) -> int:
        vis = p.createVisualShape(p.GEOM_MESH, physicsClientId=self.client, **mesh)
        body = p.createMultiBody(0, -1, vis, _PARK, physicsClientId=self.client)
        p.changeVisualShape(
            body,
            -1,
            textureUniqueId=self._tex[surface][0],
            rgbaColor=[1, 1, 1, 1],
            physicsClientId=self.client,
        )
        return body

    def _acquire(self, key: tuple) -> int:
        free = self._pool.setdefault(key, [])
        if free:
            body = free.pop()
        elif key[0] == "column":
            body = self._body(_cylinder_mesh(key[1], COLUMN_HEIGHT_M), "column")
        else:
            body = self._body(_box_mesh(key[1] / 2, key[2] / 2, WALL_HEIGHT_M / 2), "wall")
        self._in_use.append((key, body))
        return body

    def place(self, layout: Layout, rng: np.random.Generator | None = None) -> None:
        """Show `layout`; with `rng`, also draw textures and lighting for this episode."""
        before = {b for _, b in self._in_use}
        for key, body in self._in_use:  # return everything, then hand bodies out again
            self._pool[key].append(body)
        self._in_use = []
        self.column_bodies = [self._place_column(c) for c in layout.columns]
        wall_bodies = [self._place_wall(w) for w in layout.walls]
        self.widths = {b: 2 * c.r for b, c in zip(self.column_bodies, layout.columns, strict=True)}
        self.widths |= {
            b: obstacle_width(w) for b, w in zip(wall_bodies, layout.walls, strict=True)
        }
        for body in before - {b for _, b in self._in_use}:  # shown last time, not now
            self._move(body, _PARK, 0.0)
        if rng is not None:
            self._dress(rng, wall_bodies)

    def _place_column(self, c: Column) -> int:
        body = self._acquire(("column", round(c.r, 3)))
        self._move(body, (c.x, c.y, COLUMN_HEIGHT_M / 2), 0.0)
        return body

    def _place_wall(self, w: Wall) -> int:
        length = math.hypot(w.x1 - w.x0, w.y1 - w.y0) + w.thickness  # square ends overlap
        body = self._acquire(("wall", round(length, 3), round(w.thickness, 3)))
        yaw = math.atan2(w.y1 - w.y0, w.x1 - w.x0)
        self._move(body, ((w.x0 + w.x1) / 2, (w.y0 + w.y1) / 2, WALL_HEIGHT_M / 2), yaw)
        return body

    def _dress(self, rng: np.random.Generator, wall_bodies: list[int]) -> None:
        """Per-episode appearance: a texture from each body's bank, and the lighting."""
        pick = [("floor", self.floor)] + [("wall", b) for b in wall_bodies]
        pick += [("column", b) for b in self.column_bodies]
        choices = rng.integers(0, textures.BANK_SIZE, size=len(pick))
        for (surface, body), k in zip(pick, choices, strict=True):
            p.changeVisualShape(
                body, -1, textureUniqueId=self._tex[surface][int(k)], physicsClientId=self.client
            )
        self.lighting = random_lighting(rng)

    def move_column(self, i: int, x: float, y: float) -> None:
        self._move(self.column_bodies[i], (x, y, COLUMN_HEIGHT_M / 2), 0.0)

    def _move(self, body: int, pos, yaw: float) -> None:
        orn = (0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2))
        p.resetBasePositionAndOrientation(body, pos, orn, physicsClientId=self.client)

    @property
    def body_count(self) -> int:
        return len(self._in_use) + sum(len(v) for v in self._pool.values())

    def close(self) -> None:
        if self.client >= 0:
            p.disconnect(physicsClientId=self.client)
            self.client = -1
