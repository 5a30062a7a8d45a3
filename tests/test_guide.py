"""The map-guided goal (actors/avoid/guide.py): grid geometry and A* on hand-computed numbers,
the map's evidence, the pose it keeps, and real flights in the real env."""

from __future__ import annotations

import heapq
import itertools
import json
import math
from dataclasses import replace

import numpy as np
import pytest
from typer.testing import CliRunner

from actors.avoid.guide import (
    GuideConfig,
    GuidedPolicy,
    OccupancyMap,
    astar,
    deblend,
    dilate,
    squared_distances,
)
from actors.avoid.shield import ShieldedPolicy
from actors.eval.flights import fly
from actors.sim.env import UavNavEnv
from common.app.cli import app
from common.depth_codec import quantize
from tests.eval_cli import eval_results

SQ2 = math.sqrt(2.0)


class TowardGoal:
    """Turns as hard as it may towards the goal vector's bearing; no action values."""

    name = "toward"

    def __init__(self) -> None:
        self.goals: list[np.ndarray] = []

    def reset(self, seed: int) -> None:
        self.goals.clear()

    def q_values(self, batch):
        return None

    def act(self, obs) -> int:
        self.goals.append(np.asarray(obs["goal"]).copy())
        theta = float(obs["goal"][3])
        return int(np.clip(np.round(theta / (math.pi / 8)), -2, 2)) + 2


class Straight:
    """Flies straight on whatever it sees; no action values."""

    name = "straight"

    def reset(self, seed: int) -> None:
        pass

    def q_values(self, batch):
        return None

    def act(self, obs) -> int:
        return 2


def test_dilate_grows_a_cell_by_a_disc_of_centre_distances():
    mask = np.zeros((7, 7), bool)
    mask[3, 3] = True
    assert dilate(mask, 1.0).sum() == 5  # the cell and its four edge neighbours
    assert dilate(mask, 1.5).sum() == 9  # corners at √2 ≈ 1.41 join
    assert dilate(mask, 2.0).sum() == 13  # (±2, 0) and (0, ±2) too
    assert not dilate(mask, 2.0)[1, 2]  # √5 > 2


def test_squared_distances_are_the_nearest_cells_within_the_radius():
    mask = np.zeros((7, 7), bool)
    mask[3, 3] = True
    d2 = squared_distances(mask, 2)
    assert d2[3, 3] == 0 and d2[3, 5] == 4 and d2[1, 2] == 5 and d2[2, 2] == 2
    assert d2[0, 0] == 9  # (3, 3) away: beyond the radius along both axes, 2·2² + 1
    rng = np.random.default_rng(3)
    for _ in range(20):  # a disc's dilation is the cells within its radius², squared
        mask = rng.random((23, 17)) < rng.uniform(0.01, 0.2)
        d2 = squared_distances(mask, 5)
        for radius in (1.0, 1.4, 2.0, 3.5, 5.0):
            np.testing.assert_array_equal(d2 <= radius * radius, dilate(mask, radius))


def costs_by_dilation(m: OccupancyMap, free_at=None) -> np.ndarray:
    """The cost field as the guide computed it before its distance pass: a dilation per
    near distance (the reference `OccupancyMap.costs` must equal)."""
    cfg, occupied = m.cfg, m.occupied
    blocked = dilate(occupied, cfg.blocked_m / cfg.cell_m)
    if free_at is not None:
        i, j = m.cell(free_at)
        r = math.ceil(cfg.blocked_m / cfg.cell_m)
        blocked[max(i - r, 0) : i + r + 1, max(j - r, 0) : j + r + 1] = False
    if cfg.near_falloff:
        dist = np.where(occupied, 0.0, np.inf)
        for k in range(1, math.floor(cfg.near_m / cfg.cell_m) + 1):
            dist[np.isinf(dist) & dilate(occupied, k)] = k * cfg.cell_m
        cost = 1.0 + cfg.near_cost * np.clip(1.0 - dist / cfg.near_m, 0.0, 1.0)
    else:
        cost = np.where(dilate(occupied, cfg.near_m / cfg.cell_m), 1.0 + cfg.near_cost, 1.0)
    cost[blocked] = np.inf
    return cost


def test_costs_equal_the_dilations_bit_for_bit_and_follow_the_map():
    rng = np.random.default_rng(5)
    configs = [
        GuideConfig(),
        GuideConfig(near_falloff=False),
        GuideConfig(blocked_m=0.6, near_m=0.4),
    ]
    for cfg in configs:
        m = OccupancyMap(np.array([-2.0, -7.0]), np.array([14.0, 7.0]), cfg)
        for _ in range(6):  # the map changes between calls: the cached fields must follow
            m.score[:] = np.where(rng.random(m.score.shape) < 0.03, 2, -1)
            free_at = rng.uniform((-2, -7), (14, 7))
            np.testing.assert_array_equal(m.costs(free_at), costs_by_dilation(m, free_at))
            np.testing.assert_array_equal(m.costs(), costs_by_dilation(m))


def astar_by_tuples(cost: np.ndarray, start, goal):
    """A* as the guide ran it before flat indices (cells as (i, j), dicts, bounds checks):
    the reference whose ties `astar` must break alike."""
    h, w = cost.shape
    best, parent, heap, closed = {start: 0.0}, {start: None}, [(0.0, 0.0, start)], set()
    moves = [(-1, 0, 1.0), (1, 0, 1.0), (0, -1, 1.0), (0, 1, 1.0)]
    moves += [(-1, -1, math.sqrt(2)), (-1, 1, math.sqrt(2)), (1, -1, math.sqrt(2))]
    moves += [(1, 1, math.sqrt(2))]
    while heap:
        _, g, cell = heapq.heappop(heap)
        if cell == goal:
            path = []
            while cell is not None:
                path.append(cell)
                cell = parent[cell]
            return path[::-1]
        if cell in closed:
            continue
        closed.add(cell)
        for di, dj, length in moves:
            ni, nj = cell[0] + di, cell[1] + dj
            if not (0 <= ni < h and 0 <= nj < w) or cost[ni, nj] == math.inf:
                continue
            ng = g + length * cost[ni, nj]
            if ng < best.get((ni, nj), math.inf):
                best[(ni, nj)], parent[(ni, nj)] = ng, cell
                a, b = abs(ni - goal[0]), abs(nj - goal[1])
                octile = max(a, b) + (math.sqrt(2) - 1.0) * min(a, b)
                heapq.heappush(heap, (ng + octile, ng, (ni, nj)))
    return None


def test_astar_finds_the_very_path_of_the_tuple_keyed_search():
    rng = np.random.default_rng(11)
    for k in range(30):  # uniform costs have many equal paths: the ties decide
        cost = np.where(rng.random((30, 20)) < 0.25, np.inf, 1.0)
        if k % 2:
            cost[np.isfinite(cost)] = rng.choice([1.0, 1.4, 2.2, 3.0], np.isfinite(cost).sum())
        start, goal = (0, 0), (29, 19)
        cost[start] = cost[goal] = 1.0
        assert astar(cost, start, goal) == astar_by_tuples(cost, start, goal)


def test_deblend_moves_an_edge_blend_onto_the_near_surface_and_keeps_the_rest():
    inf = math.inf
    nearest = np.array([5.0, 5.0, 3.2, 2.0, 2.0, inf, inf, inf, 4.0])
    np.testing.assert_array_equal(
        deblend(nearest, 1, 0.15), [5.0, 5.0, 2.0, 2.0, 2.0, inf, inf, inf, 4.0]
    )  # 3.2 m between a column at 2 m and a wall at 5 m was neither
    np.testing.assert_array_equal(deblend(nearest, 0, 0.15), nearest)
    ramp = np.array([2.0, 2.1, 2.2, 2.3, 2.4])  # a wall seen at a slant: no edge
    np.testing.assert_array_equal(deblend(ramp, 1, 0.15), ramp)


def test_astar_goes_round_a_wall_through_its_gap_at_the_cheapest_cost():
    cost = np.ones((5, 5))
    cost[2, :4] = np.inf  # a wall across row 2, open at column 4
    path = astar(cost, (0, 0), (4, 0))
    assert path[0] == (0, 0) and path[-1] == (4, 0)
    assert (2, 4) in path and all(np.isfinite(cost[c]) for c in path)
    steps = [math.hypot(a[0] - b[0], a[1] - b[1]) for a, b in itertools.pairwise(path)]
    # to the gap (2, 4): 2 diagonals and 2 straight moves, and the same on to (4, 0)
    assert sum(steps) == pytest.approx(4 * SQ2 + 4)
    cost[2, 4] = np.inf
    assert astar(cost, (0, 0), (4, 0)) is None  # sealed off


def test_astar_pays_the_cost_of_the_cells_it_enters():
    cost = np.ones((3, 5))
    cost[1, 1:4] = 10.0  # the straight line is dear; the detour through row 0 is not
    path = astar(cost, (1, 0), (1, 4))
    assert all(c[0] != 1 for c in path[1:-1])
    total = sum(math.hypot(a[0] - b[0], a[1] - b[1]) * cost[b] for a, b in itertools.pairwise(path))
    assert total == pytest.approx(2 * SQ2 + 2)  # up, two along, down


def test_a_frame_marks_its_surface_and_clears_the_ray_before_it():
    cfg = GuideConfig(cell_m=0.25, max_range_m=6.0)
    m = OccupancyMap(np.array([-1.0, -1.0]), np.array([7.0, 4.0]), cfg)
    # two image columns: a surface 2 m straight ahead, and one ray that meets nothing
    nearest, lateral = np.array([2.0, np.inf]), np.array([0.0, 0.5])
    m.observe((0.0, 0.0, 0.0), nearest, lateral)
    assert m.score[m.cell((2.0, 0.0))] == cfg.hit_score
    assert m.score[m.cell((1.0, 0.0))] == -cfg.pass_score  # passed on the way there
    assert m.score[m.cell((2.6, 0.0))] == 0  # behind the surface: unknown
    far = 4.0 / math.sqrt(1.25) * np.array([1.0, 0.5])  # 4 m along the empty ray
    assert m.score[m.cell(far)] == -cfg.pass_score
    assert m.occupied.sum() == 1


def test_a_surface_seen_through_often_enough_is_erased():
    cfg = GuideConfig()
    m = OccupancyMap(np.array([-1.0, -1.0]), np.array([7.0, 1.0]), cfg)
    m.observe((0.0, 0.0, 0.0), np.array([2.0]), np.array([0.0]))
    assert m.occupied[m.cell((2.0, 0.0))]
    m.observe((0.0, 0.0, 0.0), np.array([3.0]), np.array([0.0]))  # it was not there
    assert m.occupied[m.cell((2.0, 0.0))]  # 2 − 1: one look through is not enough
    m.observe((0.0, 0.0, 0.0), np.array([3.0]), np.array([0.0]))
    assert not m.occupied[m.cell((2.0, 0.0))]
    assert m.score[m.cell((3.0, 0.0))] == 2 * cfg.hit_score


def test_costs_block_near_surfaces_but_never_round_the_uav():
    cfg = GuideConfig(cell_m=0.25, blocked_m=0.5, near_m=1.0, near_cost=2.0)
    m = OccupancyMap(np.array([0.0, 0.0]), np.array([4.0, 4.0]), cfg)
    m.score[m.cell((2.1, 2.1))] = 1
    cost = m.costs()
    assert cost[m.cell((2.1, 2.1))] == math.inf
    assert cost[m.cell((2.1 + 0.5, 2.1))] == math.inf  # two cells away: still within 0.5 m
    # near: 1 + 2·(1 − d/1 m) per metre, d in whole cells (diagonals rounded up)
    assert cost[m.cell((2.1 + 0.75, 2.1))] == pytest.approx(1.5)
    assert cost[m.cell((2.1 + 0.5, 2.1 + 0.5))] == pytest.approx(1.5)  # 2√2 cells → 3
    assert cost[m.cell((2.1 + 1.0, 2.1))] == 1.0  # at near_m: nothing added
    assert cost[m.cell((2.1 + 1.25, 2.1))] == 1.0
    assert np.isfinite(m.costs(free_at=(2.1, 2.1))[m.cell((2.1, 2.1))])
    stepped = OccupancyMap(m.origin, np.array([4.0, 4.0]), replace(cfg, near_falloff=False))
    stepped.score[:] = m.score
    assert stepped.costs()[m.cell((2.1 + 0.75, 2.1))] == 3.0  # the whole near band alike


def test_routes_keep_to_the_middle_of_a_corridor_where_the_cost_falls_off():
    # a corridor between two walls, 2.25 m apart centre to centre; start and goal off-centre
    routes = {}
    for falloff in (True, False):
        m = OccupancyMap(
            np.array([0.0, 0.0]), np.array([8.0, 2.5]), GuideConfig(near_falloff=falloff)
        )
        for x in np.arange(0.0, 8.0, 0.25):
            m.score[m.cell((x, 0.1))] = m.score[m.cell((x, 2.4))] = 1  # cells j = 0 and 9
        cells = astar(m.costs(), m.cell((0.5, 0.8)), m.cell((7.5, 0.8)))
        routes[falloff] = {j for _, j in cells[2:-2]}
        if falloff:  # 1.25 m falloff: 1 + 2·(1 − d/1.25) for d = 0.5, 0.75, 1.0 m
            np.testing.assert_allclose(m.costs()[10, 2:8], [2.2, 1.8, 1.4, 1.4, 1.8, 2.2])
    assert routes[True] == {4}  # into the cheapest cells, the corridor's middle
    assert routes[False] == {3}  # the whole corridor costs alike: straight on, off-centre


def wall_scene(tmp_path) -> str:
    """A wall across the arena at x = 9, open only for y > 4, with a recess in front of
    it round the start–goal line: a greedy flight goes in and cannot turn round."""
    doc = {
        "start": [2.0, 0.0, 0.0],
        "goal": [14.0, 0.0],
        "columns": [],
        "walls": [[9.0, -7.5, 9.0, 4.0], [6.0, -2.0, 9.0, -2.0], [6.0, 2.0, 9.0, 2.0]],
    }
    path = tmp_path / "recess.json"
    path.write_text(json.dumps(doc))
    return str(path)


def test_the_guide_leads_round_a_barrier_the_shield_alone_circles_in_front_of(tmp_path):
    env = UavNavEnv(scene_file=wall_scene(tmp_path), randomize_appearance=False, max_steps=120)
    try:
        shielded = fly(env, ShieldedPolicy(TowardGoal()), seed=0)
        guided_policy = GuidedPolicy(TowardGoal())
        guided = fly(env, ShieldedPolicy(guided_policy), seed=0)
    finally:
        env.close()
    assert shielded.event == "timeout"  # in and out of the recess until the steps run out
    assert guided.event == "goal"
    assert guided.steps < 60  # round the open end (≈ 26 m), not a search of the arena
    assert guided_policy.guided > 0 and guided_policy.plans > 0
    assert guided.xy[:, 1].max() > 4.0  # it went through the opening


def test_the_guide_keeps_the_true_pose_and_leaves_a_clear_line_alone(tmp_path):
    doc = {"start": [3.0, -1.0, 0.3], "goal": [20.0, 2.0], "columns": [[8.0, 4.0, 0.4]]}
    path = tmp_path / "open.json"
    path.write_text(json.dumps(doc))
    env = UavNavEnv(scene_file=str(path), randomize_appearance=False, max_steps=80)
    inner = TowardGoal()
    guided = GuidedPolicy(inner)
    errors = []
    try:
        guided.reset(0)
        obs, info = env.reset(seed=0)
        x0, y0, _ = doc["start"]
        line = math.atan2(2.0 - y0, 20.0 - x0)  # the map's x axis: start → goal
        for _ in range(30):
            action = guided.act(obs)
            gx, gy, gyaw = guided.pose
            truth = info["pose"]  # the pose the decision was made at
            wx = x0 + gx * math.cos(line) - gy * math.sin(line)
            wy = y0 + gx * math.sin(line) + gy * math.cos(line)
            errors.append(
                max(
                    abs(wx - truth[0]),
                    abs(wy - truth[1]),
                    abs(math.remainder(gyaw + line - truth[2], math.tau)),
                )
            )
            np.testing.assert_array_equal(inner.goals[-1], obs["goal"])  # the real goal
            obs, _, terminated, truncated, info = env.step(action)
            if terminated or truncated:
                break
    finally:
        env.close()
    assert max(errors) < 1e-3
    assert guided.guided == 0 and guided.plans == 0  # nothing ever lay on the line


def test_oda_eval_guide_flies_bare_and_guided_and_refuses_the_escape_beside_it(tmp_path):
    out = tmp_path / "ev"
    args = ["apf", "--no-baselines", "--guide", "--flights", "2", "--max-steps", "6"]
    doc = eval_results(out, *args, "--scenes", "horizontal")
    assert [r["policy"] for r in doc["rows"]] == ["apf", "apf + guide + shield"]
    assert doc["meta"]["sources"]["apf + guide + shield"] == "apf"
    assert "--guide" in doc["meta"]["command"]
    both = CliRunner().invoke(app, ["eval", *args, "--escape", "--out", str(out)])
    assert both.exit_code != 0
    assert "--guide and --escape" in both.output


def test_with_shield_and_guide_each_policy_flies_bare_shielded_then_guided():
    from actors.eval.campaign import _variants

    a, b = TowardGoal(), TowardGoal()
    b.name = "other"
    names = [p.name for p in _variants([a, b], shield=True, guide=True)]
    assert names == [
        "toward", "toward + shield", "toward + guide + shield",
        "other", "other + shield", "other + guide + shield",
    ]  # fmt: skip
    assert [p.name for p in _variants([a], shield=False, guide=False)] == ["toward"]


def test_the_fence_is_the_airspace_ends_in_the_uav_frame():
    guided = GuidedPolicy(Straight())
    guided.reset(0)
    assert guided.fence_points(100.0).shape == (0, 2)  # no airspace before the first decision
    sky = quantize(np.full((120, 160), 100.0, np.float32))
    guided.act({"depth": np.stack([sky] * 4), "goal": np.array([0.5, 0, 10.0, 0], np.float32)})
    # the airspace: x from 2 m behind the start to 2 m past the goal (−2…12), y within ±7
    behind = guided.fence_points(3.0)  # from the start only the near end is within 3 m
    np.testing.assert_allclose(behind[:, 0], -2.0)
    assert len(behind) == 89  # y = −2.2 … 2.2 every 5 cm: √(3² − 2²) = 2.24
    assert np.abs(behind[:, 1]).max() == pytest.approx(2.2)
    guided.odometry.pose = (11.0, 0.0, math.pi / 2)  # 1 m short of the far end, heading for +y
    ahead = guided.fence_points(1.5)  # |y| < √(1.5² − 1²) = 1.12: 45 points
    assert len(ahead) == 45
    np.testing.assert_allclose(ahead[:, 1], -1.0, atol=1e-12)  # 1 m to its right
    assert ahead[:, 0].min() == pytest.approx(-1.1) and ahead[:, 0].max() == pytest.approx(1.1)
    off = GuidedPolicy(Straight(), GuideConfig(fence_ends=False))
    off.reset(0)
    off.act({"depth": np.stack([sky] * 4), "goal": np.array([0.5, 0, 10.0, 0], np.float32)})
    assert off.fence_points(100.0).shape == (0, 2)


def test_the_shield_keeps_a_guided_flight_inside_the_airspace_ends(tmp_path):
    # nothing in the way, the goal 2.5 m off the straight line: flying straight on misses it
    doc = {"start": [2.0, 0.0, 0.0], "goal": [18.0, 2.5], "columns": []}
    path = tmp_path / "open.json"
    path.write_text(json.dumps(doc))
    line = math.atan2(2.5, 16.0)
    fence = math.hypot(16.0, 2.5) + GuideConfig().overshoot_m  # the far end, along the line
    env = UavNavEnv(scene_file=str(path), randomize_appearance=False, max_steps=80)
    try:
        fenced = fly(env, ShieldedPolicy(GuidedPolicy(Straight())), seed=0)
        unfenced = fly(
            env, ShieldedPolicy(GuidedPolicy(Straight(), GuideConfig(fence_ends=False))), seed=0
        )
    finally:
        env.close()
    along = lambda xy: (xy[:, 0] - 2.0) * math.cos(line) + xy[:, 1] * math.sin(line)  # noqa: E731
    assert unfenced.event == "out_of_bounds" and along(unfenced.xy).max() > fence
    assert fenced.event != "out_of_bounds"
    assert along(fenced.xy).max() < fence - 0.5  # turned back before the end, with room
