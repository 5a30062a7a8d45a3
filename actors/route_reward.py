"""The route-progress reward: training-time shaping from the true layout (privileged).

The thesis rewards every step with 10·(d_{t−1} − d_t) − 0.2 (table 4.2), d the straight-line
distance to the goal. In front of scene-horizontal's recess that reward is the trap itself:
flying into the recess earns progress at every step and the way round, towards the gap at
a side wall, costs it. `--reward route` replaces d by the length of the shortest collision-
free route to the goal on the true layout (the planner's wavefront, actors/sim/planner.py,
with no comfort costs: pure metres), as PointNav in Habitat rewards the change in geodesic
distance (Savva et al. 2019). The terminal rewards (−100, +1000) are the thesis's.

The new progress term is potential-based shaping (Ng et al. 1999) with Φ = −10·route: along
any flight it sums to 10·(route at the start − route at the end), so it moves no optimum
of the terminal rewards, and it tells the policy at every step what the planner knows.

Privileged, so for training episodes only: `reset` refuses a validation seed as the planner
teacher does, and `oda eval` never wraps its envs.
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np

from actors.sim.planner import LayoutPlanner, Obstacles, PlannerConfig, env_obstacles
from actors.sim.spec import HALF_WIDTH_M, PROGRESS_GAIN, STEP_PENALTY
from actors.teacher import check_training_seed

REWARDS = ("thesis", "route")
# Pure route length: every cell whose centre keeps the 0.5 m clearance is passable (no
# margin), a metre costs a metre everywhere (a cost near surfaces would pay a policy for
# hugging walls), and 16 moves keep a route's length within 3.5 % of the true one at any
# heading (8 moves overstate 22.5° by 8 %, which would pay for flying at it).
ROUTE_GRID = PlannerConfig(margin_m=0.0, near_cost=0.0, moves=16)


class RouteLength:
    """Metres of the shortest collision-free route to the goal from any point of a layout."""

    def __init__(self, obstacles: Obstacles, goal_xy, cfg: PlannerConfig = ROUTE_GRID) -> None:
        self.planner = LayoutPlanner(obstacles, goal_xy, cfg)

    def __call__(self, x: float, y: float) -> float:
        """Bilinear between the nearest cell centres (LayoutPlanner.route_cost). The UAV
        keeps 0.5 m from every surface, yet its cell's centre may not (up to half a diagonal
        away): such a cell takes its cheapest neighbour's route plus a diagonal. inf: none."""
        left = float(self.planner.route_cost(np.array([[x, y]]))[0])
        if np.isfinite(left):
            return left
        cost, c = self.planner.cost, self.planner.cfg.cell_m
        i = int(np.clip(x // c, 0, cost.shape[0] - 1))
        j = int(np.clip((y + HALF_WIDTH_M) // c, 0, cost.shape[1] - 1))
        return float(cost[max(i - 1, 0) : i + 2, max(j - 1, 0) : j + 2].min()) + c * math.sqrt(2.0)


class RouteProgressReward(gym.Wrapper):
    """oda/UavNav-v0 with the progress term on the route length (module docstring).

    A layout with no route from the start (none of the generators draws one) keeps the
    thesis reward for the episode; `info["reward"]` says which ("route" or "thesis")."""

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self.route: RouteLength | None = None
        self.left = float("inf")  # route metres from the latest pose

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        check_training_seed(seed)
        obs, info = self.env.reset(seed=seed, options=options)
        u = self.env.unwrapped
        self.route = RouteLength(env_obstacles(u), u.goal)
        self.left = self.route(u.x, u.y)
        return obs, info | {"reward": self._kind()}

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        u = self.env.unwrapped
        before, self.left = self.left, self.route(u.x, u.y)
        if not terminated and np.isfinite(before) and np.isfinite(self.left):
            reward = PROGRESS_GAIN * (before - self.left) - STEP_PENALTY  # table 4.2 on the route
        return obs, float(reward), terminated, truncated, info | {"reward": self._kind()}

    def _kind(self) -> str:
        return "route" if np.isfinite(self.left) else "thesis"
