"""`oda/UavNav-v0`: the thesis's UAV obstacle-avoidance task (ch. 4) as a Gymnasium env.

A fixed-altitude UAV flies at 0.5 m/s and picks one of five yaw rates (table 4.1) every
control period DT_S; it sees the 4 latest depth frames of its forward camera and the goal
vector [v, ω, d, θ] (sec. 4.1 F.i). Reward and episode end follow table 4.2. Collision is
2-D geometry along the whole path inside a step (actors.sim.geometry); PyBullet only renders.
"""

from __future__ import annotations

import math
import operator
from typing import ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from actors.frame_stack import FrameStack
from actors.sim import geometry
from actors.sim.camera import Camera
from actors.sim.scenes import (
    SCENES,
    Layout,
    SceneError,
    check_density,
    load_scene_file,
    make_layout,
)
from actors.sim.spec import (
    ARENA_LENGTH_M,
    CAMERA,
    CLEARANCE_M,
    DT_S,
    GOAL_RADIUS_M,
    HALF_WIDTH_M,
    MAX_GOAL_DISTANCE_M,
    MAX_STEPS,
    PROGRESS_GAIN,
    REWARD_COLLISION,
    REWARD_GOAL,
    REWARD_OUT,
    SAMPLES_PER_STEP,
    SPEED_MPS,
    STACK,
    STEP_PENALTY,
    YAW_RATES,
    goal_vector,
)
from actors.sim.topview import TopView
from actors.sim.world import World
from common.depth_codec import quantize

OBS_MODES = ("depth", "rgb")
EVENT_REWARDS = {"collision": REWARD_COLLISION, "out_of_bounds": REWARD_OUT, "goal": REWARD_GOAL}


def _action_index(action) -> int:
    """The action as an index into YAW_RATES; anything else is an error naming it."""
    try:
        a = operator.index(action)  # int, numpy integer, 0-d integer array; not float/bool
    except TypeError:
        a = None
    if a is None or isinstance(action, bool) or not 0 <= a < len(YAW_RATES):
        raise ValueError(f"action {action!r} is out of range; expected an integer in 0..4")
    return a


class UavNavEnv(gym.Env):
    metadata: ClassVar[dict] = {"render_modes": ["rgb_array"], "render_fps": 4}  # 4× real time

    def __init__(
        self,
        scene: str = "train",
        obs_mode: str = "depth",
        density: float | None = None,
        scene_file: str | None = None,
        render_mode: str | None = None,
        texture_seed: int | None = None,
        randomize_appearance: bool = True,
        max_steps: int = MAX_STEPS,
    ):
        if scene_file is None and scene not in SCENES:
            raise SceneError(f"unknown scene {scene!r}; choose one of {', '.join(SCENES)}")
        if obs_mode not in OBS_MODES:
            raise ValueError(f"unknown obs_mode {obs_mode!r}; choose one of {', '.join(OBS_MODES)}")
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"unsupported render_mode {render_mode!r}; use 'rgb_array' or None")
        check_density(density)
        if int(max_steps) < 1:
            raise ValueError(f"max_steps {max_steps!r} must be at least 1")
        self._file_layout = None if scene_file is None else load_scene_file(scene_file)
        self.scene = scene if scene_file is None else self._file_layout.name
        self.obs_mode, self.density, self.render_mode = obs_mode, density, render_mode
        self.randomize_appearance, self.max_steps = randomize_appearance, int(max_steps)
        self.world = World(texture_seed)
        self.camera = Camera(world=self.world, config=CAMERA)
        self.intrinsics = self.camera.intrinsics
        h, w = self.camera.config.height, self.camera.config.width
        goal_low = np.array([0.0, YAW_RATES[0], 0.0, -math.pi], np.float32)
        goal_high = np.array([SPEED_MPS, YAW_RATES[-1], MAX_GOAL_DISTANCE_M, math.pi], np.float32)
        goal = spaces.Box(goal_low, goal_high, dtype=np.float32)
        if obs_mode == "depth":
            image = ("depth", spaces.Box(0, 255, (STACK, h, w), np.uint8))
        else:
            image = ("rgb", spaces.Box(0, 255, (h, w, 3), np.uint8))
        self.observation_space = spaces.Dict({image[0]: image[1], "goal": goal})
        self.action_space = spaces.Discrete(len(YAW_RATES))
        self._stack = FrameStack(STACK)  # the depth observation, oldest → newest
        self._topview: TopView | None = None
        self.layout: Layout | None = None

    # ---- episode -------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if self._file_layout is not None:
            self.layout = self._file_layout
        else:
            self.layout = make_layout(self.scene, self.np_random, self.density)
        self.world.place(self.layout, self.np_random if self.randomize_appearance else None)
        lay = self.layout
        self._cols = np.array([(c.x, c.y, c.r) for c in lay.columns], float).reshape(-1, 3)
        self._vel = np.array([(c.vx, c.vy) for c in lay.columns], float).reshape(-1, 2)
        self._moving = np.flatnonzero(np.any(self._vel != 0.0, axis=1))
        self._walls = np.array(
            [(w.x0, w.y0, w.x1, w.y1, w.thickness) for w in lay.walls], float
        ).reshape(-1, 5)
        self.x, self.y, self.yaw = lay.start
        self.goal = np.array(lay.goal, float)
        self.v = self.omega = 0.0
        self.steps = 0
        self.distance = self._goal_distance()
        self._path = [np.array([[self.x, self.y]])]
        frame_obs, depth_m = self._observe_frame()
        if self.obs_mode == "depth":
            self._stack.reset(frame_obs)  # the first frame repeated STACK times
        return self._obs(frame_obs), self._info(None, depth_m)

    def step(self, action):
        if self.layout is None:
            raise RuntimeError("call reset() before step()")
        self.v, self.omega = SPEED_MPS, YAW_RATES[_action_index(action)]
        poses = geometry.arc_samples(
            self.x, self.y, self.yaw, self.v, self.omega, DT_S, SAMPLES_PER_STEP
        )  # [K, 3]
        event, k = self._first_event(poses)
        self.x, self.y = float(poses[k, 0]), float(poses[k, 1])
        self.yaw = float(geometry.wrap_angle(poses[k, 2]))
        self._path.append(poses[1 : k + 1, :2])  # [k, 2] chunks, joined on demand
        self._advance_columns(DT_S * k / SAMPLES_PER_STEP)
        self.steps += 1
        previous, self.distance = self.distance, self._goal_distance()
        r = EVENT_REWARDS.get(event, PROGRESS_GAIN * (previous - self.distance) - STEP_PENALTY)
        terminated = event is not None
        truncated = not terminated and self.steps >= self.max_steps
        if truncated:
            event = "timeout"
        frame_obs, depth_m = self._observe_frame()
        if self.obs_mode == "depth":
            self._stack.push(frame_obs)
        return self._obs(frame_obs), float(r), terminated, truncated, self._info(event, depth_m)

    def _first_event(self, poses: np.ndarray) -> tuple[str | None, int]:
        """The earliest sample where something ends the flight, and what; else the last."""
        pts = poses[:, :2]
        if len(self._moving):  # columns move linearly during the step
            t = np.linspace(0.0, DT_S, len(pts))[:, None, None]
            centres = self._cols[None, :, :2] + t * self._vel[None]  # [K, N, 2]
        else:
            centres = self._cols[:, :2]
        hit = (geometry.column_clearance(pts, centres, self._cols[:, 2]) < CLEARANCE_M) | (
            geometry.wall_clearance(pts, self._walls) < CLEARANCE_M
        )
        out = (pts[:, 0] < 0) | (pts[:, 0] > ARENA_LENGTH_M) | (np.abs(pts[:, 1]) > HALF_WIDTH_M)
        goal = np.hypot(pts[:, 0] - self.goal[0], pts[:, 1] - self.goal[1]) <= GOAL_RADIUS_M
        ended = (hit | out | goal)[1:]  # sample 0 is the current pose, already checked
        if not ended.any():
            return None, len(pts) - 1
        k = int(np.argmax(ended)) + 1  # the earliest; at one sample collision beats the rest
        return ("collision" if hit[k] else "out_of_bounds" if out[k] else "goal"), k

    def _advance_columns(self, dt: float) -> None:
        """Move the dynamic scene's columns; they bounce inside x ∈ [5, 25], |y| < 7 − r."""
        if not len(self._moving):
            return
        for i in self._moving:
            x, y, r = self._cols[i]
            x, y = x + self._vel[i, 0] * dt, y + self._vel[i, 1] * dt
            vx, vy = self._vel[i]  # reflect only when heading further out (no jitter)
            if (x < 5.0 and vx < 0) or (x > 25.0 and vx > 0):
                self._vel[i, 0] = -vx
            if abs(y) > HALF_WIDTH_M - 0.5 - r and y * vy > 0:
                self._vel[i, 1] = -vy
            self._cols[i, :2] = x, y
            self.world.move_column(int(i), x, y)

    # ---- observation ---------------------------------------------------------------
    def _observe_frame(self) -> tuple[np.ndarray, np.ndarray]:
        if self.obs_mode == "depth":
            depth_m = self.camera.render_depth(self.x, self.y, self.yaw)
            return quantize(depth_m), depth_m
        return self.camera.render(self.x, self.y, self.yaw)

    def _goal_distance(self) -> float:
        return float(math.hypot(self.goal[0] - self.x, self.goal[1] - self.y))

    def goal_vector(self) -> np.ndarray:
        """[v, ω, d, θ] (sec. 4.1 F.i); θ > 0 means the goal lies to the left (ω > 0 turns left)."""
        return goal_vector(self.v, self.omega, (self.x, self.y, self.yaw), self.goal)

    def _obs(self, frame: np.ndarray) -> dict:
        image = self._stack.stack() if self.obs_mode == "depth" else frame
        key = "depth" if self.obs_mode == "depth" else "rgb"
        return {key: image, "goal": self.goal_vector()}

    def _info(self, event: str | None, depth_m: np.ndarray) -> dict:
        info = {
            "event": event,
            "pose": (self.x, self.y, self.yaw),
            "distance": self.distance,
            "step": self.steps,
            "scene": self.scene,
        }
        if self.obs_mode == "rgb":
            info["depth_m"] = depth_m
        return info

    # ---- views ---------------------------------------------------------------------
    def render(self):
        if self.render_mode != "rgb_array" or self.layout is None:
            return None
        self._topview = self._topview or TopView()
        return self._topview.draw(self._cols, self._walls, self.layout.start, self.goal, self.path)

    @property
    def columns(self) -> np.ndarray:
        """Columns now (they move in scene-dynamic) as (x, y, r). [N, 3]"""
        return self._cols.copy()

    @property
    def walls(self) -> np.ndarray:
        """Walls as (x0, y0, x1, y1, thickness). [M, 5]"""
        return self._walls.copy()

    @property
    def path(self) -> np.ndarray:
        """The trajectory so far, sampled every 5 cm. [K, 2]"""
        return np.concatenate(self._path)

    def close(self):
        self.world.close()
