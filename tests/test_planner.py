"""The privileged planner (actors/sim/planner.py) on hand-built layouts, pure geometry."""

from __future__ import annotations

import math

import numpy as np
import pytest

from actors.sim.geometry import arc_samples
from actors.sim.planner import LayoutPlanner, Obstacles, cost_to_go, sequences
from actors.sim.scenes import SIDE_WALLS
from actors.sim.spec import CLEARANCE_M, DT_S, GOAL_RADIUS_M, SAMPLES_PER_STEP, SPEED_MPS, YAW_RATES

STRAIGHT, FULL_LEFT = 2, 4
WALLS = np.array([(w.x0, w.y0, w.x1, w.y1, w.thickness) for w in SIDE_WALLS])


def arena(*columns: tuple[float, float, float], walls=()) -> Obstacles:
    return Obstacles(np.array(columns, float).reshape(-1, 3), np.vstack([WALLS, *walls]))


def fly(planner: LayoutPlanner, pose, max_steps: int = 120) -> tuple[str, float, list[int]]:
    """Fly the planner's actions on the exact arcs: (event, smallest clearance, actions)."""
    x, y, yaw = pose
    closest, actions = math.inf, []
    for _ in range(max_steps):
        a = planner.action((x, y, yaw))
        actions.append(a)
        arc = arc_samples(x, y, yaw, SPEED_MPS, YAW_RATES[a], DT_S, SAMPLES_PER_STEP)
        closest = min(closest, float(planner.obstacles.clearance(arc[:, :2]).min()))
        if closest < CLEARANCE_M:
            return "collision", closest, actions
        if np.hypot(*(arc[:, :2] - planner.goal).T).min() <= GOAL_RADIUS_M:
            return "goal", closest, actions
        x, y, yaw = arc[-1]
    return "timeout", closest, actions


def test_in_an_empty_arena_the_route_is_the_straight_line_and_the_planner_flies_straight():
    planner = LayoutPlanner(arena(), (28.0, 0.0))
    # the start's cell centre (2.1, 0.0), the goal's (28.1, 0.0): 130 cells of 0.2 m,
    # 7.5 m from the side walls (no near-surface cost): exactly 26 m; half a cell up the
    # line, half of 26.0 and 25.8
    assert planner.route_cost(np.array([[2.1, 0.0], [2.2, 0.0]])) == pytest.approx([26.0, 25.9])
    assert planner.action((2.0, 0.0, 0.0)) == STRAIGHT
    event, _, actions = fly(planner, (2.0, 0.0, 0.0))
    assert event == "goal" and set(actions) == {STRAIGHT}
    assert len(actions) == 50  # 25 m at 0.5 m a step reaches the 1 m goal circle


def test_a_goal_abeam_on_the_left_is_a_full_left_turn():
    assert LayoutPlanner(arena(), (2.0, 5.0)).action((2.0, 0.0, 0.0)) == FULL_LEFT


def test_one_column_straight_ahead_the_planner_turns_and_flies_round_it_with_clearance():
    planner = LayoutPlanner(arena((4.5, 0.0, 0.5)), (28.0, 0.0))
    # flying straight, the 3rd step would end 0.5 m from its surface: a collision
    assert planner.action((2.0, 0.0, 0.0)) != STRAIGHT
    event, closest, _ = fly(planner, (2.0, 0.0, 0.0))
    assert event == "goal" and closest > CLEARANCE_M + 0.1  # the planner's clearance


def test_a_column_a_little_left_of_the_line_is_passed_on_its_right():
    planner = LayoutPlanner(arena((4.5, 0.3, 0.5)), (28.0, 0.0))
    assert YAW_RATES[planner.action((2.0, 0.0, 0.0))] < 0  # ω < 0 turns right
    event, _, _ = fly(planner, (2.0, 0.0, 0.0))
    assert event == "goal"


def test_a_wall_across_the_arena_routes_through_its_gap():
    # wall across x = 10 from the left side wall to y = 2, and from y = 4 to the right side
    wall = np.array([(10.0, -7.5, 10.0, 2.0, 0.2), (10.0, 4.0, 10.0, 7.5, 0.2)])
    planner = LayoutPlanner(arena(walls=[wall]), (28.0, 0.0))
    straight = 26.0
    assert planner.route_cost(np.array([[2.1, 0.0]]))[0] > straight + 1.0  # the detour
    event, closest, _ = fly(planner, (2.0, 0.0, 0.0))
    assert event == "goal" and closest > CLEARANCE_M


def test_a_goal_within_reach_is_flown_onto_straight():
    planner = LayoutPlanner(arena(), (28.0, 0.0))
    assert planner.action((27.0, 0.0, 0.0)) == STRAIGHT  # 0.5 m on: inside the 1 m circle


def test_cells_too_near_a_surface_still_lead_out_and_collisions_have_no_route():
    obstacles = arena((5.0, 0.0, 0.5))
    cost, _, clear = cost_to_go(obstacles, (28.0, 0.0))
    near = (clear > CLEARANCE_M) & (clear < CLEARANCE_M + 0.2)  # within the margin
    assert near.any() and np.isfinite(cost[near]).all()
    assert np.isinf(cost[clear < CLEARANCE_M]).all()


def test_the_look_ahead_holds_every_sequence_in_order():
    firsts, paths, ends = sequences(2)
    assert paths.shape == (25, 2 * SAMPLES_PER_STEP, 3) and firsts.tolist()[:6] == [0] * 5 + [1]
    # sequence (2, 2): straight 1 m; its first step ends 0.5 m out
    assert paths[12, -1] == pytest.approx([1.0, 0.0, 0.0])
    assert paths[12, ends[12, 0]] == pytest.approx([0.5, 0.0, 0.0])
