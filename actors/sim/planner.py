"""A planner on the simulator's true layout: the privileged teacher's eyes (never evaluation's).

It reads what no evaluation flight may: the columns and walls of the env itself
(`UavNavEnv.columns`, `.walls`), the true pose and the goal. Two parts:

- **Cost to go.** A grid of `cell_m` cells over the arena; a cell is passable when its
  centre is further than the 0.5 m collision clearance (table 4.2) plus `margin_m` from
  every surface, and inside the arena by `margin_m` (its two short ends are open: leaving
  there ends a flight). Every passable cell gets the length of the shortest 8-connected
  route from it to the goal's cell (a wavefront, Bellman–Ford sweeps until nothing
  changes: exact), a metre costing up to `near_cost` more within `near_m` of a surface,
  so routes keep to the middle of corridors. The route from anywhere is the steepest
  descent of this field, and each cell keeps the direction of its first move along it.
- **Action.** Every sequence of `horizon_steps` yaw-rate actions is flown from the true
  pose along the exact arcs (`actors.sim.geometry`, SPEED_MPS, DT_S, 5 cm samples); a
  sequence is safe when every sample keeps `clearance_m` from every surface. Among the
  safe ones (those that end with a way out — a full-turn circle or `straight_m` straight
  on, clear of every surface — when any do) the one with the lowest
  cost to go at its end (bilinear between cell centres) plus `turn_cost_m` per radian between its end heading and the
  route's direction there (a heading change of Δψ costs about R·Δψ of extra flight at
  the 0.64 m turning radius) gives the first action. A safe sequence that enters the goal
  circle wins outright, the shortest first. With no safe sequence, the one with the
  largest clearance.

Moving columns (scene-dynamic) are checked where they are now; the training scene has none.
"""

from __future__ import annotations

import functools
import itertools
import math
from dataclasses import dataclass

import numpy as np

from actors.sim.geometry import arc_samples, column_clearance, wall_clearance
from actors.sim.spec import (
    ARENA_LENGTH_M,
    CLEARANCE_M,
    DT_S,
    GOAL_RADIUS_M,
    HALF_WIDTH_M,
    SAMPLES_PER_STEP,
    SPEED_MPS,
    YAW_RATES,
)

LOITER_RADIUS_M = SPEED_MPS / max(abs(w) for w in YAW_RATES)  # 0.64 m at the full turn
SOFT_COST = 3.0  # per-metre factor of a cell within margin_m of the clearance (see cost_to_go)
_MOVES = tuple((di, dj) for di in (-1, 0, 1) for dj in (-1, 0, 1) if (di, dj) != (0, 0))
# with the knight's moves: routes at most 3.5 % longer than the straight line at any
# heading (the worst near 14°), against up to 8 % (at 22.5°) with the 8 neighbours alone
_MOVES16 = _MOVES + tuple(
    (a, b) for a in (-2, -1, 1, 2) for b in (-2, -1, 1, 2) if abs(a) != abs(b)
)


@dataclass(frozen=True)
class PlannerConfig:
    """The grid, the route's costs and the look-ahead."""

    cell_m: float = 0.2
    """Grid resolution (scene-crowded's 1.9 m corridors: 9 cells)."""
    margin_m: float = 0.2
    """A cell is passable when its centre keeps CLEARANCE_M + this from every surface."""
    near_m: float = 1.0
    """Within this of a surface, a metre of route costs more..."""
    near_cost: float = 1.0
    """...up to this much more (linear in the distance)."""
    horizon_steps: int = 3
    """Steps of look-ahead (125 sequences, 1.5 m)."""
    clearance_m: float = CLEARANCE_M + 0.1
    """A sequence is safe when every sample keeps this from every surface."""
    straight_m: float = 2.0
    """A way out straight on must be clear (CLEARANCE_M + 0.05) this far."""
    turn_cost_m: float = LOITER_RADIUS_M
    """Metres of cost per radian between a sequence's end heading and the route there."""
    moves: int = 8
    """The wavefront's moves: 8 neighbours, or 16 (with the knight's: truer lengths)."""


@dataclass
class Obstacles:
    """The true layout as arrays: columns (x, y, r) [N, 3], walls (x0, y0, x1, y1, t) [M, 5]."""

    columns: np.ndarray
    walls: np.ndarray

    def clearance(self, points: np.ndarray) -> np.ndarray:
        """[K] distance from each point [K, 2] to the nearest surface."""
        cols = column_clearance(points, self.columns[:, :2], self.columns[:, 2])
        return np.minimum(cols, wall_clearance(points, self.walls))


def cost_to_go(
    obstacles: Obstacles, goal_xy, cfg: PlannerConfig = PlannerConfig()
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The wavefront from the goal: (cost [I, J] metres to the goal, inf where it cannot be
    reached; heading [I, J] of each cell's first move along its route, radians; clearance
    [I, J] of each cell's centre). Cell (i, j) is centred at ((i + ½)·cell, −7.5 + (j + ½)·cell)."""
    c = cfg.cell_m
    xs = (np.arange(math.ceil(ARENA_LENGTH_M / c)) + 0.5) * c
    ys = -HALF_WIDTH_M + (np.arange(math.ceil(2 * HALF_WIDTH_M / c)) + 0.5) * c
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    clear = obstacles.clearance(np.stack([gx.ravel(), gy.ravel()], 1)).reshape(gx.shape)
    inside = np.minimum(np.minimum(gx, ARENA_LENGTH_M - gx), HALF_WIDTH_M - np.abs(gy))
    passable = (clear > CLEARANCE_M + cfg.margin_m) & (inside > cfg.margin_m)
    per_m = 1.0 + cfg.near_cost * np.clip(1.0 - (clear - CLEARANCE_M) / cfg.near_m, 0.0, 1.0)
    gi, gj = _cell(goal_xy, c, gx.shape)
    passable[gi, gj] = True
    cost = np.full(gx.shape, np.inf)
    cost[gi, gj] = 0.0
    steps = {m: c * math.hypot(*m) for m in (_MOVES16 if cfg.moves == 16 else _MOVES)}
    cost = _wavefront(cost, per_m, passable, steps)
    # Cells too near a surface to route through, yet not a collision, lead back out at
    # SOFT_COST× the price, so the cost to go is defined wherever the UAV can be.
    soft = (clear > CLEARANCE_M) & ~passable
    cost = _wavefront(cost, per_m * SOFT_COST, soft, steps)
    heading = np.zeros(gx.shape)
    lowest = np.full(gx.shape, np.inf)
    for m in _MOVES:  # the first move of each cell's route: its cheapest neighbour
        there = _shifted(cost, (-m[0], -m[1])) + steps[m]
        better = there < lowest
        lowest[better] = there[better]
        heading[better] = math.atan2(m[1], m[0])
    return cost, heading, clear


def _wavefront(cost: np.ndarray, per_m: np.ndarray, free: np.ndarray, steps: dict) -> np.ndarray:
    """Bellman–Ford sweeps: each `free` cell takes its cheapest neighbour's cost plus the
    move's length times its own `per_m`, until nothing changes (exact shortest routes).
    The neighbours are views into one inf-padded copy per sweep (no array per move)."""
    pad = max(max(abs(di), abs(dj)) for di, dj in steps)
    h, w = cost.shape
    price = {m: np.where(free, length * per_m, np.inf) for m, length in steps.items()}
    padded = np.full((h + 2 * pad, w + 2 * pad), np.inf)
    while True:
        padded[pad : pad + h, pad : pad + w] = cost
        best = cost.copy()
        for (di, dj), p in price.items():  # entered from the neighbour at −(di, dj)
            via = padded[pad - di : pad - di + h, pad - dj : pad - dj + w] + p
            np.minimum(best, via, out=best)
        if np.array_equal(best, cost):
            return cost
        cost = best


def _shifted(a: np.ndarray, move: tuple[int, int]) -> np.ndarray:
    """out[i, j] = a[i − di, j − dj] (inf beyond the edge)."""
    di, dj = move
    out = np.full_like(a, np.inf)
    h, w = a.shape
    out[max(di, 0) : h + min(di, 0), max(dj, 0) : w + min(dj, 0)] = a[
        max(-di, 0) : h + min(-di, 0), max(-dj, 0) : w + min(-dj, 0)
    ]
    return out


def _cell(xy, cell_m: float, shape: tuple[int, int]) -> tuple[int, int]:
    i = int(np.clip(math.floor(xy[0] / cell_m), 0, shape[0] - 1))
    j = int(np.clip(math.floor((xy[1] + HALF_WIDTH_M) / cell_m), 0, shape[1] - 1))
    return i, j


@functools.cache  # the same for every layout: flown once per process (5 ms for 3 steps)
def sequences(steps: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every `steps`-action sequence flown from the origin, heading 0: (first actions [S],
    samples [S, steps·SAMPLES_PER_STEP, 3] (x, y, yaw), samples taken up to each step's end
    [S, steps] as an index), in lexicographic order."""
    seqs = list(itertools.product(range(len(YAW_RATES)), repeat=steps))
    paths = []
    for seq in seqs:
        pose, samples = (0.0, 0.0, 0.0), []
        for a in seq:
            arc = arc_samples(*pose, SPEED_MPS, YAW_RATES[a], DT_S, SAMPLES_PER_STEP)
            samples.append(arc[1:])
            pose = tuple(arc[-1])
        paths.append(np.concatenate(samples))
    firsts, paths = np.array([s[0] for s in seqs]), np.stack(paths)
    firsts.flags.writeable = paths.flags.writeable = False  # shared by every planner
    ends = np.arange(1, steps + 1) * SAMPLES_PER_STEP - 1
    return firsts, paths, np.broadcast_to(ends, (len(seqs), steps))


class LayoutPlanner:
    """Plans on one true layout; `action(pose)` is the yaw-rate action to fly from pose."""

    def __init__(self, obstacles: Obstacles, goal_xy, cfg: PlannerConfig = PlannerConfig()):
        self.obstacles, self.goal, self.cfg = obstacles, np.asarray(goal_xy, float), cfg
        self.cost, self.heading, self.clear = cost_to_go(obstacles, self.goal, cfg)
        self.firsts, self._local, self._ends = sequences(cfg.horizon_steps)

    def route_cost(self, xy: np.ndarray) -> np.ndarray:
        """[K] cost to go at points [K, 2]: bilinear between the four nearest cell centres
        where all four have a route, else the holding cell's (inf outside the arena)."""
        c, h = self.cfg.cell_m, self.cost.shape[0]
        u, v = xy[:, 0] / c - 0.5, (xy[:, 1] + HALF_WIDTH_M) / c - 0.5
        i0, j0 = np.floor(u).astype(int), np.floor(v).astype(int)
        fu, fv = u - i0, v - j0
        corners = np.stack([self._cost_at(i0 + di, j0 + dj) for di in (0, 1) for dj in (0, 1)])
        routed = np.isfinite(corners).all(axis=0)  # [K]
        corners = np.where(np.isfinite(corners), corners, 0.0)  # [4, K]: (0,0) (0,1) (1,0) (1,1)
        bilinear = (
            corners[0] * (1 - fu) * (1 - fv) + corners[1] * (1 - fu) * fv
            + corners[2] * fu * (1 - fv) + corners[3] * fu * fv
        )  # fmt: skip
        holding = self._cost_at(np.floor(xy[:, 0] / c).astype(int), np.floor((xy[:, 1] + HALF_WIDTH_M) / c).astype(int))  # fmt: skip
        inside = (xy[:, 0] >= 0) & (xy[:, 0] <= h * c) & (np.abs(xy[:, 1]) <= HALF_WIDTH_M)
        return np.where(inside & routed, bilinear, holding)

    def _cost_at(self, i: np.ndarray, j: np.ndarray) -> np.ndarray:
        ok = (i >= 0) & (i < self.cost.shape[0]) & (j >= 0) & (j < self.cost.shape[1])
        out = np.full(len(i), np.inf)
        out[ok] = self.cost[i[ok], j[ok]]
        return out

    def _route_heading(self, xy: np.ndarray) -> np.ndarray:
        c = self.cfg.cell_m
        i = np.clip(np.floor(xy[:, 0] / c).astype(int), 0, self.cost.shape[0] - 1)
        j = np.clip(np.floor((xy[:, 1] + HALF_WIDTH_M) / c).astype(int), 0, self.cost.shape[1] - 1)
        return self.heading[i, j]

    def paths_from(self, pose) -> np.ndarray:
        """Every sequence's samples from `pose` in the arena's frame. [S, K, 3]"""
        x, y, yaw = pose
        c, s = math.cos(yaw), math.sin(yaw)
        lx, ly = self._local[..., 0], self._local[..., 1]
        return np.stack([x + c * lx - s * ly, y + s * lx + c * ly, self._local[..., 2] + yaw], -1)

    def action(self, pose) -> int:
        """The first action of the best safe sequence from pose (x, y, yaw) (module docstring)."""
        cfg = self.cfg
        paths = self.paths_from(pose)  # [S, K, 3]
        n_seq, n_samples = paths.shape[:2]
        clear = self.obstacles.clearance(paths[..., :2].reshape(-1, 2)).reshape(n_seq, n_samples)
        x, y = paths[..., 0], paths[..., 1]
        inside = (x >= 0) & (x <= ARENA_LENGTH_M) & (np.abs(y) <= HALF_WIDTH_M)
        clear = np.where(inside, clear, -np.inf)
        # safe up to each step's end: the running minimum of the clearance
        safe_upto = np.minimum.accumulate(clear, axis=1)[np.arange(n_seq)[:, None], self._ends]
        to_goal = np.hypot(x - self.goal[0], y - self.goal[1])  # [S, K]
        for k in range(cfg.horizon_steps):  # onto the goal, the fewest steps first
            nearest = to_goal[:, : self._ends[0, k] + 1].min(axis=1)
            hits = (nearest <= GOAL_RADIUS_M) & (safe_upto[:, k] > cfg.clearance_m)
            if hits.any():  # of those, the one that comes nearest the goal
                return int(self.firsts[np.argmin(np.where(hits, nearest, np.inf))])
        safe = safe_upto[:, -1] > cfg.clearance_m
        if not safe.any():
            return int(self.firsts[np.argmax(safe_upto[:, -1])])
        ends = paths[:, -1]  # [S, 3]
        way_out = self._ways_out(ends)
        pick = safe & way_out if (safe & way_out).any() else safe
        turn = np.abs(np.remainder(ends[:, 2] - self._route_heading(ends[:, :2]) + math.pi, math.tau) - math.pi)  # fmt: skip
        score = self.route_cost(ends[:, :2]) + cfg.turn_cost_m * turn
        score = np.where(pick, score, np.inf)
        if not np.isfinite(score).any():  # no safe end has a route: the clearest sequence
            return int(self.firsts[np.argmax(np.where(pick, safe_upto[:, -1], -np.inf))])
        return int(self.firsts[np.argmin(score)])

    def _ways_out(self, ends: np.ndarray) -> np.ndarray:
        """[S] bool: a full-turn circle clear by the clearance, or a clear straight on."""
        x, y, yaw = ends[:, 0], ends[:, 1], ends[:, 2]
        c, s = np.cos(yaw), np.sin(yaw)
        ok = np.zeros(len(ends), bool)
        angles = np.linspace(0.0, math.tau, 24, endpoint=False)
        for side in (1.0, -1.0):
            cx, cy = x - side * LOITER_RADIUS_M * s, y + side * LOITER_RADIUS_M * c
            ring = np.stack(
                [
                    (cx[:, None] + LOITER_RADIUS_M * np.cos(angles)).ravel(),
                    (cy[:, None] + LOITER_RADIUS_M * np.sin(angles)).ravel(),
                ],
                1,
            )
            ok |= self._clear_all(ring, len(ends), self.cfg.clearance_m)
        along = np.linspace(0.0, self.cfg.straight_m, 21)
        line = np.stack(
            [(x[:, None] + along * c[:, None]).ravel(), (y[:, None] + along * s[:, None]).ravel()],
            1,
        )
        return ok | self._clear_all(line, len(ends), CLEARANCE_M + 0.05)

    def _clear_all(self, points: np.ndarray, n: int, clearance_m: float) -> np.ndarray:
        px, py = points[:, 0], points[:, 1]
        inside = (px >= 0) & (px <= ARENA_LENGTH_M) & (np.abs(py) <= HALF_WIDTH_M)
        clear = np.where(inside, self.obstacles.clearance(points), -np.inf)
        return (clear > clearance_m).reshape(n, -1).all(axis=1)


def env_obstacles(env) -> Obstacles:
    """The true layout of a UavNav env (privileged: training-time teachers only)."""
    u = env.unwrapped
    return Obstacles(np.asarray(u.columns, float).reshape(-1, 3), np.asarray(u.walls, float))
