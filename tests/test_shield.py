"""The depth shield (actors/avoid/shield.py): geometry on hand-computed numbers, the choice
rules, and real flights in the real env."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import torch

from actors.avoid.shield import (
    Shield,
    ShieldConfig,
    ShieldedPolicy,
    _nearest_distance,
    action_tree,
    column_surfaces,
    leaf_poses,
    move_points,
    out_of_view,
    surface_points,
    thicken,
    way_out_clearances,
)
from actors.eval.flights import fly
from actors.sim.env import UavNavEnv
from actors.sim.spec import CameraConfig, intrinsics
from common.depth_codec import dequantize, quantize
from tests.eval_cli import eval_results

torch.set_num_threads(1)
K = intrinsics(CameraConfig())
F, CX, CY = K[0, 0], K[0, 2], K[1, 2]
H, W = 120, 160
FAR = np.full((H, W), 100.0, np.float32)  # the sky: the far plane


def floor_only() -> np.ndarray:
    """Depth of the bare floor seen from 1 m: rows below the horizon, sky above."""
    d = FAR.copy()
    for v in range(H):
        if v > CY:
            d[v, :] = 1.0 / ((v - CY) / F)  # the ray meets z = 0 at this forward distance
    return d


def wall(depth_m: float, cols: slice = slice(None)) -> np.ndarray:
    """The floor, plus a surface `depth_m` ahead filling the image columns `cols`."""
    d = floor_only()
    d[:, cols] = np.minimum(d[:, cols], depth_m)
    return d


class Fixed:
    """A policy that always wants one action and values actions by `q` (or has none)."""

    def __init__(self, action: int, q=None) -> None:
        self.action, self.q, self.name, self.seeds = action, q, "fixed", []

    def reset(self, seed: int) -> None:
        self.seeds.append(seed)

    def act(self, obs) -> int:
        return self.action

    def q_values(self, batch):
        return None if self.q is None else np.tile(np.asarray(self.q, float), (len(batch), 1))


def obs_of(depth_m: np.ndarray, d_goal: float = 20.0, theta: float = 0.0) -> dict:
    return {
        "depth": np.stack([quantize(depth_m)] * 4),
        "goal": np.array([0.5, 0.0, d_goal, theta], np.float32),
    }


def test_a_wall_ahead_becomes_one_point_per_image_column_and_the_floor_none():
    assert len(surface_points(quantize(floor_only()))) == 0  # floor and sky are not surfaces
    low = floor_only()
    kerb_top = int(np.ceil(CY + 0.6 * F / 2.0))  # the row where a 0.4 m kerb 2 m ahead ends
    low[kerb_top:, :] = np.minimum(low[kerb_top:, :], 2.0)
    assert len(surface_points(quantize(low))) == 0  # below the 0.5–1.5 m band: not looked at
    pts = surface_points(quantize(wall(2.0)))
    assert len(pts) == W
    stored = float(dequantize(quantize(np.float32(2.0))))  # 8 cm quantisation steps at 2 m
    assert stored == pytest.approx(2.0, abs=0.04) and pts[:, 0] == pytest.approx(stored)
    u = np.arange(W)
    assert pts[:, 1] == pytest.approx(-(u - CX) / F * pts[:, 0])  # left of centre is +y
    assert pts[0, 1] == pytest.approx(80 / F * stored)  # the left edge, 1.56 m left


def test_sky_read_near_never_becomes_a_surface():
    # the close-approach depth model reads the top rows of sky at ~1.2 m; a sky pixel 20
    # rows above the horizon would then sit at 1 + 20/f · 1.2 = 1.23 m: above the band
    sky_near = floor_only()
    sky_near[: int(CY)] = 1.2
    assert len(surface_points(quantize(sky_near))) == 0
    wide = ShieldConfig(max_height_m=1.5)  # the band this replaced lets it in
    assert len(surface_points(quantize(sky_near), wide)) == W
    # simulator depth: a vertical surface gives the same points with either band
    assert surface_points(quantize(wall(2.0))) == pytest.approx(
        surface_points(quantize(wall(2.0)), wide)
    )


def test_points_move_with_the_uav_along_the_exact_arc():
    ahead = np.array([[2.0, 0.0]])
    assert move_points(ahead, 0.0) == pytest.approx(np.array([[1.5, 0.0]]))
    # a hard left turn (π/4 rad/s for 1 s): radius 0.6366 m, end pose (0.4502, 0.1865, 45°)
    rho = 0.5 / (math.pi / 4)
    x, y = rho * math.sin(math.pi / 4), rho * (1 - math.cos(math.pi / 4))
    c = math.cos(math.pi / 4)
    expected = [c * (2.0 - x) + c * (0.0 - y), -c * (2.0 - x) + c * (0.0 - y)]
    assert move_points(ahead, math.pi / 4)[0] == pytest.approx(expected)
    assert expected == pytest.approx([0.9640, -1.2277], abs=1e-4)  # now ahead and to the right


def test_the_look_ahead_tree_holds_every_action_sequence():
    levels = action_tree(2)
    assert [lv.shape for lv in levels] == [(5, 10, 2), (25, 10, 2)]
    assert levels[0][2, -1] == pytest.approx([0.5, 0.0])  # straight: 0.5 m
    assert levels[1][2 * 5 + 2, -1] == pytest.approx([1.0, 0.0])  # straight, straight
    # node 4·5+0 = hard left then hard right: its second arc starts where the first ended
    first_end = levels[0][4, -1]
    start_of_second = levels[1][20, 0]
    assert np.hypot(*(start_of_second - first_end)) < 0.06  # one 5 cm sample apart


def test_margins_veto_flying_at_a_column_and_are_symmetric():
    point = np.array([[1.5, 0.0]])  # one surface point 1.5 m dead ahead
    one_step = Shield(ShieldConfig(horizon_steps=1)).margins(point)
    assert one_step[2] == pytest.approx(1.0)  # straight ends 0.5 m ahead, 1.0 m short of it
    # hard left ends at (0.4502, 0.1865): √(1.0498² + 0.1865²) = 1.0662 m from the point
    assert one_step[4] == pytest.approx(1.0662, abs=1e-3)

    shield = Shield(ShieldConfig(horizon_steps=2))
    assert np.all(np.isinf(shield.margins(np.zeros((0, 2)))))
    m = shield.margins(point)
    assert m[0] == pytest.approx(m[4]) and m[1] == pytest.approx(m[3])  # mirror images
    # straight first leaves no second step that keeps 0.75 m; any turn first does
    assert m[2] < shield.cfg.clearance_m < m[1] < m[0]


def test_each_seen_point_stands_for_obstacle_behind_it_along_its_ray():
    thick = thicken(np.array([[3.0, 4.0]]), 0.4)  # 5 m out along (0.6, 0.8)
    assert thick == pytest.approx(np.array([[3.0, 4.0], [3.12, 4.16], [3.24, 4.32]]))
    assert thicken(np.array([[3.0, 4.0]]), 0.0).shape == (1, 2)
    shield = Shield()
    near = np.array([[1.0, 0.0], [1.01, 0.01], [1.04, 0.0], [6.0, 0.0]])
    # one point per 5 cm cell, none beyond reach (1.5 m of path + 2 m straight + 0.75 m)
    assert shield.reach_m == pytest.approx(4.25)
    assert shield.nearby(near) == pytest.approx(np.array([[1.0, 0.0]]))


def test_a_way_out_is_a_clear_full_turn_circle_or_a_clear_straight():
    assert leaf_poses(1)[2] == pytest.approx([0.5, 0.0, 0.0])  # straight: 0.5 m on
    here = np.zeros((1, 3))
    # a point 1.5 m to the left: the left circle (centre (0, 0.6366)) passes 0.2268 m from
    # it, the right circle and the straight keep 1.5 m: the best way out has 1.5 m
    circle, straight = way_out_clearances(here, np.array([[0.0, 1.5]]), 2.0)
    assert circle == pytest.approx([1.5]) and straight == pytest.approx([1.5])
    # a point 1 m dead ahead blocks the straight; both circles keep √(1 + 0.6366²) − 0.6366
    circle, straight = way_out_clearances(here, np.array([[1.0, 0.0]]), 2.0)
    assert circle == pytest.approx([0.5488], abs=1e-3) and straight == pytest.approx([0.0])
    # 0.6 m beside the straight's far end: the straight is passable (0.6 > 0.55)
    _, straight = way_out_clearances(here, np.array([[2.0, 0.6]]), 2.0)
    assert straight == pytest.approx([0.6])
    assert all(np.isinf(w).all() for w in way_out_clearances(here, np.zeros((0, 2)), 2.0))


def pocket(x0: float) -> np.ndarray:
    """Surface points of a U-shaped recess 2.4 m wide and 2 m deep whose mouth is x0 ahead."""
    xs = np.arange(x0, x0 + 2.0, 0.05)
    sides = [np.stack([xs, np.full_like(xs, side)], 1) for side in (1.2, -1.2)]
    back = np.stack([np.full(49, x0 + 2.0), np.linspace(-1.2, 1.2, 49)], 1)
    return np.concatenate([*sides, back])


def test_the_shield_turns_away_before_a_recess_too_narrow_to_turn_round_in():
    # 2.4 m is clear for three steps, but a U-turn needs 1.27 m + 2 × 0.75 m and the back
    # wall closes every straight: no way out inside
    points = pocket(1.5)
    shield = Shield()
    assert (shield.margins(points) > shield.cfg.clearance_m).all()  # every path: clear
    assert shield.with_way_out(points).tolist() == [True, False, False, False, True]
    q = [1.0, 3.0, 9.0, 3.0, 2.0]  # the policy wants straight in
    assert ShieldedPolicy(Fixed(2, q))._choose(obs_of(floor_only()), 2, points) == 4
    plain = ShieldedPolicy(Fixed(2, q), ShieldConfig(way_out=False))
    assert plain._choose(obs_of(floor_only()), 2, points) == 2  # the plain shield flies in
    # with no way out anywhere, the plain margins decide (straight stays)
    deep = pocket(1.0)
    assert not shield.with_way_out(deep).any()
    assert ShieldedPolicy(Fixed(2, q))._choose(obs_of(floor_only()), 2, deep) == 2


def test_one_assessment_answers_every_clearance_and_the_goal():
    # the fallback asks again at a lower clearance without a second pass over the points
    points, shield = pocket(1.5), Shield()
    seen = shield.assess(points)
    assert seen.onto_goal == [] and seen.margins.tolist() == shield.margins(points).tolist()
    assert seen.with_way_out(shield.cfg.clearance_m).tolist() == [True, False, False, False, True]
    # at 0.6 m the gentle turns (1, 3) find room for a full-turn circle in the 2.4 m
    # recess, straight in still ends too deep; at 0.05 m everything has room
    assert seen.with_way_out(0.6).tolist() == [True, True, False, True, True]
    assert seen.with_way_out(0.05).all() and not seen.with_way_out(1.3).any()  # margins ≤ 1.2
    goal = np.array([1.8, 0.0])
    assert shield.assess(np.zeros((0, 2)), goal).onto_goal == shield.goal_actions(
        np.zeros((0, 2)), goal
    )


def test_goal_actions_are_the_first_moves_of_the_shortest_safe_paths_onto_the_goal():
    shield = Shield(ShieldConfig(horizon_steps=2))
    goal = np.array([1.8, 0.0])  # 1.3 m beyond the first step: reachable in two
    free = shield.goal_actions(np.zeros((0, 2)), goal)
    assert 2 in free and all(4 - a in free for a in free)  # straight, and mirror-symmetric
    assert shield.goal_actions(np.zeros((0, 2)), np.array([5.0, 0.0])) == []  # out of reach
    blocked = shield.goal_actions(np.array([[0.9, 0.0], [0.9, 0.1], [0.9, -0.1]]), goal)
    assert 2 not in blocked  # straight at the goal is straight through the column


def test_an_unsafe_choice_is_replaced_by_the_safe_action_the_policy_values_most():
    depth = wall(1.5, slice(70, 90))  # a 0.29 m wide surface 1.5 m ahead, in the middle
    q = [0.5, 3.0, 9.0, 2.0, 1.0]  # the policy loves straight, then the mild turns
    shielded = ShieldedPolicy(Fixed(2, q))
    shielded.reset(0)
    margins = shielded.shield.margins(surface_points(quantize(depth)))
    safe = [a for a in range(5) if margins[a] > shielded.shield.cfg.clearance_m]
    assert safe == [0, 4]  # only the hard turns clear it (by 0.94 m; mild ones by 0.73 m)
    assert margins[0] > margins[4]  # the right edge pixel sits a little off-centre (cx = 80)
    action = shielded.act(obs_of(depth))
    assert action == 4  # the safe action the policy values most
    assert shielded.overrides == 1
    # without action values: the safe action with the largest margin
    plain = ShieldedPolicy(Fixed(2))
    plain.reset(0)
    assert plain.act(obs_of(depth)) == 0


def test_a_safe_choice_is_kept_and_nothing_seen_is_forgotten_after_a_turn():
    shielded = ShieldedPolicy(Fixed(4))
    shielded.reset(7)
    depth = wall(3.0, slice(0, 10))  # a surface 3 m ahead at the left edge only
    assert shielded.act(obs_of(depth)) == 4 and shielded.overrides == 0
    seen = surface_points(quantize(depth))
    (remembered,) = shielded._memory
    assert remembered == pytest.approx(move_points(thicken(seen, 0.4), math.pi / 4))
    shielded.reset(8)
    assert shielded._memory == [] and shielded.policy.seeds == [7, 8]


def test_a_goal_in_reach_is_taken_even_when_the_policy_turns_away():
    shielded = ShieldedPolicy(Fixed(0, [5.0, 0.0, 1.0, 0.0, 0.0]))  # wants a hard right
    shielded.reset(0)
    # the goal 1.45 m ahead: straight or a mild turn enters its 1 m circle in one step
    assert shielded.shield.goal_actions(np.zeros((0, 2)), np.array([1.45, 0.0])) == [1, 2, 3]
    action = shielded.act(obs_of(floor_only(), d_goal=1.45, theta=0.0))
    assert action == 2  # of the three, the one the policy values most
    assert shielded.overrides == 1 and shielded.captures == 1


class TowardGoal(Fixed):
    """Turns towards the goal bearing θ, blind to obstacles."""

    def __init__(self) -> None:
        super().__init__(2)

    def act(self, obs) -> int:
        theta = float(obs["goal"][3])
        return int(np.clip(np.round(theta / (math.pi / 8)), -2, 2)) + 2


def test_the_shield_saves_a_straight_flight_from_the_column_on_its_line(tmp_path):
    path = tmp_path / "column.json"
    doc = {"start": [2.0, 0.0, 0.0], "goal": [12.0, 0.0], "columns": [[6.0, 0.0, 0.4]]}
    path.write_text(json.dumps(doc))
    env = UavNavEnv(scene_file=str(path), randomize_appearance=False, max_steps=60)
    try:
        bare = fly(env, TowardGoal(), seed=0)
        shielded_policy = ShieldedPolicy(TowardGoal())
        shielded = fly(env, shielded_policy, seed=0)
    finally:
        env.close()
    assert bare.event == "collision"  # straight into the column 3.1 m ahead
    assert shielded.event == "goal"  # round it, then back onto the goal
    assert shielded.overrides == shielded_policy.overrides > 0


def test_oda_eval_shield_flies_each_policy_bare_and_shielded_on_the_same_seeds(tmp_path):
    out = tmp_path / "ev"
    doc = eval_results(
        out, "apf", "--no-baselines", "--shield", "--flights", "2", "--max-steps", "6",
        "--scenes", "random",
    )  # fmt: skip
    assert [r["policy"] for r in doc["rows"]] == ["apf", "apf + shield"]
    assert doc["rows"][0]["overrides_per_flight"] == 0
    assert "--shield" in doc["meta"]["command"]
    assert doc["meta"]["policies"] == ["apf", "apf + shield"]
    assert doc["meta"]["sources"] == {"apf": "apf", "apf + shield": "apf"}  # for oda compare
    seeds = [(f["policy"], f["seed"]) for f in doc["flights"]]
    assert seeds == [(p, 1_000_000_000 + i) for p in ("apf", "apf + shield") for i in range(2)]
    assert "| apf + shield |" in (out / "results.md").read_text()


def test_side_memory_keeps_what_left_the_view_and_drops_what_is_back_in_it():
    # frame 0 sees a point 3 m ahead at the left edge (image column 0) and one 5 m dead
    # ahead; then four empty frames; five steps straight on, 2.5 m in all
    depth = floor_only()
    depth[:, 0] = np.minimum(depth[:, 0], 3.0)
    depth[:, 80] = np.minimum(depth[:, 80], 5.0)
    seen = surface_points(quantize(depth), ShieldConfig())
    edge = seen[np.argmax(seen[:, 1])]  # ≈ (3.0, 2.31): bearing 37.6°, just in view
    ahead = seen[np.argmin(np.abs(seen[:, 1]))]
    assert not out_of_view(np.array([edge, ahead])).any()
    for side, kept_edge in ((3, False), (6, True)):
        shielded = ShieldedPolicy(Fixed(2), ShieldConfig(thickness_m=0.0, side_memory_frames=side))
        shielded.reset(0)
        for frame in [depth] + [floor_only()] * 4:
            assert shielded.act(obs_of(frame)) == 2
        old = np.concatenate(shielded.remembered()[3:] or [np.zeros((0, 2))])
        # 2.5 m on, the edge point is at (0.5, 2.28): bearing 78°, out of view, remembered
        # only with side memory; the point ahead, now 2.5 m ahead, is in view and dropped
        assert (np.hypot(*(old - edge + [2.5, 0.0]).T).min(initial=9) < 1e-6) == kept_edge
        assert np.hypot(*(old - ahead + [2.5, 0.0]).T).min(initial=9) > 1.0


class Fenced(Fixed):
    """Fixed, with an airspace end 1.6 m ahead across the view (what a guide hands over)."""

    def fence_points(self, reach_m: float) -> np.ndarray:
        y = np.arange(-3.0, 3.0 + 1e-9, 0.05)
        return np.stack([np.full_like(y, 1.6), y], axis=1)


def test_the_shield_treats_the_policys_fence_as_a_surface():
    # the camera sees only the floor: straight on is safe, but not through a fence at 1.6 m
    # (straight, then two full turns, ends 1.14 m ahead: 0.46 m from it); the hard turns
    # clear it by 0.96 m and end beside a clear full-turn circle
    assert ShieldedPolicy(Fixed(2)).act(obs_of(floor_only())) == 2
    fenced = ShieldedPolicy(Fenced(2))
    assert fenced.act(obs_of(floor_only())) in (0, 4)
    assert fenced.overrides == 1
    assert fenced._memory[0].shape == (0, 2)  # the fence is handed over anew, not remembered


def test_with_no_safe_action_the_policys_choice_among_the_next_clearance_wins():
    # a corridor 0.65 m to the right and 0.9 m to the left of the UAV: nothing clears 0.75 m
    along = np.arange(-1.0, 5.0, 0.05)
    points = np.concatenate(
        [
            np.stack([along, np.full_like(along, 0.9)], 1),
            np.stack([along, np.full_like(along, -0.65)], 1),
        ]
    )
    obs = obs_of(floor_only())
    legacy = ShieldedPolicy(Fixed(2), ShieldConfig(fallback_clearances_m=()))
    margins = legacy.shield.margins(points)
    assert margins.max() < 0.75 and margins[2] == pytest.approx(0.65)  # straight on: 0.65 m
    assert int(np.argmax(margins)) == 3  # a mild left edges it, by a millimetre
    assert legacy._choose(obs, 2, points) == 3  # the largest margin, whatever the policy
    tiered = ShieldedPolicy(Fixed(2))  # 0.6 m next: straight and the mild left keep it
    assert tiered._choose(obs, 2, points) == 2  # the policy's own choice
    # a hard left (0.53 m) is not among them: the one of them the policy values most
    assert ShieldedPolicy(Fixed(4, [0, 0, 5.0, 1.0, 9.0]))._choose(obs, 4, points) == 2


def wall_like_points(rng: np.random.Generator) -> np.ndarray:
    """Points as the shield sees them: a few walls and columns (5 cm apart, thickened 0.2
    and 0.4 m along their rays), some scatter, and a point or two beyond the table."""
    parts = []
    for _ in range(rng.integers(1, 5)):
        a, b = rng.uniform(-4.5, 4.5, 2), rng.uniform(-4.5, 4.5, 2)
        n = max(2, int(np.hypot(*(b - a)) / 0.05))
        parts.append(a + np.linspace(0, 1, n)[:, None] * (b - a))
    parts.append(rng.uniform(-4.5, 4.5, (rng.integers(0, 40), 2)))
    parts.append(rng.uniform(4.4, 6.0, (rng.integers(0, 3), 2)) * rng.choice([-1, 1], 2))
    points = np.concatenate(parts)
    points = points[np.hypot(*points.T) > 0.05]
    return thicken(points, 0.4)


def test_the_tabled_lookahead_gives_the_one_by_one_distances_to_the_last_bit():
    shield = Shield()
    rng = np.random.default_rng(7)
    for k in range(25):
        points = wall_like_points(rng)
        if k == 0:  # hand-computable: one point 2.5 m dead ahead
            points = np.array([[2.5, 0.0]])
        clear, circle, straight = shield._measure(points)
        for level, samples in enumerate(shield.levels):
            one_by_one = _nearest_distance(samples, points)
            if level:
                one_by_one = np.minimum(np.repeat(clear[level - 1], 5), one_by_one)
            assert np.array_equal(clear[level], one_by_one), level
        ref_circle, ref_straight = way_out_clearances(shield.leaves, points, 2.0)
        assert np.array_equal(circle, ref_circle) and np.array_equal(straight, ref_straight)
        if k == 0:  # three steps straight on (leaf 62) end at (1.5, 0), 1 m short of it:
            assert clear[0][2] == 2.0  # the first step's nearest sample, (0.5, 0), is 2 m off
            assert straight[62] == 0.0  # the straight on from there runs through the point
            assert circle[62] == pytest.approx(math.hypot(1.0, 0.6366) - 0.6366, abs=1e-3)
    empty = shield._measure(np.zeros((0, 2)))
    assert all(np.isinf(v).all() for v in [*empty[0], empty[1], empty[2]])


def test_nearby_keeps_each_cells_first_point_in_order():
    shield = Shield()
    points = np.array([[1.01, 0.01], [-0.0, 0.5], [1.02, 0.02], [0.0, 0.51], [9.0, 0.0]])
    # (1.01, 0.01) and (1.02, 0.02) share a 5 cm cell, −0 and 0 are one: first ones kept
    np.testing.assert_array_equal(shield.nearby(points), points[[0, 1]])


def test_column_surfaces_shared_by_guide_and_shield_follow_the_band_and_the_frame():
    depth = FAR.copy()
    depth[int(CY) + 20 :, 70:90] = 2.0  # low on a surface 2 m off: 0.5–1.0 m above the floor
    depth[: int(CY) - 20, 10:20] = 2.0  # high up, above the horizon: outside the default band
    frame = quantize(depth)
    nearest, _ = column_surfaces(frame, ShieldConfig())
    nearest[:] = 0.0  # a caller's change must not reach the next caller
    again, _ = column_surfaces(frame, ShieldConfig())
    assert np.isfinite(again[70:90]).all() and np.isinf(again[10:20]).all()
    tall, _ = column_surfaces(frame, ShieldConfig(max_height_m=2.0))  # another band
    assert np.isfinite(tall[10:20]).all()
    other = frame.copy()
    other[:, 70:90] = quantize(FAR)[:, 70:90]  # another frame
    assert np.isinf(column_surfaces(other, ShieldConfig())[0][70:90]).all()
