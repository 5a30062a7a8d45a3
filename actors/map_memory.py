"""Memory for traps: an egocentric summary of the surfaces a flight has seen, for the
Q-network's input (issue 17, part 6).

A reactive policy on four frames cannot know which side of a barrier is open once the
barrier has left its 60° view: on scene-horizontal the bare policies sweep along its face
and come back to the recess they left. The guide (actors/avoid/guide.py) remembers the
barrier in an occupancy grid built from depth and odometry alone, and flies that scene
at 90 %+ (docs/RESULTS.md). This module keeps the same grid — the guide's `GoalOdometry`
and `OccupancyMap`, with the guide's settings — but hands the Q-network the memory itself
instead of a route: for each of `sectors` equal bearing sectors round the UAV (sector 0
starts dead astern, −π, and they go counter-clockwise, as θ does), the distance to the
nearest occupied cell in it within `reach_m`, divided by `reach_m` (1: nothing there).

    memory[k] = min(1, min{ |c − p| : c occupied, bearing(c − p) − yaw ∈ sector k } / reach)

The vector is appended to the goal vector [v, ω, d, θ] (the net config's `memory`), so
the replay, the wire and the learner need nothing new. It uses only what an evaluation
flight may use — the depth the policy sees and its own goal vectors — and no guide
decides anything: the policy flies alone.

Chosen over a recurrent Q-network (R2D2) by cost on this machine: the map costs the actor
2–4 ms a step and the replay sixteen numbers a transition, where sequence replay with
burn-in multiplies every update's forward passes by the sequence length, on a learner
that is already the bottleneck (docs/LEARNER.md "Memory for traps", with what it measured).
"""

from __future__ import annotations

import math

import numpy as np

from actors.avoid.guide import GoalOdometry, GuideConfig
from actors.avoid.shield import ShieldConfig
from actors.sim.spec import CameraConfig

SECTORS = 16
"""The default memory width (22.5° sectors)."""
REACH_M = 5.0
"""Occupied cells further than this do not count (the guide maps up to 6 m,
its `max_range_m`; scene-horizontal's recess is 4 m wide and 2.7 m deep)."""


def sector_ranges(
    cells_xy: np.ndarray, pose: tuple[float, float, float], sectors: int, reach_m: float
) -> np.ndarray:
    """The memory vector [sectors] float32 for occupied cell centres [N, 2] seen from pose
    (x, y, yaw): per bearing sector, the nearest cell's distance ÷ reach_m, at most 1."""
    x, y, yaw = pose
    out = np.ones(sectors, dtype=np.float32)
    if not len(cells_xy):
        return out
    dx, dy = cells_xy[:, 0] - x, cells_xy[:, 1] - y
    dist = np.hypot(dx, dy)
    near = dist < reach_m
    if not near.any():
        return out
    bearing = np.arctan2(dy[near], dx[near]) - yaw  # relative to the heading
    bearing = (bearing + math.pi) % math.tau  # [0, 2π), 0 = dead astern
    k = np.minimum((bearing / (math.tau / sectors)).astype(np.int64), sectors - 1)
    np.minimum.at(out, k, (dist[near] / reach_m).astype(np.float32))
    return out


class MapMemory:
    """One flight's memory: `reset()` at its start, then `observe(frame, goal)` once per
    decision (the reset observation included) → the memory vector [sectors] float32."""

    def __init__(
        self,
        sectors: int = SECTORS,
        reach_m: float = REACH_M,
        guide: GuideConfig | None = None,
        band: ShieldConfig | None = None,
        camera: CameraConfig | None = None,
    ) -> None:
        if sectors < 1 or reach_m <= 0:
            raise ValueError(f"map memory needs sectors ≥ 1 and reach > 0, got {sectors}, {reach_m}")  # fmt: skip
        self.sectors, self.reach_m = sectors, reach_m
        self.odometry = GoalOdometry(guide or GuideConfig())
        self.band, self.camera = band or ShieldConfig(), camera

    def reset(self) -> None:
        self.odometry.reset()

    def observe(self, frame: np.ndarray, goal: np.ndarray) -> np.ndarray:
        """Map the newest depth frame [H, W] uint8 from the pose the goal vector gives."""
        pose = self.odometry.update(goal)
        self.odometry.observe(np.asarray(frame), self.band, self.camera)
        grid = self.odometry.map
        cells = np.argwhere(grid.occupied)  # [N, 2] cell indices
        centres = grid.origin + (cells + 0.5) * grid.cfg.cell_m
        return sector_ranges(centres, pose, self.sectors, self.reach_m)


def with_memory(goal: np.ndarray, memory: MapMemory | None, frame: np.ndarray) -> np.ndarray:
    """The Q-network's vector: the goal, and the memory after it when there is one."""
    goal = np.asarray(goal, dtype=np.float32)
    if memory is None:
        return goal
    return np.concatenate([goal, memory.observe(frame, goal)])
