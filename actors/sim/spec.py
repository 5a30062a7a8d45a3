"""The task's fixed numbers: one home for each (thesis ch. 4, tables 4.1–4.3).

The few that other processes need too (env id, frame size, stack, goal width, action
count) live in common/task.py and are re-exported here.

Pure Python and numpy: the avoidance layers, the evaluation and the actors read the task
from here without importing PyBullet or the env.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from common.task import ENV_ID, FRAME_SHAPE, GOAL_DIM, N_ACTIONS, STACK  # noqa: F401  (re-exported)

# ---- the arena (sec. 4.1 G): x ∈ [0, 30] along the flight, y ∈ [−7.5, 7.5] across it
ARENA_LENGTH_M = 30.0  # x extent
ARENA_WIDTH_M = 15.0  # y extent, centred on y = 0
HALF_WIDTH_M = ARENA_WIDTH_M / 2
MAX_GOAL_DISTANCE_M = math.hypot(ARENA_LENGTH_M, ARENA_WIDTH_M)

# ---- motion (table 4.1)
SPEED_MPS = 0.5  # always 0.5 m/s
YAW_RATES = (-math.pi / 4, -math.pi / 8, 0.0, math.pi / 8, math.pi / 4)  # rad/s
assert len(YAW_RATES) == N_ACTIONS
DT_S = 1.0  # control period: 80 steps fly 40 m for a ≈ 26 m start–goal line
SAMPLES_PER_STEP = 10  # path checked every 5 cm (0.5 m per step)

# ---- episode end and reward (tables 4.2, 4.3)
CLEARANCE_M = 0.5  # within 0.5 m of an obstacle is a collision
GOAL_RADIUS_M = 1.0  # within 1 m of the target is success
MAX_STEPS = 80
REWARD_COLLISION, REWARD_OUT, REWARD_GOAL = -100.0, -100.0, 1000.0
STEP_PENALTY = 0.2
PROGRESS_GAIN = 10.0


@dataclass(frozen=True)
class CameraConfig:
    width: int = FRAME_SHAPE[1]
    height: int = FRAME_SHAPE[0]
    vfov_deg: float = 60.0  # vertical; horizontal is 2·atan(4/3·tan 30°) ≈ 75.2°
    altitude_m: float = 1.0  # the UAV's fixed flight altitude (thesis sec. 4.1 G)
    near_m: float = 0.05
    far_m: float = 100.0

    @property
    def shape(self) -> tuple[int, int]:
        """A frame's (height, width)."""
        return (self.height, self.width)


CAMERA = CameraConfig(width=FRAME_SHAPE[1], height=FRAME_SHAPE[0])


def intrinsics(cfg: CameraConfig = CAMERA) -> np.ndarray:
    """Pinhole K of what TinyRenderer draws, with pixel (u, v)'s centre at integer
    coordinates (u = column, v = row from the top).

    TinyRenderer samples the projection at pixel corners and flips rows, so the principal
    point is (W/2, H/2 − 1) = (80, 59), not the (79.5, 59.5) of an ideal camera; measured
    on the floor and a centred column, and checked in tests/test_env_dynamics.py.
    """
    f = (cfg.height / 2) / math.tan(math.radians(cfg.vfov_deg) / 2)  # square pixels
    return np.array([[f, 0.0, cfg.width / 2], [0.0, f, cfg.height / 2 - 1.0], [0.0, 0.0, 1.0]])


def goal_vector(v: float, omega: float, pose: Sequence[float], goal_xy: Sequence[float]):
    """The goal part of the state (sec. 4.1 F.i, fig. 4.8): [v, ω, d, θ].

    d is the distance to the goal (at most MAX_GOAL_DISTANCE_M), θ the angle from the
    UAV's heading to the line to the goal, wrapped to (−π, π], positive to the left
    (counter-clockwise, as ω > 0 turns).
    """
    x, y, yaw = pose
    dx, dy = goal_xy[0] - x, goal_xy[1] - y
    theta = math.atan2(dy, dx) - yaw
    theta = math.atan2(math.sin(theta), math.cos(theta))
    d = min(math.hypot(dx, dy), MAX_GOAL_DISTANCE_M)
    return np.array([v, omega, d, theta], dtype=np.float32)
