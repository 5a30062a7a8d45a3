"""Flight videos on the real things: PyBullet flights written with cv2.VideoWriter and read
back with cv2.VideoCapture, one frame per step flown."""

from __future__ import annotations

import cv2
import numpy as np

from actors.eval.flights import EvalConfig, evaluate_cell, make_eval_env
from actors.eval.targets import baseline_policy
from actors.eval.video import EvalVideos
from actors.sim.fly import fly
from actors.sim.video import PANEL_H, TEXT_H, action_label


def read_back(path) -> list[np.ndarray]:
    capture = cv2.VideoCapture(str(path))
    assert capture.isOpened(), path
    frames = []
    while True:
        ok, frame = capture.read()
        if not ok:
            break
        frames.append(frame)
    capture.release()
    return frames


def test_sim_fly_video_has_a_frame_per_step_with_its_three_panels(tmp_path) -> None:
    out = tmp_path / "fly.mp4"
    report = fly(scene="random", policy="apf", episodes=2, seed=5, max_steps=6, video=out)
    frames = read_back(out)
    assert len(frames) == sum(f.steps for f in report.flights) == 12  # two flights of 6 steps
    h, w = frames[0].shape[:2]
    assert h == PANEL_H + TEXT_H and w % 2 == 0 and w > 3 * PANEL_H
    camera_panel = frames[0][:PANEL_H, : PANEL_H * 4 // 3].astype(float)
    depth_panel = frames[0][:PANEL_H, PANEL_H * 4 // 3 : PANEL_H * 8 // 3].astype(float)
    assert camera_panel.std() > 10 and depth_panel.std() > 10  # images, not blank panels
    # the caption strip is drawn: some white text on the dark background
    assert (frames[0][PANEL_H:] > 200).any()


def test_eval_video_films_the_first_flights_of_a_cell(tmp_path) -> None:
    cfg = EvalConfig(scenes=("crowded",), flights=2, max_steps=5)
    videos = EvalVideos(tmp_path / "videos", flights=1)
    cell = evaluate_cell(
        make_eval_env, baseline_policy("apf"), "crowded", cfg,
        recorder=videos.for_cell("scene-crowded apf"),
    )  # fmt: skip
    assert [p.name for p in videos.written] == ["scene-crowded_apf-0.mp4"]  # flight 0 only
    assert len(read_back(videos.written[0])) == cell.flights[0].steps


def test_action_labels_name_the_yaw_rate() -> None:
    assert action_label(2) == "action 2: straight on"
    assert action_label(0) == "action 0: right 45 deg/s"
    assert action_label(4) == "action 4: left 45 deg/s"
