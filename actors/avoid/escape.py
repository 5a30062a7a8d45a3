"""Escaping local minima with a temporary goal (thesis sec. 4.2, after table 4.5).

The thesis: "When the UAV hovers in a particular area for a long time, and it is determined
that there is no path to move forward to the target, it is considered to be caught in a
local optimal area. [...] a temporary target point is selected relying on the behavior
value of the policy network, ranging from 60 to 90 degrees on either side of a straight
line perpendicular to the desired destination and UAV's position, after which it is reset
back to the original desired destination after a random duration T, which is related to
the size of the area to be escaped."

Our reading, made concrete:

- **Trapped**: over the last `window` decisions every position stayed within
  `trap_radius_m` of their centroid, and the distance to the goal shrank by less than
  `min_progress_m`. (Flying 0.5 m/s for `window` steps covers far more than that radius, so
  staying inside it means circling or dithering in a recess.)
- **Candidates**, at a distance L = `distance_factor` · (area extent) + `distance_margin_m`.
  The thesis's sentence reads two ways, both offered (`reading`):
  - `"goal-line"` (default, as SPEC §2 puts it): directions at ±φ, φ ∈ `angles_deg`
    (60°–90°), from the UAV→goal bearing — sideways, from the perpendicular itself up to
    30° towards the goal;
  - `"perpendicular"` (the sentence taken literally: φ measured from the perpendicular
    line, on either side of it): directions at 90° − φ and 90° + φ from the bearing on
    both sides — within 30° of straight at the goal, or within 30° of straight back
    (backing out of a recess).
- **Chosen by the policy's action values**: each candidate is written into the goal part
  of the observation and the candidate whose max_a Q(s, a) is highest wins (the policy
  judges where it can fly). A policy without action values (random, APF) gets a uniformly
  random candidate from the flight's seeded generator.
- **Duration**: T = U(`duration_range`) · L / step_m decisions (the time to fly L at the
  UAV's speed, stretched by a random factor), then the real goal is restored and the trap
  history cleared, so the detector judges afresh.

Everything here is pure geometry and a small state machine; the evaluator supplies the
pose, the real goal and a `retarget(obs, pose, goal_xy)` that rewrites the goal vector.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

Obs = dict[str, np.ndarray]
Retarget = Callable[[Obs, tuple[float, float, float], tuple[float, float]], Obs]
QValues = Callable[[list[Obs]], np.ndarray | None]  # list of B obs → [B, A] or None


@dataclass(frozen=True)
class EscapeConfig:
    """Trap detection and temporary-goal parameters (all distances in metres)."""

    window: int = 16
    """Decisions of position history the trap test looks at."""
    trap_radius_m: float = 1.5
    """Trapped if every position of the window is within this of the window's centroid..."""
    min_progress_m: float = 1.0
    """...and the goal distance shrank by less than this across the window."""
    angles_deg: tuple[float, ...] = (60.0, 75.0, 90.0)
    """Candidate angles φ, tried on both sides (see `reading` for what φ is measured from)."""
    reading: str = "goal-line"
    """"goal-line": φ from the UAV→goal bearing; "perpendicular": φ from its perpendicular."""
    distance_factor: float = 2.0
    """Temporary goal distance L = distance_factor · area extent + distance_margin_m."""
    distance_margin_m: float = 2.0
    """Added to L so even a tight trap sends the UAV clear of its recess."""
    duration_range: tuple[float, float] = (1.0, 2.0)
    """T = U(lo, hi) · L / step_m decisions: the random duration of the thesis."""
    step_m: float = 0.5
    """Distance flown per decision (v · Δt), to turn L into a number of decisions."""


def is_trapped(positions: np.ndarray, goal_xy: tuple[float, float], cfg: EscapeConfig) -> bool:
    """Trap test on a [window, 2] history of positions (oldest first)."""
    xy = np.asarray(positions, dtype=np.float64).reshape(-1, 2)
    if len(xy) < cfg.window:
        return False
    centroid = xy.mean(axis=0)
    if np.max(np.linalg.norm(xy - centroid, axis=1)) > cfg.trap_radius_m:
        return False
    goal = np.asarray(goal_xy, dtype=np.float64)
    progress = np.linalg.norm(xy[0] - goal) - np.linalg.norm(xy[-1] - goal)
    return bool(progress < cfg.min_progress_m)


def area_extent(positions: np.ndarray) -> float:
    """Size of the area the UAV hovered in: the largest distance from the centroid."""
    xy = np.asarray(positions, dtype=np.float64).reshape(-1, 2)
    return float(np.max(np.linalg.norm(xy - xy.mean(axis=0), axis=1)))


def candidate_goals(
    xy: tuple[float, float], goal_xy: tuple[float, float], extent: float, cfg: EscapeConfig
) -> np.ndarray:
    """Temporary goals at the `candidate_offsets_deg` from the bearing to the goal,
    distance L: [C, 2]."""
    bearing = math.atan2(goal_xy[1] - xy[1], goal_xy[0] - xy[0])
    dist = cfg.distance_factor * extent + cfg.distance_margin_m
    out = []
    for offset in candidate_offsets_deg(cfg):
        a = bearing + math.radians(offset)
        out.append((xy[0] + dist * math.cos(a), xy[1] + dist * math.sin(a)))
    return np.asarray(out, dtype=np.float64)


def candidate_offsets_deg(cfg: EscapeConfig) -> list[float]:
    """Signed offsets from the goal bearing (+ = left, counter-clockwise), duplicates dropped.

    "goal-line": for each φ, +φ then −φ. "perpendicular": for each φ, the left
    perpendicular (+90°) turned φ towards the goal and φ away (+(90 − φ), +(90 + φ)),
    then the same on the right.
    """
    if cfg.reading == "goal-line":
        raw = [side * phi for phi in cfg.angles_deg for side in (1.0, -1.0)]
    elif cfg.reading == "perpendicular":
        raw = [
            side * (90.0 + turn * phi)
            for phi in cfg.angles_deg
            for side in (1.0, -1.0)
            for turn in (-1.0, 1.0)
        ]
    else:
        raise ValueError(f"unknown escape reading {cfg.reading!r}: goal-line or perpendicular")
    out: list[float] = []
    for offset in raw:
        wrapped = (offset + 180.0) % 360.0 - 180.0  # (−180, 180]: ±180 and ±0 coincide
        wrapped = 180.0 if wrapped == -180.0 else wrapped + 0.0  # −0.0 → 0.0
        if wrapped not in out:
            out.append(wrapped)
    return out


def escape_duration(dist_m: float, cfg: EscapeConfig, rng: np.random.Generator) -> int:
    """Random duration T in decisions: U(duration_range) times the time to fly dist_m."""
    lo, hi = cfg.duration_range
    return max(1, round(rng.uniform(lo, hi) * dist_m / cfg.step_m))


class TemporaryGoalEscape:
    """Per-flight state machine: watch for a trap, fly to a temporary goal, restore.

    Call `reset(rng)` at the start of each flight, then `observation(obs, pose, goal_xy,
    q_values)` once per decision: it returns the observation the policy should act on (the
    real one, or one retargeted to the temporary goal).
    """

    def __init__(self, cfg: EscapeConfig, retarget: Retarget) -> None:
        self.cfg = cfg
        self._retarget = retarget
        self._rng = np.random.default_rng(0)
        self._history: deque[tuple[float, float]] = deque(maxlen=cfg.window)
        self._temp_goal: tuple[float, float] | None = None
        self._remaining = 0
        self.escapes = 0  # temporary goals set this flight

    def reset(self, rng: np.random.Generator) -> None:
        self._rng = rng
        self._history.clear()
        self._temp_goal = None
        self._remaining = 0
        self.escapes = 0

    @property
    def active(self) -> bool:
        return self._temp_goal is not None

    def observation(
        self,
        obs: Obs,
        pose: tuple[float, float, float],
        goal_xy: tuple[float, float],
        q_values: QValues,
    ) -> Obs:
        if self._temp_goal is not None:
            self._remaining -= 1
            if self._remaining > 0:
                return self._retarget(obs, pose, self._temp_goal)
            self._temp_goal = None  # T elapsed: restore the real goal, judge afresh
            self._history.clear()
        self._history.append((float(pose[0]), float(pose[1])))
        positions = np.asarray(self._history)
        if not is_trapped(positions, goal_xy, self.cfg):
            return obs
        extent = area_extent(positions)
        candidates = candidate_goals((pose[0], pose[1]), goal_xy, extent, self.cfg)
        choice = self._choose(obs, pose, candidates, q_values)
        self._temp_goal = (float(candidates[choice, 0]), float(candidates[choice, 1]))
        dist = float(np.hypot(*(candidates[choice] - np.asarray(pose[:2]))))
        self._remaining = escape_duration(dist, self.cfg, self._rng)
        self.escapes += 1
        return self._retarget(obs, pose, self._temp_goal)

    def _choose(self, obs: Obs, pose, candidates: np.ndarray, q_values: QValues) -> int:
        """The candidate the policy values most (max_a Q), or a random one without values."""
        retargeted = [self._retarget(obs, pose, (c[0], c[1])) for c in candidates]
        q = q_values(retargeted)  # [C, A] or None
        if q is None:
            return int(self._rng.integers(len(candidates)))
        return int(np.argmax(np.asarray(q).max(axis=1)))
