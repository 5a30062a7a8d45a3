"""Thin and near things (issue 22, part 2): scene-thin's layouts, the per-pixel obstacle
widths the renderer's segmentation gives, the data set that adds them without changing
its other scenes, and the error by obstacle width and the thin-pole recall."""

from __future__ import annotations

import json

import numpy as np
import pytest

from actors.sim.camera import Camera
from actors.sim.dataset import DatasetConfig, build_dataset
from actors.sim.scenes import BOX_SIDES_M, CLEAR_RADIUS_M, POLE_RADII_M, make_layout
from depthsvc.data import Scene, load_split
from depthsvc.evaluate import evaluate_predictions, markdown_report


def test_thin_layouts_hold_poles_oblique_walls_and_boxes_clear_of_start_and_goal():
    for seed in range(20):
        a = make_layout("thin", np.random.default_rng(seed))
        assert a == make_layout("thin", np.random.default_rng(seed))  # one seed, one layout
        assert a.columns and all(c.r in POLE_RADII_M for c in a.columns)
        inner = a.walls[2:]  # after the two side walls
        boxes = [w for w in inner if w.thickness >= min(BOX_SIDES_M)]
        slanted = [w for w in inner if w.thickness < min(BOX_SIDES_M)]
        for w in slanted:  # 20–70° to the flight direction (x)
            angle = np.degrees(np.arctan2(abs(w.y1 - w.y0), abs(w.x1 - w.x0)))
            assert 20 - 1e-6 <= angle <= 70 + 1e-6
        assert all(w.thickness in BOX_SIDES_M for w in boxes)
        for c in a.columns:
            for px, py in (a.start[:2], a.goal):
                assert np.hypot(c.x - px, c.y - py) - c.r >= CLEAR_RADIUS_M


def test_a_pixel_on_a_pole_is_labelled_with_its_diameter(tmp_path):
    """One pole of radius 0.1 m 3 m dead ahead: the centre pixel reads 0.2 m wide and
    2.9 m deep; the frame is the same as render()'s; floor and sky read 0."""
    scene = tmp_path / "pole.json"
    scene.write_text(json.dumps({"start": [5, 0, 0], "goal": [28, 0], "columns": [[8, 0, 0.1]]}))
    cam = Camera(scene_file=str(scene), seed=0)
    try:
        rgb, depth, width = cam.render_widths(5.0, 0.0, 0.0)
        rgb2, depth2 = cam.render(5.0, 0.0, 0.0)
    finally:
        cam.close()
    h, w = width.shape
    assert width[h // 2, w // 2] == pytest.approx(0.2)
    assert depth[h // 2, w // 2] == pytest.approx(2.9, abs=0.02)
    assert width[-1, 0] == 0.0  # the floor at the bottom corner
    assert np.array_equal(rgb, rgb2) and np.array_equal(depth, depth2)
    assert {round(float(v), 3) for v in np.unique(width)} >= {0.0, 0.2, 30.2}  # + a side wall


def test_thin_scenes_join_the_data_set_without_changing_its_other_scenes(tmp_path):
    small = dict(train_scenes=1, val_scenes=1, test_scenes=1, frames=3)
    plain = build_dataset(DatasetConfig(str(tmp_path / "plain"), **small))
    thin = build_dataset(DatasetConfig(str(tmp_path / "thin"), **small, thin_train_scenes=1, thin_test_scenes=1))  # fmt: skip
    a, b = load_split(plain, "test", need_depth=True), load_split(thin, "test", need_depth=True)
    assert [s.kind for s in b] == ["train", "thin"] and b[1].name == "scene_250000"
    assert np.array_equal(a[0].rgb, b[0].rgb) and np.array_equal(a[0].depth, b[0].depth)
    assert b[1].width is not None and (b[1].width[(b[1].width > 0) & (b[1].width <= 0.4)]).size
    assert load_split(thin, "train")[1].width is None  # labels only where they are scored


def _scene(depth: np.ndarray, width: np.ndarray, kind: str) -> Scene:
    n = len(depth)
    return Scene("s", np.zeros((n, *depth.shape[1:], 3), np.uint8), np.zeros((n, 4, 4), np.float32), np.eye(3, dtype=np.float32), depth, width, kind)  # fmt: skip


def test_error_by_width_and_thin_pole_recall_on_hand_computed_numbers():
    gt = np.full((1, 4, 8), 4.0, np.float32)
    width = np.zeros((1, 4, 8), np.float32)
    width[0, 0, :4] = 0.2  # four pole pixels
    width[0, 1, :] = 30.0  # a wall row
    pred = gt.copy()
    pred[0, 0, :4] = (4.0, 4.8, 3.2, 6.0)  # rel errors 0, 0.2, 0.2, 0.5: three within 25 %
    r = evaluate_predictions([pred], [_scene(gt, width, "thin")], (0.2, 40.0))
    assert r["thin_pole_recall"] == {"recall": 0.75, "pixels": 4}
    bands = {tuple(b["width_m"]): b for b in r["by_width"]}
    assert bands[(0.2, 0.45)]["abs_rel"] == pytest.approx(0.9 / 4) and bands[(0.2, 0.45)]["pixels"] == 4  # fmt: skip
    assert bands[(4.0, 1e9)]["abs_rel"] == 0.0 and bands[(4.0, 1e9)]["pixels"] == 8
    assert r["abs_rel_by_scene"]["thin"] == pytest.approx(0.9 / 32)
    assert r["abs_rel_without_thin"] is None
    assert "Thin-pole recall" in markdown_report({"m": r}) and "**0.750** of 4 pixels" in markdown_report({"m": r})  # fmt: skip


def test_thin_pole_recall_by_distance_says_which_way_the_misses_go():
    gt = np.full((1, 4, 4), 4.0, np.float32)
    gt[0, 0] = 1.5  # a near pole (1–2 m band) in the first row, a farther one (4–8 m) below
    width = np.full((1, 4, 4), 0.2, np.float32)
    width[0, 2:] = 30.0  # and a wall, which is no pole
    pred = gt.copy()
    pred[0, 0] = (1.5, 2.7, 2.7, 1.0)  # near: one right, two read 1.8× too far, one 33 % too near
    pred[0, 1] = (4.0, 4.0, 4.0, 5.2)  # 4–8 m: three right, one 30 % too far
    r = evaluate_predictions([pred], [_scene(gt, width, "thin")], (0.2, 40.0))
    by = {tuple(b["band_m"]): b for b in r["thin_pole_by_distance"]}
    assert by[(1.0, 2.0)] == {"band_m": [1.0, 2.0], "recall": 0.25, "too_far": 0.5, "too_near": 0.25, "pixels": 4}  # fmt: skip
    assert by[(4.0, 8.0)]["recall"] == 0.75 and by[(4.0, 8.0)]["too_far"] == 0.25
    assert set(by) == {(1.0, 2.0), (4.0, 8.0)}  # bands without pole pixels are left out
    assert "| 1–2 | 0.250 | 0.500 | 0.250 | 4 |" in markdown_report({"m": r})
