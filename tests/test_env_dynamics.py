"""Motion, reward and episode end against hand-computed numbers (tables 4.1, 4.2)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from actors.sim.env import UavNavEnv


def scene(tmp_path, start, goal=(28.0, 0.0), columns=(), walls=()):
    path = tmp_path / "scene.json"
    doc = {"start": list(start), "goal": list(goal), "columns": [list(c) for c in columns]}
    doc["walls"] = [list(w) for w in walls]
    path.write_text(json.dumps(doc))
    env = UavNavEnv(scene_file=str(path), randomize_appearance=False)
    env.reset(seed=0)
    return env


def test_straight_step_moves_half_a_metre_and_shapes_reward(tmp_path):
    env = scene(tmp_path, (5.0, 0.0, 0.0))
    obs, r, term, trunc, info = env.step(2)
    assert info["pose"] == pytest.approx((5.5, 0.0, 0.0))
    assert r == pytest.approx(10 * 0.5 - 0.2)  # 10·(d_{t−1} − d_t) − 0.2 with d 23 → 22.5
    assert not term and not trunc and info["event"] is None
    assert obs["goal"] == pytest.approx([0.5, 0.0, 22.5, 0.0], abs=1e-5)


def test_turn_follows_the_unicycle_arc(tmp_path):
    env = scene(tmp_path, (5.0, 0.0, 0.0))
    _, r, *_, info = env.step(4)  # +π/4 rad/s for 1 s
    rho = 0.5 / (math.pi / 4)  # turning radius 0.6366 m
    x, y, yaw = info["pose"]
    assert (x, y, yaw) == pytest.approx(
        (5.0 + rho * math.sin(math.pi / 4), rho * (1 - math.cos(math.pi / 4)), math.pi / 4)
    )
    d0, d1 = 23.0, math.hypot(28.0 - x, y)
    assert r == pytest.approx(10 * (d0 - d1) - 0.2)
    _, *_, info = env.step(0)  # −π/4 rad/s undoes the heading
    assert info["pose"][2] == pytest.approx(0.0, abs=1e-12)


def test_collision_within_half_a_metre_ends_with_minus_100(tmp_path):
    env = scene(tmp_path, (5.0, 0.0, 0.0), columns=[(6.4, 0.0, 0.4)])  # surface at 6.0
    _, r, term, trunc, info = env.step(2)  # to x = 5.5: exactly 0.5 m, not yet within
    assert info["event"] is None
    _, r, term, trunc, info = env.step(2)
    assert (r, term, trunc, info["event"]) == (-100.0, True, False, "collision")
    assert info["pose"][0] < 5.56  # stopped where the clearance was first broken


def test_no_tunnelling_through_a_thin_column(tmp_path):
    # both ends of the step are 0.527 m from the surface; the middle of the path is 0.47 m
    env = scene(tmp_path, (5.0, 0.0, 0.0), columns=[(5.25, 0.52, 0.05)])
    _, r, term, _, info = env.step(2)
    assert info["event"] == "collision" and term and r == -100.0


def test_wall_collision(tmp_path):
    env = scene(tmp_path, (10.0, 6.8, math.pi / 2))  # the side wall's surface is y = 7.4
    _, r, term, _, info = env.step(2)
    assert info["event"] == "collision" and r == -100.0 and term


def test_out_of_bounds_through_the_open_end(tmp_path):
    env = scene(tmp_path, (0.6, 0.0, math.pi))
    env.step(2)
    _, r, term, _, info = env.step(2)  # x = −0.4
    assert info["event"] == "out_of_bounds" and r == -100.0 and term


def test_goal_within_one_metre_gives_1000(tmp_path):
    env = scene(tmp_path, (26.6, 0.0, 0.0))  # 1.4 m short of the goal
    _, r, term, trunc, info = env.step(2)
    assert (r, term, trunc, info["event"]) == (1000.0, True, False, "goal")


def test_dynamic_columns_move_and_collide(tmp_path):
    env = scene(tmp_path, (5.0, 0.0, 0.0), columns=[(8.0, 2.0, 0.3, 0.0, -0.5)])
    cols_before = env._cols[0, :2].copy()
    env.step(2)
    assert env._cols[0, :2] == pytest.approx(cols_before + np.array([0.0, -0.5]))
    events = [env.step(2)[-1]["event"] for _ in range(6)]
    assert "collision" in events  # the column came down into the flight line


def test_depth_matches_intrinsics_on_the_floor_and_a_column(tmp_path):
    env = UavNavEnv(scene="random", obs_mode="rgb")
    env.reset(seed=0)
    k = env.intrinsics
    _, depth = env.camera.render(1.0, 0.0, math.pi)  # looking out of the open end: floor
    for v in (80, 100, 119):  # floor at 1 m below the camera: z = h·fy / (v − cy)
        assert np.median(depth[v]) == pytest.approx(1.0 * k[1, 1] / (v - k[1, 2]), rel=0.02)
    env.close()
    one = scene(tmp_path, (2.0, 0.0, 0.0), columns=[(10.0, 2.0, 0.5)])
    _, depth = one.camera.render(2.0, 0.0, 0.0)
    u = k[0, 2] - k[0, 0] * 2.0 / 8.0  # the column's centre projects to u ≈ 53.5
    z = (math.hypot(8.0, 2.0) - 0.5) * math.cos(math.atan2(2.0, 8.0))  # 7.51 m
    assert depth[40, round(u)] == pytest.approx(z, rel=0.02)
    assert depth[40, round(u) + 20] > 20.0  # beside it: far


def test_moving_columns_bounce_back_inside(tmp_path):
    env = scene(tmp_path, (2.0, 0.0, 0.0), columns=[(10.0, 6.0, 0.3, 0.0, 0.4)])
    ys = []
    for _ in range(12):
        env.step(4 if env.steps % 2 else 0)  # weave, staying near the start
        ys.append(env._cols[0, 1])
    assert max(ys) < 7.5 - 0.3  # never into the wall
    assert ys[-1] < ys[2]  # it turned round
