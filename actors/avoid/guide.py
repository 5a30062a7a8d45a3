"""A map-guided goal (`oda eval --guide`): a memory of where the surfaces are, and a
planned route that points the policy round what lies between it and the goal.

The policy sees four frames and a goal vector; the shield adds three frames of memory
(six for what has left the view). Neither remembers a barrier for long once it is out of
view, so on scene-horizontal the UAV sweeps back and forth along the barrier's face, or
returns to the recess it has just left, until its 200 steps run out. The thesis's temporary goal (actors.avoid.escape) turns it aside for a
while, but to a side it guesses. This module keeps the memory instead, and turns it into
a goal the policy already knows how to fly to — the thesis's temporary goal, chosen from a
map rather than at 60–90° off the goal line:

- **Pose**, from what the policy itself gets: the heading is the sum of the yaw rates
  flown (the goal vector's ω; the env flies the exact unicycle arc), the position follows
  from the goal vector (the goal stands still: position = goal − d·(cos, sin)(heading + θ)).
  The map's frame has the start at its origin and the goal on its x axis.
- **Map**: an occupancy grid (`cell_m` cells) over the flight's corridor: `corridor_m`
  either side of the start–goal line, `overshoot_m` past its ends — the airspace a flight
  plan is granted, and what keeps a route from leading out of the arena through space
  never seen (the scenes' arenas are 15 m wide round that line). Each frame's
  nearest surface in every image column (the shield's height band, `column_surfaces`,
  with the blends learned depth draws at a silhouette's edge moved onto its near side)
  marks its cell as hit; the cells its ray crossed before it, and the whole ray up to
  `max_range_m` where it met nothing, as passed. A cell is occupied while its hits
  outweigh its passes (`hit_score`, `pass_score`, clipped to [`min_score`, `max_score`]),
  so a surface learned depth put where there is none is erased once looked through twice.
- **Route**: A* over the grid from the UAV's cell to the goal's, 8-connected. Cells within
  `blocked_m` of an occupied one are impassable (less than the env's 0.5 m collision
  distance: a route only gives a direction, the shield keeps the margin). Nearer than
  `near_m` to one, a cell costs up to `near_cost` more per metre, falling off linearly
  with the distance (the inflation layer of a navigation costmap): routes keep to the
  middle of a corridor and run into it straight on — the UAV, whose tightest turn is
  0.64 m round, cannot turn from one of scene-crowded's 1.9 m corridors into a crossing
  one with room to spare, so it must enter the right one aligned. Cells never seen are
  free: the route is the shortest one the map does not rule out (the optimism of
  planning in unknown terrain, as D* Lite does), and it changes as the UAV sees more. A route is kept while it
  stays passable and the UAV stays within `off_route_m` of it; else it is planned again.
- **Goal**: while the straight line to the goal crosses no impassable cell (or the route
  is less than `detour_m` longer than that line, 0 by default), the policy gets the real
  goal vector, unchanged. Otherwise it gets a
  virtual goal: the bearing of the furthest route cell within `lookahead_m` (along the
  route) that the UAV sees in a straight line (at most `max_bearing_rad` round), at the
  route's remaining length.

- **Steering**: where the virtual goal lies more than `steer_beyond_rad` round and the
  policy does not turn towards it, the guide turns for it.
- **Fence**: the airspace's two ends, `overshoot_m` behind the start and past the goal,
  are open (no wall for the camera to see) and leaving there ends a flight out of bounds;
  `fence_points` hands them to the shield, which keeps its clearance from them as from
  any surface (a geofence).

Flown inside the shield (the guide plans, the shield keeps each step safe and ranks the
safe actions by the policy's values for the virtual goal), beside the bare and the
shielded policy on the same seeds. Not part of the thesis's method.
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass

import numpy as np

from actors.avoid.shield import ShieldConfig, column_surfaces
from actors.policies import Obs, Policy
from actors.sim.spec import DT_S, MAX_GOAL_DISTANCE_M, YAW_RATES, CameraConfig, goal_vector

_SQRT2 = math.sqrt(2.0)
_MOVES = ((-1, 0, 1.0), (1, 0, 1.0), (0, -1, 1.0), (0, 1, 1.0),
          (-1, -1, _SQRT2), (-1, 1, _SQRT2), (1, -1, _SQRT2), (1, 1, _SQRT2))  # fmt: skip


@dataclass(frozen=True)
class GuideConfig:
    """The map's extent and evidence, the route's costs, the virtual goal's reach."""

    cell_m: float = 0.25
    """Grid resolution (the grid's corridors are 1.9 m wide: 7 cells)."""
    corridor_m: float = 7.0
    """The map, and so every route, reaches this far either side of the start–goal line..."""
    overshoot_m: float = 2.0
    """...and this far behind the start and beyond the goal."""
    edge_px: int = 2
    """At a depth edge learned depth blends the near surface into the far one, and the blend
    would map as a streak of surface behind every column's silhouette: a column whose
    surface lies between the nearest and the furthest within this many columns either side
    is moved onto the nearest (`deblend`)..."""
    edge_tol: float = 0.15
    """...when it is more than this ratio from both."""
    max_range_m: float = 6.0
    """Surfaces and free space are mapped up to this distance (learned depth's error
    grows with distance, docs/DEPTH.md)."""
    hit_score: int = 2
    """Added to a cell where a frame saw a surface."""
    pass_score: int = 1
    """Taken from a cell a ray passed through."""
    min_score: int = -3
    max_score: int = 6
    blocked_m: float = 0.35
    """Cells this near an occupied one are impassable. With 0.5 m, the collision distance,
    the grid's 1.9 m corridors closed on maps from learned depth (routes then led round
    the whole grid); the barrier's 0.3 m gaps stay closed with 0.35."""
    near_m: float = 1.25
    """Cells nearer than this to an occupied one cost more per metre (half the grid's
    2.5 m pitch: the middle of its corridors costs least)..."""
    near_cost: float = 2.0
    """...up to this much more, next to it..."""
    near_falloff: bool = True
    """...falling off linearly to nothing at `near_m` (False: `near_cost` all the way)."""
    detour_m: float = 0.0
    """The guide takes over only while the route is this much longer than the straight
    line. With 1 m, a column on the line was the policy's to go round, and in
    scene-crowded, where a row of columns can stand on the line, its way round turned
    it into a corridor across the grid and on to the side wall."""
    lookahead_m: float = 3.0
    """The virtual goal's bearing: the furthest route cell within this, in sight."""
    max_bearing_rad: float = math.pi / 2
    """A virtual goal further round than this is shown at this bearing, on its side: the
    policies turn hard for a goal abeam, but some fly straight on for one dead astern."""
    steer_beyond_rad: float = math.pi / 3
    """While the virtual goal lies further round than this and the policy does not turn
    towards it, the guide turns for it (full rate): along a wall, a policy may fly straight
    on whatever the goal's bearing (Double DQN by the side wall of scene-horizontal)."""
    off_route_m: float = 1.0
    """Plan again when the UAV is further than this from its route."""
    fence_ends: bool = True
    """Hand the shield the airspace's two open ends (`fence_points`) as surfaces."""


def dilate(mask: np.ndarray, radius_cells: float) -> np.ndarray:
    """Every cell within `radius_cells` (centre to centre) of a True cell (the definition;
    `costs` gets the same cells from `squared_distances`, in one pass for every radius)."""
    r = math.floor(radius_cells)
    h, w = mask.shape
    padded = np.pad(mask, r)
    out = np.zeros_like(mask)
    for di in range(-r, r + 1):
        for dj in range(-r, r + 1):
            if di * di + dj * dj <= radius_cells * radius_cells:
                out |= padded[r + di : r + di + h, r + dj : r + dj + w]
    return out


def deblend(nearest: np.ndarray, px: int, tol: float) -> np.ndarray:
    """[W] per-column distances with the blends at depth edges moved onto the near side: a
    column whose distance lies between the nearest and the furthest within `px` columns
    either side (by more than the ratio 1 + `tol` from each) takes the nearest."""
    if px <= 0:
        return nearest
    padded = np.pad(nearest, px, mode="edge")
    w = len(nearest)
    lo, hi = nearest.copy(), nearest.copy()
    for k in range(2 * px + 1):  # a few shifted copies: cheaper than a window view's reduce
        np.minimum(lo, padded[k : k + w], out=lo)
        np.maximum(hi, padded[k : k + w], out=hi)
    blend = (nearest > lo * (1 + tol)) & (nearest < hi / (1 + tol))
    return np.where(blend, lo, nearest)


def squared_distances(mask: np.ndarray, radius_cells: int) -> np.ndarray:
    """[int32] per cell, the squared centre distance (in cells) to the nearest True cell
    no more than `radius_cells` away along either axis; 2·radius² + 1 where there is none.
    Along the rows, then the columns (a distance transform's two passes): 8·radius array
    operations, where `dilate` takes one per cell of its disc for each radius. The cells
    within r of a True cell, `dilate(mask, r)`, are those with a value ≤ r²."""
    r = radius_cells
    h, w = mask.shape
    none = 2 * r * r + 1
    far = np.pad(np.where(mask, 0, none).astype(np.int32), r, constant_values=none)
    along = far[:, r : r + w].copy()  # the nearest in the same row, squared
    for dj in range(1, r + 1):
        np.minimum(along, far[:, r + dj : r + dj + w] + dj * dj, out=along)
        np.minimum(along, far[:, r - dj : r - dj + w] + dj * dj, out=along)
    out = along[r : r + h].copy()
    for di in range(1, r + 1):
        np.minimum(out, along[r + di : r + di + h] + di * di, out=out)
        np.minimum(out, along[r - di : r - di + h] + di * di, out=out)
    return np.minimum(out, none)


def astar(cost: np.ndarray, start: tuple[int, int], goal: tuple[int, int]) -> list | None:
    """Cheapest 8-connected path of cells from start to goal (both included); a move costs
    its length (1 or √2) times the cost of the cell it enters, inf = impassable. None when
    the goal cannot be reached."""
    h, w = cost.shape
    gi, gj = goal
    # flat indices into the grid with an impassable border: no bounds to check, and they
    # order the cells as (i, j) tuples do, so ties in the heap break as they always have
    width = w + 2
    padded = np.full((h + 2, width), math.inf)
    padded[1:-1, 1:-1] = cost
    costs = padded.ravel().tolist()
    a = np.abs(np.arange(-1, h + 1) - gi)[:, None]
    b = np.abs(np.arange(-1, w + 1) - gj)[None, :]
    octile = (np.maximum(a, b) + (_SQRT2 - 1.0) * np.minimum(a, b)).ravel().tolist()  # costs ≥ 1
    moves = [(di * width + dj, length) for di, dj, length in _MOVES]
    source, target = (start[0] + 1) * width + start[1] + 1, (gi + 1) * width + gj + 1
    best = [math.inf] * len(costs)
    best[source] = 0.0
    parent = {source: -1}
    closed = bytearray(len(costs))
    heap = [(0.0, 0.0, source)]
    while heap:
        _, g, cell = heapq.heappop(heap)
        if cell == target:
            path = []
            while cell >= 0:
                path.append(divmod(cell, width))
                cell = parent[cell]
            return [(i - 1, j - 1) for i, j in reversed(path)]
        if closed[cell]:
            continue
        closed[cell] = 1
        for step, length in moves:
            nxt = cell + step
            c = costs[nxt]
            if c == math.inf:
                continue
            ng = g + length * c
            if ng < best[nxt]:
                best[nxt], parent[nxt] = ng, cell
                heapq.heappush(heap, (ng + octile[nxt], ng, nxt))
    return None


class OccupancyMap:
    """A score per cell over a rectangle of the flight's frame (see the module docstring)."""

    def __init__(self, lo: np.ndarray, hi: np.ndarray, cfg: GuideConfig) -> None:
        self.cfg = cfg
        self.origin = np.asarray(lo, dtype=np.float64)
        shape = np.ceil((np.asarray(hi) - self.origin) / cfg.cell_m).astype(int) + 1
        self.score = np.zeros(tuple(shape), dtype=np.int16)  # [x cells, y cells]
        self._fields: tuple | None = None  # (occupied, near cost, blocked) of the last costs

    def cell(self, xy) -> tuple[int, int]:
        """The cell holding a point (clamped to the map)."""
        ij = np.floor((np.asarray(xy, dtype=np.float64) - self.origin) / self.cfg.cell_m)
        ij = np.clip(ij, 0, np.asarray(self.score.shape) - 1).astype(int)
        return int(ij[0]), int(ij[1])

    def centre(self, cell) -> np.ndarray:
        return self.origin + (np.asarray(cell, dtype=np.float64) + 0.5) * self.cfg.cell_m

    def _mask(self, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
        """The flat mask of the cells that hold points (xs[k], ys[k]) inside the map (a
        boolean scatter: each cell counts once per frame, however many points fall in it)."""
        nx, ny = self.score.shape
        i = np.floor((xs - self.origin[0]) / self.cfg.cell_m).astype(np.int64)
        j = np.floor((ys - self.origin[1]) / self.cfg.cell_m).astype(np.int64)
        inside = (i >= 0) & (i < nx) & (j >= 0) & (j < ny)
        mask = np.zeros(nx * ny, dtype=bool)
        mask[i[inside] * ny + j[inside]] = True
        return mask

    def observe(self, pose, nearest: np.ndarray, lateral: np.ndarray) -> None:
        """One frame's column surfaces (`column_surfaces`), seen from pose (x, y, yaw)."""
        cfg = self.cfg
        x, y, yaw = pose
        seen = nearest * np.sqrt(1.0 + lateral**2)  # along each ray, in the floor plane
        heading = yaw + np.arctan(lateral)
        cos, sin = np.cos(heading), np.sin(heading)
        hit = seen < cfg.max_range_m
        reach = np.where(hit, seen - cfg.cell_m, cfg.max_range_m)
        steps = np.arange(cfg.cell_m, cfg.max_range_m, cfg.cell_m / 2)  # [S]
        ray, k = np.nonzero(steps[None, :] < reach[:, None])  # the free points of each ray
        passed = self._mask(x + steps[k] * cos[ray], y + steps[k] * sin[ray])
        hits = self._mask(x + seen[hit] * cos[hit], y + seen[hit] * sin[hit])
        flat = self.score.reshape(-1)
        flat[passed & ~hits] -= cfg.pass_score  # a cell seen as a surface is not passed
        flat[hits] += cfg.hit_score
        np.clip(self.score, cfg.min_score, cfg.max_score, out=self.score)

    @property
    def occupied(self) -> np.ndarray:
        return self.score > 0

    def costs(self, free_at=None) -> np.ndarray:
        """Per cell, the cost of a metre through it: inf (impassable), more near a surface
        (distances in whole cells, rounded up), else 1; `free_at`: a point round which
        nothing is impassable (the UAV's own position)."""
        cfg = self.cfg
        occupied = self.occupied
        if self._fields is None or not np.array_equal(self._fields[0], occupied):
            self._fields = (occupied, *self._near_fields(occupied))  # the map changed
        _, near, blocked = self._fields
        if free_at is not None:
            i, j = self.cell(free_at)
            r = math.ceil(cfg.blocked_m / cfg.cell_m)
            blocked = blocked.copy()
            blocked[max(i - r, 0) : i + r + 1, max(j - r, 0) : j + r + 1] = False
        cost = near.copy()
        cost[blocked] = np.inf
        return cost

    def _near_fields(self, occupied: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(each cell's cost per metre before blocking, [bool] the impassable cells): the
        cells within a radius of an occupied one are those whose squared distance to the
        nearest is at most its square (`dilate`'s disc)."""
        cfg = self.cfg
        blocked_r, near_r = cfg.blocked_m / cfg.cell_m, cfg.near_m / cfg.cell_m
        reach = max(math.floor(blocked_r), math.floor(near_r))
        d2 = squared_distances(occupied, reach)
        blocked = d2 <= blocked_r * blocked_r
        if cfg.near_falloff:
            # the distance in whole cells, rounded up: the first k whose disc holds the cell
            ks = range(1, math.floor(near_r) + 1)
            metres = np.full(2 * reach * reach + 2, np.inf)
            for d2_cells in range(len(metres) - 1, 0, -1):
                k = next((k for k in ks if d2_cells <= k * k), None)
                metres[d2_cells] = np.inf if k is None else k * cfg.cell_m
            metres[0] = 0.0
            dist = metres[d2]
            near = 1.0 + cfg.near_cost * np.clip(1.0 - dist / cfg.near_m, 0.0, 1.0)
        else:
            near = np.where(d2 <= near_r * near_r, 1.0 + cfg.near_cost, 1.0)
        return near, blocked

    def cells(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """`cell` of each of the points [N, 2]: (i [N], j [N])."""
        ij = np.floor((np.asarray(xy, dtype=np.float64) - self.origin) / self.cfg.cell_m)
        ij = np.clip(ij, 0, np.asarray(self.score.shape) - 1).astype(int)
        return ij[:, 0], ij[:, 1]

    def in_sight(self, cost: np.ndarray, a, b) -> bool:
        """Whether the straight segment a → b crosses no impassable cell (cells outside the
        map do not count)."""
        return bool(self.sights(cost, a, [b])[0])

    def sights(self, cost: np.ndarray, a, targets) -> np.ndarray:
        """[T] bool: `in_sight` from a to each of the targets [T, 2], in one pass."""
        a = np.asarray(a, dtype=np.float64)
        pieces = []
        for b in np.asarray(targets, dtype=np.float64).reshape(-1, 2):
            n = max(2, int(np.hypot(*(b - a)) / (self.cfg.cell_m / 2)) + 1)
            pieces.append(a + np.linspace(0.0, 1.0, n)[:, None] * (b - a))
        pts = np.concatenate(pieces)
        ij = np.floor((pts - self.origin) / self.cfg.cell_m).astype(int)
        inside = np.all((ij >= 0) & (ij < np.asarray(cost.shape)), axis=1)
        free = np.ones(len(pts), dtype=bool)
        free[inside] = np.isfinite(cost[ij[inside, 0], ij[inside, 1]])
        starts = np.cumsum([0] + [len(p) for p in pieces[:-1]])
        return np.logical_and.reduceat(free, starts)


class GoalOdometry:
    """The UAV's pose in the flight's frame (start at the origin, goal on the x axis) from
    the goal vectors alone (see the module docstring, "Pose"), and the map over its airspace.

    `update(goal)` once per decision, the first of a flight included, returns (x, y, yaw);
    `map` is None until then. The guide and the Q-network's map memory
    (actors/map_memory.py) both keep one."""

    def __init__(self, cfg: GuideConfig = GuideConfig()) -> None:
        self.cfg = cfg
        self.reset()

    def reset(self) -> None:
        self.map: OccupancyMap | None = None
        self.goal = np.zeros(2)
        self.airspace = (np.zeros(2), np.zeros(2))  # the map's corners (lo, hi)
        self.yaw = 0.0
        self.pose = (0.0, 0.0, 0.0)

    def update(self, goal) -> tuple[float, float, float]:
        omega, d, theta = (float(v) for v in np.asarray(goal)[1:4])
        if self.map is None:  # the first decision: the start, and the goal on the x axis
            self.goal, self.yaw = np.array([d, 0.0]), -theta
            lo = np.array([-self.cfg.overshoot_m, -self.cfg.corridor_m])
            hi = np.array([d + self.cfg.overshoot_m, self.cfg.corridor_m])
            self.map, self.airspace = OccupancyMap(lo, hi, self.cfg), (lo, hi)
        else:  # ω is the yaw rate of the step just flown, whoever chose it
            self.yaw = math.remainder(self.yaw + omega * DT_S, math.tau)
        bearing = self.yaw + theta
        xy = self.goal - d * np.array([math.cos(bearing), math.sin(bearing)])
        self.pose = (float(xy[0]), float(xy[1]), self.yaw)
        return self.pose

    def observe(self, depth_u8: np.ndarray, band: ShieldConfig, camera: CameraConfig | None):
        """Map one depth frame [H, W] uint8 from the latest pose."""
        nearest, lateral = column_surfaces(depth_u8, band, camera)
        self.map.observe(self.pose, deblend(nearest, self.cfg.edge_px, self.cfg.edge_tol), lateral)


class GuidedPolicy:
    """A Policy that flies `policy` towards a map-guided goal (see the module docstring);
    fly it inside the shield, `ShieldedPolicy(GuidedPolicy(policy))`, which checks what it
    asks for.

    Call `reset` at the start of a flight and `act` once per step. Counts per flight:
    `guided` decisions that got a virtual goal, `steered` those where the guide turned
    for the policy, `plans` routes planned. `pose`: where it puts the UAV at the latest
    decision, in the map's frame (start at the origin, goal on the x axis)."""

    def __init__(
        self,
        policy: Policy,
        cfg: GuideConfig = GuideConfig(),
        band: ShieldConfig | None = None,
        camera: CameraConfig | None = None,
    ) -> None:
        self.policy = policy
        self.memory_sectors = getattr(policy, "memory_sectors", 0)  # what the flight feeds
        self.cfg, self.camera = cfg, camera
        self.band = band or ShieldConfig()  # which pixels are surfaces: the shield's band
        self.name = f"{policy.name} + guide"
        self.odometry = GoalOdometry(cfg)
        self.route: list[np.ndarray] = []  # cell centres, from near the UAV to the goal
        self.guided = self.steered = self.plans = 0
        self._virtual: np.ndarray | None = None  # this decision's goal vector, if virtual
        self._fence: tuple | None = None  # (airspace, its two ends' points)

    def reset(self, seed: int) -> None:
        self.policy.reset(seed)
        self.odometry.reset()
        self.route, self._virtual = [], None
        self.guided = self.steered = self.plans = 0

    @property
    def map(self) -> OccupancyMap | None:
        return self.odometry.map

    @property
    def pose(self) -> tuple[float, float, float]:
        return self.odometry.pose

    @property
    def _goal(self) -> np.ndarray:
        return self.odometry.goal

    def q_values(self, batch: list[Obs]) -> np.ndarray | None:
        """The policy's values for the goal it is flying to: the virtual one while guided."""
        if self._virtual is not None:
            batch = [{**o, "goal": self._virtual} for o in batch]
        return self.policy.q_values(batch)

    def act(self, obs: Obs) -> int:
        x, y, _ = self.odometry.update(obs["goal"])
        xy = np.array([x, y])
        self.odometry.observe(np.asarray(obs["depth"])[-1], self.band, self.camera)
        target = self._target(xy)
        if target is None:
            self._virtual = None
            return self.policy.act(obs)
        self.guided += 1
        self._virtual = self._goal_vector(obs, xy, *target)
        action = self.policy.act({**obs, "goal": self._virtual})
        turn = float(self._virtual[3])
        if abs(turn) > self.cfg.steer_beyond_rad and YAW_RATES[action] * turn <= 0:
            self.steered += 1  # the route turns far round and the policy will not follow
            action = int(np.argmax(YAW_RATES)) if turn > 0 else int(np.argmin(YAW_RATES))
        return action

    def fence_points(self, reach_m: float, spacing_m: float = 0.05) -> np.ndarray:
        """The airspace's two ends — `overshoot_m` behind the start and past the goal, across
        its whole width — within `reach_m` of the UAV, as [N, 2] points in its frame (x
        forward, y left); [0, 2] before the first decision or with `fence_ends` off."""
        if self.map is None or not self.cfg.fence_ends:
            return np.zeros((0, 2))
        lo, hi = self.odometry.airspace
        key = (*lo, *hi, spacing_m)
        if self._fence is None or self._fence[0] != key:  # the same all flight long
            across = np.arange(lo[1], hi[1] + spacing_m / 2, spacing_m)
            ends = np.concatenate(
                [np.stack([np.full_like(across, x), across], 1) for x in (lo[0], hi[0])]
            )
            self._fence = (key, ends)
        ends = self._fence[1]
        x, y, yaw = self.pose
        ends = ends[np.hypot(ends[:, 0] - x, ends[:, 1] - y) < reach_m]
        c, s = math.cos(yaw), math.sin(yaw)
        dx, dy = ends[:, 0] - x, ends[:, 1] - y
        return np.stack([c * dx + s * dy, -s * dx + c * dy], axis=1)

    def _target(self, xy: np.ndarray) -> tuple[np.ndarray, float] | None:
        """(virtual goal point, remaining route length), or None to fly at the real goal."""
        cost = self.map.costs(free_at=xy)
        if self.map.in_sight(cost, xy, self._goal):
            self.route = []
            return None
        if not self._route_holds(cost, xy):
            cells = astar(cost, self.map.cell(xy), self.map.cell(self._goal))
            self.plans += 1
            if cells is None:  # the map rules every route out: trust the policy
                self.route = []
                return None
            self.route = [self.map.centre(c) for c in cells[1:]] or [self._goal]
        route = np.asarray(self.route)
        along = np.cumsum(np.hypot(*np.diff(np.vstack([xy, route]), axis=0).T))
        if along[-1] - np.hypot(*(self._goal - xy)) < self.cfg.detour_m:
            return None  # the way round is short: the policy's (the route is kept)
        ahead = int(np.searchsorted(along, self.cfg.lookahead_m, side="right"))  # within reach
        seen = np.flatnonzero(self.map.sights(cost, xy, route[:ahead])) if ahead else []
        pick = int(seen[-1]) if len(seen) else 0  # the furthest in sight
        remaining = float(np.hypot(*(route[pick] - xy))) + float(along[-1] - along[pick])
        return route[pick], remaining

    def _route_holds(self, cost: np.ndarray, xy: np.ndarray) -> bool:
        """Drop the route cells already passed; whether the rest is still worth flying."""
        if not self.route:
            return False
        route = np.asarray(self.route)
        gaps = np.hypot(*(route - xy).T)
        k = int(np.argmin(gaps))
        if gaps[k] > self.cfg.off_route_m:
            return False
        self.route = self.route[k:]
        return bool(np.isfinite(cost[self.map.cells(route[k:])]).all())

    def _goal_vector(self, obs: Obs, xy: np.ndarray, point: np.ndarray, dist: float):
        """The goal vector [v, ω, d, θ] for `point`, d the route's length `dist`."""
        v, omega = (float(g) for g in np.asarray(obs["goal"])[:2])
        goal = goal_vector(v, omega, (xy[0], xy[1], self.odometry.yaw), point)
        limit = self.cfg.max_bearing_rad
        goal[2], goal[3] = min(dist, MAX_GOAL_DISTANCE_M), np.clip(goal[3], -limit, limit)
        return goal
