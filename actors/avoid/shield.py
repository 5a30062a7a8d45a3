"""A depth shield around any policy (`oda eval --shield`): it vetoes actions that lead
into a surface the camera saw, and takes a safe path onto the goal when one is in reach.

Nearly every failed validation flight ends in a collision, most with a column that was in
view a step or two before; many of the rest circle or overshoot a goal they are next to.
The shield uses only what the policy itself gets — the depth frames (simulator or depth
service) and the goal vector [v, ω, d, θ] — plus the actions it issued:

- **Surface points.** Every pixel of a depth frame is back-projected through the camera's
  K (the camera flies at 1 m); pixels between `min_height_m` and `max_height_m` above the
  floor and nearer than `max_range_m` are surfaces, and the nearest one in each image
  column becomes a point in the UAV's frame (x forward, y left). The band is 0.5–1.0 m,
  from half the camera's altitude up to the horizon: every obstacle (columns 3 m, walls
  2.5 m) crosses it, and it keeps out the two places where learned depth invents
  surfaces — the floor, and the sky, which lies only above the horizon, so no depth the
  model gives it can bring it below 1 m (the close-approach depth model reads the top
  rows of sky at 1–3 m).
- **Depth behind a surface.** A camera sees only the face of a column turned towards it,
  and passing a column the UAV swings round to the side it never saw, up to a radius
  closer than the seen face. So each point stands for `thickness_m` of obstacle behind
  it along its ray: points are added 0.2 and 0.4 m further out (the columns are
  0.5–1.0 m across; behind a 0.2 m wall nothing can be reached without seeing it first).
- **Memory.** The points of the last `memory_frames` frames are carried along by the
  motion of the actions issued since (the exact unicycle arc of `actors.sim.geometry`, which is
  how the env moves), so a column that left the 75° field of view in a turn still counts
  — and one the depth model reads too far once it is within 1 m (docs/DEPTH.md) is still
  where it was seen from further away. Three frames, not more: longer memory lets
  learned depth's errors pile up in view. Only points within reach of a path or a way out
  are looked at, one per 5 cm cell.
- **Side memory.** Three frames are 1.5 m of flight; in scene-crowded's 1.9 m corridors
  a column the UAV passed leaves the view and, three steps later, the memory, while it
  is still beside the UAV — and the next turn meets it. So frames up to
  `side_memory_frames` old are carried too, but only their points now outside the
  camera's field of view: what the camera sees again its newest frame tells better, so
  errors cannot pile up in view.
- **Fence.** A policy that knows its airspace (the guide, `actors.avoid.guide`) hands over the
  points of its open ends (`fence_points`) each step; they count as surfaces, though no
  camera sees them, and are not remembered (they come anew from the pose).
- **Look-ahead.** Every sequence of `horizon_steps` actions is flown from the current
  pose (5 cm samples, as the env checks collisions). An action's *margin* is the clearance
  of its best continuation: the largest, over the sequences that start with it, of the
  smallest distance from the path to a point. Safe: margin > `clearance_m` (the env's
  0.5 m collision distance, table 4.2, plus room for depth error).
- **Ways out.** The UAV flies at a constant 0.5 m/s and cannot stop, so a path clear for
  three steps can still end where no turn is wide enough: a U-turn takes four steps at
  the full 45°/s, and scene-horizontal's recess is too narrow for one. With `way_out` on,
  a sequence should also end with a way out: one of the two full-turn circles from its
  last pose (radius 0.5/(π/4) = 0.64 m, the "loiter circle" of fixed-wing collision
  avoidance) clear by `clearance_m`, or `straight_m` straight on passable (further than
  `straight_clearance_m` from every point). The circle is where the UAV could stay for
  ever; the straight is a corridor going on (the grid's 1.9 m corridors hold no circle
  with its clearance, which would otherwise keep the UAV out of the grid altogether).
- **Choice.** If a safe sequence enters the goal circle (1 m, table 4.2), the first action
  of the shortest such sequence is taken (the policy's own when it is one of them). Else,
  among the actions with a safe continuation that ends with a way out (or, when there
  are none, the actions with a safe margin): the policy's action when it is one of them;
  else the one it values most (max Q) or, for a policy without action values, the one
  with the largest margin. When no action is safe, the same choice among the actions
  that keep `fallback_clearances_m` (0.6 m: learned depth sets the grid's columns
  0.1–0.2 m short, so in its 1.9 m corridors nothing may clear 0.75 m, and taking the
  largest margin there, whatever the policy wants, turned the UAV away from the grid);
  when none keeps even that, the one with the largest margin.

The shield is not part of the thesis's method: `oda eval --shield` flies it beside each
bare policy on the same seeds, so a table shows what each adds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from actors.avoid.lookahead import circle_centres, lookahead_distances, straight_distance
from actors.policies import Obs, Policy
from actors.sim.geometry import arc_samples
from actors.sim.spec import (
    CLEARANCE_M,
    DT_S,
    GOAL_RADIUS_M,
    SAMPLES_PER_STEP,
    SPEED_MPS,
    YAW_RATES,
    CameraConfig,
    intrinsics,
)
from common.depth_codec import dequantize

N_ACTIONS = len(YAW_RATES)


@dataclass(frozen=True)
class ShieldConfig:
    """What counts as a surface, how far ahead to look, how close is too close."""

    clearance_m: float = CLEARANCE_M + 0.25
    """An action is safe when some continuation keeps further than this from every point."""
    fallback_clearances_m: tuple[float, ...] = (0.6,)
    """Where no action is safe, these clearances are tried in turn (the policy's choice
    among the actions that keep one) before the action with the largest margin."""
    horizon_steps: int = 3
    """Steps of look-ahead (3: 125 sequences, up to 1.5 m of flight)."""
    memory_frames: int = 3
    """Earlier frames whose points are carried along (the stack's other three)."""
    side_memory_frames: int = 6
    """Frames whose points are carried along while they are out of the camera's view
    (≤ memory_frames: no side memory)."""
    min_height_m: float = 0.5
    """Pixels lower than this above the floor are not looked at (floor)."""
    max_height_m: float = 1.0
    """Pixels higher than this are not looked at: the sky, which learned depth reads near,
    lies above the horizon, i.e. higher than the camera (1 m) whatever depth it is given."""
    max_range_m: float = 8.0
    """Surfaces further than this cannot matter within the horizon (the far plane is sky)."""
    thickness_m: float = 0.4
    """Obstacle assumed behind each seen point, along its ray (0: the face alone)."""
    goal_capture: bool = True
    """Take a safe path onto the goal when one is within the horizon."""
    way_out: bool = True
    """Prefer actions whose continuations end with a way out (see the module docstring)."""
    straight_m: float = 2.0
    """A way out straight on must be clear this far (a full-turn circle is the other)."""
    straight_clearance_m: float = CLEARANCE_M + 0.05
    """A way out straight on needs only to be passable: this far from every point."""


def surface_points(
    depth_u8: np.ndarray, cfg: ShieldConfig = ShieldConfig(), camera: CameraConfig | None = None
) -> np.ndarray:
    """One depth frame (uint8 inverse depth, `common.depth_codec`) → the nearest surface in
    each image column: [N, 2] points (x forward, y left) in metres, N ≤ width. `camera`:
    the env's camera by default."""
    nearest, lateral = column_surfaces(depth_u8, cfg, camera)
    cols = np.flatnonzero(np.isfinite(nearest))
    x = nearest[cols]
    return np.stack([x, lateral[cols] * x], axis=1)


def column_surfaces(
    depth_u8: np.ndarray, cfg: ShieldConfig = ShieldConfig(), camera: CameraConfig | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Per image column: the forward distance x of its nearest surface in the height band
    (inf where none is nearer than `max_range_m`) and the ray's y/x (left positive), both
    [W] float64 — the point is (x, lateral·x) in the UAV's frame."""
    camera = camera or CameraConfig()
    global _last_columns
    band = (cfg.min_height_m, cfg.max_height_m, cfg.max_range_m, camera)
    last = _last_columns  # one read: another thread may replace it meanwhile
    if last is not None and last[0] == band and np.array_equal(last[1], depth_u8):
        return last[2].copy(), last[3].copy()
    k = intrinsics(camera)
    f, cx, cy = k[0, 0], k[0, 2], k[1, 2]
    top = 0
    if cfg.max_height_m <= camera.altitude_m:  # no row at or above the horizon is lower
        top = max(math.floor(cy) + 1, 0)
    depth_u8 = np.asarray(depth_u8)
    z = dequantize(depth_u8[top:])  # [H - top, W]: distance along the optical axis
    rows = np.arange(top, depth_u8.shape[0], dtype=np.float32)[:, None]
    height = camera.altitude_m - (rows - cy) / f * z
    surface = (height > cfg.min_height_m) & (height < cfg.max_height_m) & (z < cfg.max_range_m)
    nearest = np.where(surface, z, np.inf).min(axis=0).astype(np.float64)
    lateral = -(np.arange(z.shape[1]) - cx) / f  # image right is the UAV's right (−y)
    _last_columns = (band, np.array(depth_u8), nearest.copy(), lateral.copy())
    return nearest, lateral


# The last frame's column surfaces: the guide and the shield read the same frame each step.
_last_columns: tuple | None = None


def thicken(points: np.ndarray, depth_m: float, step_m: float = 0.2) -> np.ndarray:
    """Each point and copies of it every `step_m` up to `depth_m` further along its ray
    from the camera: [N·(1 + round(depth/step)), 2]."""
    if depth_m <= 0 or not len(points):
        return points
    ray = points / np.linalg.norm(points, axis=1, keepdims=True)
    extra = np.arange(1, round(depth_m / step_m) + 1) * step_m
    return np.concatenate([points, *(points + e * ray for e in extra)])


def out_of_view(points: np.ndarray, camera: CameraConfig | None = None) -> np.ndarray:
    """[N] bool: the points (UAV frame) outside the camera's horizontal field of view."""
    camera = camera or CameraConfig()
    k = intrinsics(camera)
    half_width = camera.width / 2 / k[0, 0]  # tan of half the horizontal FOV
    x, y = points[:, 0], points[:, 1]
    return (x <= 0) | (np.abs(y) > half_width * x)


def move_points(points: np.ndarray, omega: float) -> np.ndarray:
    """Points in the UAV's frame → the same points in its frame one step (yaw rate ω) later."""
    x, y, yaw = arc_samples(0.0, 0.0, 0.0, SPEED_MPS, omega, DT_S, 1)[-1]
    c, s = math.cos(yaw), math.sin(yaw)
    dx, dy = points[:, 0] - x, points[:, 1] - y
    return np.stack([c * dx + s * dy, -s * dx + c * dy], axis=1)


def action_tree(steps: int) -> list[np.ndarray]:
    """The look-ahead tree: level k (0-based) holds the (k+1)-th step's arc of every
    sequence of k+1 actions, [A**(k+1), SAMPLES_PER_STEP, 2], in lexicographic order
    (node i's parent is node i // A of the level above)."""
    levels, poses = [], [(0.0, 0.0, 0.0)]
    for _ in range(steps):
        arcs, next_poses = [], []
        for pose in poses:
            for omega in YAW_RATES:
                arc = arc_samples(*pose, SPEED_MPS, omega, DT_S, SAMPLES_PER_STEP)
                arcs.append(arc[1:, :2])
                next_poses.append(tuple(arc[-1]))
        levels.append(np.stack(arcs))
        poses = next_poses
    return levels


LOITER_RADIUS_M = SPEED_MPS / max(abs(w) for w in YAW_RATES)  # 0.64 m at the full turn


def leaf_poses(steps: int) -> np.ndarray:
    """[A**steps, 3]: the last pose (x, y, yaw) of every `steps`-action sequence, in the
    look-ahead tree's order."""
    poses = np.zeros((1, 3))
    for _ in range(steps):
        poses = np.concatenate(
            [
                arc_samples(x, y, yaw, SPEED_MPS, omega, DT_S, 1)[-1:]
                for x, y, yaw in poses
                for omega in YAW_RATES
            ]
        )
    return poses


def way_out_clearances(
    leaves: np.ndarray, points: np.ndarray, straight_m: float
) -> tuple[np.ndarray, np.ndarray]:
    """Per leaf pose, two ways out and their clearance to the nearest point: ([leaves] the
    better of its two full-turn circles, |‖p − c‖ − R|; [leaves] `straight_m` straight on).
    Every leaf against every point: the Shield gets the same numbers from its table
    (actors.avoid.lookahead)."""
    if not len(points):
        return np.full(len(leaves), np.inf), np.full(len(leaves), np.inf)
    px, py = points[None, :, 0], points[None, :, 1]
    circles = [
        np.abs(np.hypot(px - cx[:, None], py - cy[:, None]) - LOITER_RADIUS_M).min(axis=1)
        for cx, cy in circle_centres(leaves, LOITER_RADIUS_M)
    ]
    x, y, yaw = leaves[:, :1], leaves[:, 1:2], leaves[:, 2:]
    straight = straight_distance(px, py, x, y, np.cos(yaw), np.sin(yaw), straight_m)
    return np.maximum(*circles), straight.min(axis=1)


def _nearest_distance(samples: np.ndarray, points: np.ndarray) -> np.ndarray:
    """[nodes, S, 2] samples, [N, 2] points → [nodes] smallest sample–point distance (every
    sample against every point: the Shield gets the same numbers from its table)."""
    flat = samples.reshape(-1, 2)
    d2 = (flat[:, :1] - points[None, :, 0]) ** 2 + (flat[:, 1:] - points[None, :, 1]) ** 2
    return np.sqrt(d2.min(axis=1)).reshape(len(samples), -1).min(axis=1)


@dataclass(frozen=True)
class Assessment:
    """What one pass over a set of points says of each action (`Shield.assess`): kept
    whole so that a fallback clearance needs no second pass."""

    margins: np.ndarray
    """[A] each first action's best continuation's clearance (inf: no points)."""
    onto_goal: list[int]
    """First actions of the shortest safe sequences into the goal circle ([]: none)."""
    path_clearances: np.ndarray
    """[A**H] each action sequence's smallest distance to a point."""
    circle_clearances: np.ndarray
    """[A**H] the better full-turn circle's clearance from each sequence's last pose."""
    straight_clearances: np.ndarray
    """[A**H] the clearance of the straight on from each sequence's last pose."""
    straight_clearance_m: float

    def with_way_out(self, clearance_m: float) -> np.ndarray:
        """[A] bool: some continuation clears `clearance_m` and ends with a way out."""
        ways_out = (self.circle_clearances > clearance_m) | (
            self.straight_clearances > self.straight_clearance_m
        )
        ok = (self.path_clearances > clearance_m) & ways_out
        return ok.reshape(N_ACTIONS, -1).any(axis=1)


class Shield:
    """Margins (and goal-reaching first actions) for a set of surface points."""

    def __init__(self, cfg: ShieldConfig = ShieldConfig()) -> None:
        if cfg.horizon_steps < 1:
            raise ValueError(f"horizon_steps must be ≥ 1, got {cfg.horizon_steps}")
        self.cfg = cfg
        self.levels = action_tree(cfg.horizon_steps)
        self.leaves = leaf_poses(cfg.horizon_steps)
        # No path sample or way out reaches further than this: points beyond it cannot
        # change a margin below the clearance that decides.
        way_out = max(2 * LOITER_RADIUS_M, cfg.straight_m)
        self.reach_m = SPEED_MPS * DT_S * cfg.horizon_steps + way_out + cfg.clearance_m
        # every distance of the look-ahead, tabled over the points `nearby` keeps
        self.distances = lookahead_distances(
            cfg.horizon_steps, LOITER_RADIUS_M, cfg.straight_m, round(self.reach_m + 0.1, 6)
        )
        self._level_ends = np.cumsum([len(level) for level in self.levels])[:-1]

    def nearby(self, points: np.ndarray, cell_m: float = 0.05) -> np.ndarray:
        """The points within reach, one per `cell_m` grid cell (frames seen from nearby
        poses repeat the same surfaces)."""
        points = points[np.hypot(points[:, 0], points[:, 1]) < self.reach_m + cell_m]
        cells = np.floor(points / cell_m).astype(np.int64)
        key = (cells[:, 0] << 32) + cells[:, 1]  # one int per cell: a 1-D unique is faster
        _, first = np.unique(key, return_index=True)  # each cell's first point
        return points[np.sort(first)]

    def clearances(self, points: np.ndarray) -> list[np.ndarray]:
        """Per level, [A**(k+1)]: the path's smallest distance to a point up to that step."""
        return self._measure(points)[0]

    def _measure(self, points: np.ndarray) -> tuple[list[np.ndarray], np.ndarray, np.ndarray]:
        """(`clearances`, and per leaf the circle's and the straight's clearance: as
        `way_out_clearances` gives them)."""
        if len(points):
            nodes, circle, straight = self.distances(points)
        else:
            nodes = np.full(self.distances.n_nodes, np.inf)
            circle = straight = np.full(len(self.leaves), np.inf)
        out: list[np.ndarray] = []
        for here in np.split(nodes, self._level_ends):
            out.append(here if not out else np.minimum(np.repeat(out[-1], N_ACTIONS), here))
        return out, circle, straight

    def margins(self, points: np.ndarray) -> np.ndarray:
        """[A] each first action's best continuation's clearance (inf: no points)."""
        return self.clearances(points)[-1].reshape(N_ACTIONS, -1).max(axis=1)

    def goal_actions(self, points: np.ndarray, goal_xy: np.ndarray) -> list[int]:
        """First actions of the shortest safe sequences that enter the goal circle ([] if
        none within the horizon)."""
        return self._goal_actions(self.clearances(points), np.asarray(goal_xy, float))

    def with_way_out(self, points: np.ndarray, clearance_m: float | None = None) -> np.ndarray:
        """[A] bool: whether some continuation of the action is safe and ends with a way out
        (a full-turn circle clear by `clearance_m`, or a straight clear by
        `straight_clearance_m`); `clearance_m`: the config's by default."""
        clearance_m = self.cfg.clearance_m if clearance_m is None else clearance_m
        return self.assess(points).with_way_out(clearance_m)

    def assess(self, points: np.ndarray, goal_xy: np.ndarray | None = None) -> Assessment:
        """Margins, ways out and (with `goal_xy`) goal-reaching first actions, from one
        pass over the points."""
        clear, circle, straight = self._measure(points)
        onto_goal = [] if goal_xy is None else self._goal_actions(clear, np.asarray(goal_xy, float))
        return Assessment(
            margins=clear[-1].reshape(N_ACTIONS, -1).max(axis=1),
            onto_goal=onto_goal,
            path_clearances=clear[-1],
            circle_clearances=circle,
            straight_clearances=straight,
            straight_clearance_m=self.cfg.straight_clearance_m,
        )

    def _goal_actions(self, clear: list[np.ndarray], goal_xy: np.ndarray) -> list[int]:
        reach = SPEED_MPS * DT_S * len(self.levels) + GOAL_RADIUS_M
        if np.hypot(*goal_xy) >= reach:
            return []  # no sequence gets there
        for k, (samples, clear_k) in enumerate(zip(self.levels, clear, strict=True)):
            inside = np.hypot(*(samples - goal_xy).transpose(2, 0, 1)).min(axis=1)
            hits = np.flatnonzero((inside < GOAL_RADIUS_M) & (clear_k > self.cfg.clearance_m))
            if len(hits):
                return sorted({int(i) // N_ACTIONS**k for i in hits})
        return []


class ShieldedPolicy:
    """A Policy whose choices the Shield checks (see the module docstring).

    Call `reset` at the start of a flight and `act` once per step (it remembers the points
    and the actions between calls). `overrides` counts this flight's actions that differ
    from the policy's own; `captures` those that took a path onto the goal."""

    def __init__(self, policy: Policy, cfg: ShieldConfig = ShieldConfig()) -> None:
        self.policy = policy
        self.memory_sectors = getattr(policy, "memory_sectors", 0)  # what the flight feeds
        self.shield = Shield(cfg)
        self.name = f"{policy.name} + shield"
        self.overrides = self.captures = 0
        self._memory: list[np.ndarray] = []  # earlier frames' points, in the current frame

    def reset(self, seed: int) -> None:
        self.policy.reset(seed)
        self.overrides = self.captures = 0
        self._memory = []

    def q_values(self, batch: list[Obs]) -> np.ndarray | None:
        return self.policy.q_values(batch)

    def act(self, obs: Obs) -> int:
        cfg = self.shield.cfg
        newest = thicken(surface_points(np.asarray(obs["depth"])[-1], cfg), cfg.thickness_m)
        wanted = self.policy.act(obs)
        fence = getattr(self.policy, "fence_points", None)  # a guide's airspace ends
        fenced = [fence(self.shield.reach_m)] if fence is not None else []
        points = self.shield.nearby(np.concatenate([newest, *self.remembered(), *fenced]))
        action = self._choose(obs, wanted, points)
        self.overrides += int(action != wanted)
        omega = YAW_RATES[action]
        kept = [newest, *self._memory][: max(cfg.memory_frames, cfg.side_memory_frames)]
        moved = move_points(np.concatenate(kept), omega)  # every frame in one go
        self._memory = np.split(moved, np.cumsum([len(p) for p in kept[:-1]]))
        return action

    def remembered(self) -> list[np.ndarray]:
        """Earlier frames' points, in the current frame: all of the last `memory_frames`,
        and of the frames before those (up to `side_memory_frames`) the points now out of
        view — what the camera sees again, its newest frame tells better."""
        cfg = self.shield.cfg
        recent, older = self._memory[: cfg.memory_frames], self._memory[cfg.memory_frames :]
        return recent + [p[out_of_view(p)] for p in older]

    def _choose(self, obs: Obs, wanted: int, points: np.ndarray) -> int:
        cfg = self.shield.cfg
        d, theta = float(obs["goal"][2]), float(obs["goal"][3])
        goal_xy = [d * math.cos(theta), d * math.sin(theta)]
        seen = self.shield.assess(points, goal_xy)
        if cfg.goal_capture and seen.onto_goal:
            if wanted in seen.onto_goal:
                return wanted
            self.captures += 1
            return self._best(obs, seen.onto_goal)
        margins = seen.margins
        safe = np.flatnonzero(margins > cfg.clearance_m)
        way_out = seen.with_way_out(cfg.clearance_m)
        if cfg.way_out and way_out.any():
            safe = np.flatnonzero(way_out)
        for clearance_m in cfg.fallback_clearances_m:
            if len(safe):
                break
            safe = np.flatnonzero(margins > clearance_m)
            if cfg.way_out and len(safe):
                way_out = seen.with_way_out(clearance_m)
                safe = np.flatnonzero(way_out) if way_out.any() else safe
        if wanted in safe:
            return wanted
        if len(safe) == 0:
            return int(np.argmax(margins))
        q = self.policy.q_values([obs])
        if q is None:
            return int(safe[np.argmax(margins[safe])])
        return self._best(obs, [int(a) for a in safe], np.asarray(q)[0])

    def _best(self, obs: Obs, actions: list[int], q: np.ndarray | None = None) -> int:
        """The action of `actions` the policy values most (the first without values)."""
        if q is None:
            values = self.policy.q_values([obs])
            if values is None:
                return actions[0]
            q = np.asarray(values)[0]
        return int(max(actions, key=lambda a: q[a]))
