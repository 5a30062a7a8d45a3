"""Scene layouts: where the columns and walls stand, where the UAV starts and the goal is.

The arena is the thesis's 15 m × 30 m rectangle (sec. 4.1 G), x ∈ [0, 30] along the flight
direction and y ∈ [−7.5, 7.5] across it. Side walls stand on y = ±7.5; the two short ends
are open, so flying past them is "out of bounds". The UAV starts near x = 2 and the goal
is near x = 28. Every layout is drawn from the generator passed in (the env's
`self.np_random`), so one seed gives one layout.
"""

from __future__ import annotations

import json
import math
import numbers
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from actors.sim.spec import ARENA_LENGTH_M, ARENA_WIDTH_M, HALF_WIDTH_M

WALL_THICKNESS_M = 0.2
START_X_M = 2.0
GOAL_X_M = 28.0
CLEAR_RADIUS_M = 2.0  # no column surface closer than this to the start or the goal
DEFAULT_DENSITY = 4.0  # columns per 100 m²: 18 columns in the 450 m² arena
SCENES = ("train", "random", "crowded", "horizontal", "dynamic", "thin")


@dataclass(frozen=True)
class Column:
    """A vertical cylinder; (vx, vy) m/s is non-zero only in the dynamic scene."""

    x: float
    y: float
    r: float
    vx: float = 0.0
    vy: float = 0.0


@dataclass(frozen=True)
class Wall:
    """A straight wall from (x0, y0) to (x1, y1), `thickness` metres thick."""

    x0: float
    y0: float
    x1: float
    y1: float
    thickness: float = WALL_THICKNESS_M


@dataclass(frozen=True)
class Layout:
    name: str
    columns: tuple[Column, ...]
    walls: tuple[Wall, ...]
    start: tuple[float, float, float]  # x, y, yaw (rad)
    goal: tuple[float, float]


SIDE_WALLS = (
    Wall(0.0, -HALF_WIDTH_M, ARENA_LENGTH_M, -HALF_WIDTH_M),
    Wall(0.0, HALF_WIDTH_M, ARENA_LENGTH_M, HALF_WIDTH_M),
)
COLUMN_RADII_M = (0.25, 0.3, 0.4, 0.5)  # a few sizes, so pooled bodies get reused
POLE_RADII_M = (0.05, 0.075, 0.1, 0.15, 0.2)  # scene-thin's poles (few sizes: pooled too)
BOX_SIDES_M = (0.5, 0.8, 1.0)  # scene-thin's boxes (≥ 0.5 m: wider than any pole)


class SceneError(ValueError):
    """A scene name, density or scene file that cannot be used; the message names it."""


def make_layout(scene: str, rng: np.random.Generator, density: float | None = None) -> Layout:
    """Draw a layout of the named scene from `rng`; `density` is columns per 100 m²."""
    if scene not in SCENES:
        raise SceneError(f"unknown scene {scene!r}; choose one of {', '.join(SCENES)}")
    dens = check_density(density)
    start, goal = _start_goal(rng)
    if scene == "train":
        return _train_layout(rng, dens, start, goal)
    if scene == "thin":
        return _thin_layout(rng, dens, start, goal)
    if scene == "crowded":
        columns = _grid_columns(rng, dens)
    elif scene == "horizontal":
        columns = _horizontal_columns(rng, dens)
    else:
        columns = _random_columns(rng, dens, start, goal, moving=scene == "dynamic")
    columns = tuple(c for c in columns if _clear_of(c, start, goal))
    return Layout(scene, columns, SIDE_WALLS, start, goal)


# The training scene mixes four layout families, so that a policy meets in training the
# kinds of structure the validation scenes hold (scattered columns, a grid, a barrier with
# a gap, and scene-horizontal's trap: a recess across the goal line with the way through
# at a side wall) without ever seeing a validation layout: validation seeds are disjoint
# (docs/EVALUATION.md) and the train families are drawn more widely. Shares: docs/SIMULATOR.md.
TRAIN_FAMILIES = (("walls", 0.35), ("grid", 0.15), ("barrier", 0.3), ("trap", 0.2))


def _train_layout(rng, dens, start, goal) -> Layout:
    u, family = rng.random(), TRAIN_FAMILIES[-1][0]
    for name, share in TRAIN_FAMILIES:
        if u < share:
            family = name
            break
        u -= share
    walls = SIDE_WALLS
    if family == "walls":
        walls = SIDE_WALLS + _train_walls(rng)
        columns = _random_columns(rng, dens, start, goal, moving=False)
        columns = [c for c in columns if not any(_column_hits_wall(c, w) for w in walls)]
    elif family == "grid":
        columns = _grid_columns(rng, dens * float(rng.uniform(0.7, 1.1)))
        columns = [c for c in columns if rng.random() > 0.15]  # a few holes
    elif family == "barrier":
        columns = _train_barrier_columns(rng, dens)
    else:
        columns = _train_trap_columns(rng, dens)
    columns = tuple(c for c in columns if _clear_of(c, start, goal))
    return Layout("train", columns, walls, start, goal)


def _train_barrier_columns(rng, dens) -> list[Column]:
    """A barrier across the arena (columns 0.9 m apart) with one gap 2.5–4.5 m wide
    anywhere, and in up to half the layouts (where it leaves the gap clear) a U-shaped
    recess that opens towards the start."""
    bx = float(rng.uniform(9.0, 19.0))
    gap_w = float(rng.uniform(2.5, 4.5))
    gap_c = float(rng.uniform(-HALF_WIDTH_M + gap_w / 2, HALF_WIDTH_M - gap_w / 2))
    pitch, r = 0.9, 0.3
    pocket = None
    if rng.random() < 0.5:
        pocket_c = float(rng.uniform(-4.5, 4.5))
        if abs(pocket_c - gap_c) > gap_w / 2 + 2.5:  # the recess must not swallow the gap
            pocket = (pocket_c, float(rng.uniform(1.5, 2.5)), float(rng.uniform(1.8, 3.0)))
    ys = np.arange(-HALF_WIDTH_M + 0.6, HALF_WIDTH_M - 0.4, pitch)
    in_pocket = (lambda y: abs(y - pocket[0]) < pocket[1]) if pocket else (lambda y: False)
    columns = [
        Column(bx, float(y), r) for y in ys if abs(y - gap_c) >= gap_w / 2 and not in_pocket(y)
    ]
    if pocket:
        pc, half, depth = pocket
        for d in np.arange(0.0, depth - 0.4, pitch):
            columns += [Column(bx + float(d), pc + s * half, r) for s in (-1.0, 1.0)]
        for y in np.arange(pc - half, pc + half + 0.01, pitch):
            columns.append(Column(bx + depth, float(y), r))
    scattered = _random_columns(rng, dens * 0.5, (START_X_M, 0.0, 0.0), (GOAL_X_M, 0.0), False)
    far = bx + (pocket[2] if pocket else 0.0) + 2.0
    return columns + [c for c in scattered if not (bx - 2.5 < c.x < far)]


def _thin_layout(rng, dens, start, goal) -> Layout:
    """What the validation scenes do not hold (issue 22): poles of 0.05–0.2 m radius where
    the columns would stand, 2–4 walls 1.5–3.5 m long at 20–70° to the flight direction,
    and 3–6 boxes (square or oblong, 0.5–1.6 m a side), none within 2 m of start or goal."""
    poles = [
        Column(c.x, c.y, float(rng.choice(POLE_RADII_M)))
        for c in _random_columns(rng, dens, start, goal, moving=False)
    ]
    pieces: list[Wall] = []
    for _ in range(int(rng.integers(2, 5))):  # oblique walls
        half = float(rng.uniform(0.75, 1.75))
        angle = float(rng.uniform(math.radians(20), math.radians(70)) * rng.choice((-1, 1)))
        pieces.append(_wall_at(rng, half, angle, WALL_THICKNESS_M))
    for _ in range(int(rng.integers(3, 7))):  # boxes: a wall as thick as it is long, or nearly
        side = float(rng.choice(BOX_SIDES_M))
        extra = float(rng.choice((0.02, 0.3, 0.6)))  # the footprint is (side + extra) × side
        pieces.append(_wall_at(rng, extra / 2, float(rng.uniform(0, math.pi)), side))
    walls = [w for w in pieces if _clear_wall(w, start, goal)]
    columns = tuple(
        c for c in poles if _clear_of(c, start, goal) and not any(_column_hits_wall(c, w) for w in walls)
    )  # fmt: skip
    return Layout("thin", columns, SIDE_WALLS + tuple(walls), start, goal)


def _wall_at(rng, half: float, angle: float, thickness: float) -> Wall:
    cx, cy = float(rng.uniform(6.0, 24.0)), float(rng.uniform(-5.5, 5.5))
    dx, dy = half * math.cos(angle), half * math.sin(angle)
    return Wall(cx - dx, cy - dy, cx + dx, cy + dy, thickness)


def _clear_wall(w: Wall, start, goal) -> bool:
    return all(
        point_segment_distance(px, py, w) - w.thickness / 2 >= CLEAR_RADIUS_M
        for px, py in (start[:2], goal)
    )


def check_density(density: float | None) -> float:
    """The density to use (columns per 100 m²); outside [0, 12] is a SceneError."""
    if density is None:
        return DEFAULT_DENSITY
    if not (isinstance(density, numbers.Real) and 0.0 <= density <= 12.0):  # NaN fails too
        raise SceneError(f"density {density!r} is outside [0, 12] columns per 100 m²")
    return float(density)


def _start_goal(rng: np.random.Generator) -> tuple[tuple[float, float, float], tuple[float, float]]:
    sy, gy = rng.uniform(-1.5, 1.5, size=2)
    yaw = rng.uniform(-math.pi / 12, math.pi / 12)
    return (START_X_M, float(sy), float(yaw)), (GOAL_X_M, float(gy))


def _count(dens: float) -> int:
    return round(dens * ARENA_LENGTH_M * ARENA_WIDTH_M / 100.0)


def _random_columns(rng, dens, start, goal, moving: bool) -> list[Column]:
    """Uniform positions by rejection: surfaces ≥ 1.2 m apart, so a gap is never a trap.

    Candidates are drawn in one batch (fast resets) and accepted greedily in order.
    """
    want = _count(dens)
    if want == 0:
        return []
    n = want * 30
    r = np.asarray(COLUMN_RADII_M)[rng.integers(0, len(COLUMN_RADII_M), size=n)]
    x = rng.uniform(START_X_M + 1.0, GOAL_X_M - 1.0, size=n)
    y = rng.uniform(-HALF_WIDTH_M + 1.0, HALF_WIDTH_M - 1.0, size=n)
    v = rng.uniform(-0.25, 0.25, size=(n, 2)) if moving else np.zeros((n, 2))
    clear = np.ones(n, bool)
    for px, py in (start[:2], goal):
        clear &= np.hypot(x - px, y - py) - r >= CLEAR_RADIUS_M
    kept: list[Column] = []
    xs, ys, rs, vs = x.tolist(), y.tolist(), r.tolist(), v.tolist()  # plain floats: fast loop
    for i in np.flatnonzero(clear).tolist():
        c = Column(xs[i], ys[i], rs[i], vs[i][0], vs[i][1])
        if all(_gap(c, o) >= 1.2 for o in kept):
            kept.append(c)
            if len(kept) == want:
                break
    return kept


def _grid_columns(rng, dens) -> list[Column]:
    """A regular, neat grid (scene-crowded): spacing √(25/density) m, 2.5 m at the default,
    so the corridors between columns are narrow (1.9 m surface to surface)."""
    spacing = math.sqrt(25.0 / max(dens, 0.5))
    ox, oy = rng.uniform(0.0, spacing, size=2)
    xs = np.arange(START_X_M + 1.5 + ox * 0.5, GOAL_X_M - 1.0, spacing)
    ys = np.arange(-HALF_WIDTH_M + 1.2 + oy * 0.5, HALF_WIDTH_M - 1.0, spacing)
    return [Column(float(x), float(y), 0.3) for x in xs for y in ys] if dens > 0 else []


def _train_trap_columns(rng, dens) -> list[Column]:
    """scene-horizontal's trap drawn widely: a barrier of columns 0.9 m apart across the
    arena at x = bx ∈ [9, 19], a U-shaped recess 3–5 m wide and 1.8–3.2 m deep opening
    towards the start, centred within 1.5 m of the goal line (so flying at the goal leads
    in), and the one way through a 2.5–4 m gap at a side wall (random side)."""
    return _recess_barrier(
        rng,
        dens,
        bx=float(rng.uniform(9.0, 19.0)),
        centre=float(rng.uniform(-1.5, 1.5)),
        half=float(rng.uniform(1.5, 2.5)),
        depth=float(rng.uniform(1.8, 3.2)),
        gap_w=float(rng.uniform(2.5, 4.0)),
    )


def _recess_barrier(rng, dens, bx, centre, half, depth, gap_w) -> list[Column]:
    """A barrier at x = bx with a recess (`centre` ± `half`, `depth` deep) and a gap
    `gap_w` wide at one side wall; scattered columns away from it."""
    gap_side = 1.0 if rng.random() < 0.5 else -1.0
    pitch, r = 0.9, 0.3
    ys = np.arange(-HALF_WIDTH_M + 0.6, HALF_WIDTH_M - 0.4, pitch)
    barrier = [
        Column(bx, float(y), r)
        for y in ys
        if abs(y - centre) >= half and not gap_side * y > HALF_WIDTH_M - gap_w
    ]
    sides = [
        Column(bx + float(d), centre + s * half, r)
        for d in np.arange(0.0, depth - 0.4, pitch)
        for s in (-1.0, 1.0)
    ]
    back = [
        Column(bx + depth, float(y), r)
        for y in np.arange(centre - half, centre + half + 0.01, pitch)
    ]
    scattered = _random_columns(rng, dens * 0.5, (START_X_M, 0.0, 0.0), (GOAL_X_M, 0.0), False)
    scattered = [c for c in scattered if not (bx - 2.5 < c.x < bx + depth + 2.0)]
    return barrier + sides + back + scattered


def _horizontal_columns(rng, dens) -> list[Column]:
    """A concentrated barrier across the arena with a U-shaped recess facing the start.

    Columns 0.9 m apart (0.3 m gaps: impassable) span the arena at x = bx except a 3 m gap
    at one wall (random side). Across the middle (|y| < 2 m) the barrier is set back
    2.7 m, forming a pocket that opens towards the start: flying straight at the goal
    leads into it, a local minimum (thesis sec. 4.2). Scattered columns fill the rest.
    """
    bx = float(rng.uniform(12.0, 16.0))
    return _recess_barrier(rng, dens, bx, centre=0.0, half=2.0, depth=2.7, gap_w=3.0)


def _train_walls(rng) -> tuple[Wall, ...]:
    """Two staggered partial walls (fig. 4.13 has walls inside the arena as well)."""
    x1, x2 = rng.uniform(9.0, 12.0), rng.uniform(18.0, 21.0)
    side = 1.0 if rng.random() < 0.5 else -1.0
    return (
        Wall(float(x1), side * HALF_WIDTH_M, float(x1), side * 3.0),
        Wall(float(x2), -side * HALF_WIDTH_M, float(x2), -side * 3.0),
    )


def _gap(a: Column, b: Column) -> float:
    return math.hypot(a.x - b.x, a.y - b.y) - a.r - b.r


def _clear_of(c: Column, start, goal) -> bool:
    return all(
        math.hypot(c.x - px, c.y - py) - c.r >= CLEAR_RADIUS_M for px, py in (start[:2], goal)
    )


def _column_hits_wall(c: Column, w: Wall) -> bool:
    return point_segment_distance(c.x, c.y, w) < c.r + w.thickness / 2 + 1.0


def point_segment_distance(px: float, py: float, w: Wall) -> float:
    dx, dy = w.x1 - w.x0, w.y1 - w.y0
    t = ((px - w.x0) * dx + (py - w.y0) * dy) / max(dx * dx + dy * dy, 1e-12)
    t = min(max(t, 0.0), 1.0)
    return math.hypot(px - (w.x0 + t * dx), py - (w.y0 + t * dy))


# ---- user scene files ----------------------------------------------------------------
_FILE_KEYS = {"name", "start", "goal", "columns", "walls"}


def load_scene_file(path: str | Path) -> Layout:
    """A layout a user wrote as JSON (format in docs/SIMULATOR.md; example actors/sim/scenes/).

    Raises SceneError naming the file and the bad entry; never returns a half-read scene.
    """
    path = Path(path)
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except OSError as e:
        raise SceneError(f"scene file {str(path)!r} cannot be read: {e.strerror}") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise SceneError(f"scene file {str(path)!r} is not valid JSON: {e}") from None
    try:
        return _layout_from_doc(doc, default_name=path.stem)
    except SceneError as e:
        raise SceneError(f"scene file {str(path)!r}: {e}") from None


def _layout_from_doc(doc: object, default_name: str) -> Layout:
    if not isinstance(doc, dict):
        raise SceneError("the top level must be a JSON object")
    unknown = sorted(set(doc) - _FILE_KEYS)
    if unknown:
        raise SceneError(f"unknown key {unknown[0]!r}; allowed: {', '.join(sorted(_FILE_KEYS))}")
    for key in ("start", "goal"):
        if key not in doc:
            raise SceneError(f"missing key {key!r}")
    sx, sy, syaw = _numbers(doc["start"], 3, "start [x, y, yaw]")
    gx, gy = _numbers(doc["goal"], 2, "goal [x, y]")
    columns = tuple(_column(c, i) for i, c in enumerate(_list(doc, "columns")))
    walls = tuple(
        Wall(*_numbers(w, 4, f"walls[{i}] [x0, y0, x1, y1]"))
        for i, w in enumerate(_list(doc, "walls"))
    )
    for label, (x, y) in (("start", (sx, sy)), ("goal", (gx, gy))):
        _inside_arena(x, y, label, margin=0.5)
        for i, c in enumerate(columns):
            if math.hypot(c.x - x, c.y - y) - c.r < 0.5:  # would collide at once
                raise SceneError(f"columns[{i}] at ({c.x}, {c.y}) is within 0.5 m of the {label}")
    name = doc.get("name", default_name)
    if not isinstance(name, str):
        raise SceneError(f"name must be a string, got {name!r}")
    return Layout(name, columns, SIDE_WALLS + walls, (sx, sy, syaw), (gx, gy))


def _list(doc: dict, key: str) -> list:
    value = doc.get(key, [])
    if not isinstance(value, list):
        raise SceneError(f"{key!r} must be a list, got {value!r}")
    return value


def _numbers(value: object, n: int, what: str) -> tuple[float, ...]:
    ok = isinstance(value, list) and len(value) == n
    ok = ok and all(isinstance(v, int | float) and not isinstance(v, bool) for v in value)
    if not ok or not all(math.isfinite(v) for v in value):
        raise SceneError(f"{what} must be {n} finite numbers, got {value!r}")
    return tuple(float(v) for v in value)


def _column(value: object, i: int) -> Column:
    """A column as [x, y, r] or [x, y, r, vx, vy] (moving, m/s)."""
    n = len(value) if isinstance(value, list) else 0
    x, y, r, *v = _numbers(value, 5 if n == 5 else 3, f"columns[{i}] [x, y, r(, vx, vy)]")
    if not 0.05 <= r <= 3.0:
        raise SceneError(f"columns[{i}] radius {r} is outside [0.05, 3] m")
    _inside_arena(x, y, f"columns[{i}]", margin=0.0)
    return Column(x, y, r, *v)


def _inside_arena(x: float, y: float, label: str, margin: float) -> None:
    if not (margin <= x <= ARENA_LENGTH_M - margin and abs(y) <= HALF_WIDTH_M - margin):
        raise SceneError(
            f"{label} ({x}, {y}) is outside the arena x ∈ [{margin}, {ARENA_LENGTH_M - margin}],"
            f" |y| ≤ {HALF_WIDTH_M - margin}"
        )
