import json

import numpy as np
import pytest

from common.plots import (
    Flight,
    SceneMap,
    plot_reward_curves,
    plot_trajectories,
    read_episode_log,
    windowed_mean_std,
)

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def test_windowed_mean_std_hand_computed():
    mean, std = windowed_mean_std([0, 2, 4, 10], window=2)
    # windows: [0], [0,2], [2,4], [4,10]
    assert mean.tolist() == [0.0, 1.0, 3.0, 7.0]
    assert std.tolist() == pytest.approx([0.0, 1.0, 1.0, 3.0])


def test_windowed_mean_longer_window_than_data_is_running_mean():
    mean, _ = windowed_mean_std([3, 6, 9], window=100)
    assert mean.tolist() == [3.0, 4.5, 6.0]


def test_windowed_rejects_bad_window():
    with pytest.raises(ValueError, match="window"):
        windowed_mean_std([1.0], window=0)


def _write_log(path, returns):
    with path.open("w") as f:
        for i, r in enumerate(returns):
            rec = {
                "v": 1,
                "kind": "episode",
                "actor": "a0",
                "episode": i,
                "return": r,
                "length": 10,
                "event": "goal",
                "success": True,
            }
            f.write(json.dumps(rec) + "\n")


def test_read_episode_log_skips_half_written_last_line(tmp_path):
    log = tmp_path / "episodes.jsonl"
    _write_log(log, [1.0, 2.0])
    with log.open("a") as f:
        f.write('\n{"v": 1, "kind": "episode", "retu')  # a live run mid-write
    assert [e["return"] for e in read_episode_log(log)] == [1.0, 2.0]


def test_plot_reward_curves_writes_png_for_several_runs(tmp_path):
    rng = np.random.default_rng(0)
    a, b, empty = tmp_path / "dqn.jsonl", tmp_path / "ddqn.jsonl", tmp_path / "none.jsonl"
    _write_log(a, rng.normal(0, 100, 300).tolist())
    _write_log(b, rng.normal(500, 100, 250).tolist())
    empty.write_text("")
    out = plot_reward_curves({"DQN": a, "Double": b, "new": empty}, tmp_path / "f" / "r.png", 50)
    assert out.read_bytes()[:8] == PNG_MAGIC
    assert out.stat().st_size > 10_000  # a real figure, not an empty canvas


def test_plot_trajectories_writes_png(tmp_path):
    scene = SceneMap(
        name="random",
        bounds=(0, 15, 0, 30),
        columns=((5, 10, 0.5), (9, 20, 0.5)),
        start=(7.5, 1.0),
        goal=(7.5, 29.0),
    )
    flights = [
        Flight("apf", np.array([[7.5, 1.0], [7.0, 10.0], [7.5, 28.5]]), "goal"),
        Flight("random", np.array([[7.5, 1.0], [5.0, 9.6]]), "collision"),
        Flight("random", np.zeros((0, 2)), None),
    ]
    out = plot_trajectories(scene, flights, tmp_path / "traj.png")
    assert out.read_bytes()[:8] == PNG_MAGIC
