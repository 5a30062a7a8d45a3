"""Scene layouts: drawn from the seed only, as dense as asked, clear errors for bad input."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from actors.sim.scenes import (
    CLEAR_RADIUS_M,
    HALF_WIDTH_M,
    SCENES,
    Layout,
    SceneError,
    load_scene_file,
    make_layout,
)

EXAMPLE = Path(__file__).parents[1] / "actors" / "sim" / "scenes" / "slalom.json"


@pytest.mark.parametrize("name", SCENES)
def test_same_seed_same_layout_other_seed_other_layout(name):
    a = make_layout(name, np.random.default_rng(7))
    b = make_layout(name, np.random.default_rng(7))
    c = make_layout(name, np.random.default_rng(8))
    assert a == b and a != c


@pytest.mark.parametrize("name", SCENES)
def test_start_and_goal_are_clear_and_far_apart(name):
    for seed in range(5):
        lay = make_layout(name, np.random.default_rng(seed))
        for px, py in (lay.start[:2], lay.goal):
            gaps = [math.hypot(c.x - px, c.y - py) - c.r for c in lay.columns]
            assert min(gaps) >= CLEAR_RADIUS_M
        assert math.dist(lay.start[:2], lay.goal) > 25.0  # one end to the other
        assert all(abs(c.y) < HALF_WIDTH_M for c in lay.columns)


def test_random_has_at_least_15_columns_with_passable_gaps():
    for seed in range(10):
        cols = make_layout("random", np.random.default_rng(seed)).columns
        assert len(cols) >= 15
        for i, a in enumerate(cols):
            for b in cols[i + 1 :]:
                assert math.hypot(a.x - b.x, a.y - b.y) - a.r - b.r >= 1.2


def test_density_sweeps_the_column_count():
    counts = [len(make_layout("random", np.random.default_rng(0), d).columns) for d in (1, 4, 6)]
    assert counts[0] < counts[1] < counts[2]
    assert counts == [round(d * 4.5) for d in (1, 4, 6)]  # 450 m² arena
    grid = [len(make_layout("crowded", np.random.default_rng(0), d).columns) for d in (2, 4)]
    assert grid[0] < grid[1]
    assert make_layout("random", np.random.default_rng(0), 0.0).columns == ()


def test_crowded_is_a_regular_grid():
    cols = make_layout("crowded", np.random.default_rng(3)).columns
    xs, ys = sorted({round(c.x, 6) for c in cols}), sorted({round(c.y, 6) for c in cols})
    assert np.allclose(np.diff(xs), 2.5) and np.allclose(np.diff(ys), 2.5)


def test_horizontal_blocks_the_straight_line_and_leaves_one_way_round():
    lay = make_layout("horizontal", np.random.default_rng(0))
    # the straight start→goal line meets the pocket's back wall
    assert any(abs(c.y) < 1.0 and 12.0 < c.x < 20.0 for c in lay.columns)
    barrier_x = min(c.x for c in lay.columns if abs(c.y) > 3.0 and 11.0 < c.x < 17.0)
    ys = sorted(c.y for c in lay.columns if abs(c.x - barrier_x) < 1e-9)
    gaps = np.diff([-HALF_WIDTH_M, *ys, HALF_WIDTH_M])
    assert gaps.max() > 2.5  # the one way through, next to a wall


def _barrier_rows(lay):
    """x positions holding ≥ 8 columns: a barrier across the arena."""
    xs = [round(c.x, 6) for c in lay.columns]
    return [x for x in set(xs) if xs.count(x) >= 8]


def test_train_mixes_walls_grids_barriers_and_traps_each_passable():
    kinds = {"walls": 0, "grid": 0, "barrier": 0, "trap": 0}
    for seed in range(400):
        lay = make_layout("train", np.random.default_rng(seed))
        rows = _barrier_rows(lay)
        if len(lay.walls) > 2:
            kinds["walls"] += 1
        elif len(rows) == 1:
            bx = rows[0]
            ys = sorted(c.y for c in lay.columns if abs(c.x - bx) < 1e-9)
            gaps = np.diff([-HALF_WIDTH_M, *ys, HALF_WIDTH_M]) - 0.6  # surface to surface
            assert gaps.max() >= 2.5 - 0.6 - 1e-6  # a way through the barrier
            back = [c for c in lay.columns if bx + 1.7 < c.x < bx + 3.3 and abs(c.y) < 4.1]
            wall_gap = max(gaps[0], gaps[-1])  # beside a side wall
            centre = (min(c.y for c in back) + max(c.y for c in back)) / 2 if back else 9.0
            if wall_gap >= gaps.max() - 1e-9 and abs(centre) < 1.6:
                kinds["trap"] += 1  # a recess on the goal line, the way through at a wall
            else:
                kinds["barrier"] += 1
        else:
            kinds["grid"] += 1
    # shares 0.35 / 0.15 / 0.3 / 0.2 (a barrier can also put its gap at a wall and a
    # recess near the middle: such layouts count as traps here)
    assert kinds["walls"] > 110 and kinds["grid"] > 40 and kinds["barrier"] > 70, kinds
    assert kinds["trap"] > 60, kinds


def test_the_trap_family_is_scene_horizontal_drawn_widely():
    from actors.sim.scenes import _train_trap_columns

    for seed in range(50):
        cols = _train_trap_columns(np.random.default_rng(seed), 4.0)
        rows = _barrier_rows(Layout("t", tuple(cols), (), (2.0, 0.0, 0.0), (28.0, 0.0)))
        assert len(rows) == 1 and 9.0 <= rows[0] <= 19.0
        bx = rows[0]
        ys = sorted(c.y for c in cols if abs(c.x - bx) < 1e-9)
        gaps = np.diff([-HALF_WIDTH_M, *ys, HALF_WIDTH_M]) - 0.6
        assert max(gaps[0], gaps[-1]) >= 2.5 - 0.9 - 0.6  # the way through, at a wall
        back = [c.y for c in cols if 1.7 < c.x - bx < 3.3 and abs(c.y) < 4.1]
        assert back and abs(min(back) + max(back)) / 2 <= 1.5 + 1e-9  # across the goal line


def test_dynamic_columns_move_and_others_do_not():
    assert any(c.vx or c.vy for c in make_layout("dynamic", np.random.default_rng(0)).columns)
    assert not any(c.vx or c.vy for c in make_layout("random", np.random.default_rng(0)).columns)


def test_unknown_scene_and_bad_density_name_the_value():
    with pytest.raises(SceneError, match="'forest'"):
        make_layout("forest", np.random.default_rng(0))
    with pytest.raises(SceneError, match="-1"):
        make_layout("random", np.random.default_rng(0), density=-1.0)


def test_example_scene_file_loads():
    lay = load_scene_file(EXAMPLE)
    assert lay.name == "slalom" and len(lay.columns) == 10
    assert lay.columns[-1].vy == -0.2  # a moving column
    assert len(lay.walls) == 4  # 2 side walls + 2 of the file


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("{not json", "not valid JSON"),
        ("[1, 2]", "JSON object"),
        ('{"start": [2, 0, 0]}', "missing key 'goal'"),
        ('{"start": [2, 0, 0], "goal": [28, 0], "trees": []}', "unknown key 'trees'"),
        ('{"start": [2, 0], "goal": [28, 0]}', "start"),
        ('{"start": [2, 0, 0], "goal": [28, 0], "columns": [[5, 0, "big"]]}', "columns\\[0\\]"),
        ('{"start": [2, 0, 0], "goal": [28, 0], "columns": [[5, 9, 0.3]]}', "outside the arena"),
        ('{"start": [2, 0, 0], "goal": [28, 0], "columns": [[2.3, 0, 0.3]]}', "within 0.5 m"),
        ('{"start": [2, 0, 0], "goal": [28, 0], "columns": [[5, 0, 9]]}', "radius 9"),
        ('{"start": [2, 0, 0], "goal": [40, 0]}', "goal"),
        ('{"start": [2, 0, 0], "goal": [28, 0], "walls": [[1, 2, 3]]}', "walls\\[0\\]"),
    ],
)
def test_malformed_scene_files_are_clear_errors(tmp_path, text, message):
    path = tmp_path / "bad.json"
    path.write_text(text)
    with pytest.raises(SceneError, match=message) as err:
        load_scene_file(path)
    assert "bad.json" in str(err.value)


def test_missing_scene_file_is_a_clear_error(tmp_path):
    with pytest.raises(SceneError, match="cannot be read"):
        load_scene_file(tmp_path / "nope.json")


def test_env_uses_the_scene_file(tmp_path):
    from actors.sim.env import UavNavEnv

    path = tmp_path / "mine.json"
    path.write_text(json.dumps({"start": [3, 1, 0.5], "goal": [20, -2], "columns": [[10, 0, 1]]}))
    env = UavNavEnv(scene_file=str(path))
    _, info = env.reset(seed=0)
    assert info["pose"] == (3.0, 1.0, 0.5) and info["scene"] == "mine"
    assert tuple(env.goal) == (20.0, -2.0)
    env.close()
    with pytest.raises(SceneError, match="'forest'"):
        UavNavEnv(scene="forest")
