"""The photometric search of the translation direction (depthsvc/pose_search.py): the turns
on hand-computed numbers, the search recovering a known drift and turn from a synthetic
pair, and training with it end to end."""

from __future__ import annotations

import math

import pytest
import torch
import torch.nn.functional as F

from depthsvc import layers
from depthsvc.pose_search import adjust, search
from depthsvc.train import TrainConfig, train

torch.set_num_threads(1)


def test_adjust_turns_rotation_and_translation_about_the_vertical_axis():
    pose = torch.eye(4)[None].clone()
    pose[0, :3, 3] = torch.tensor([0.0, 0.1, 2.0])
    out = adjust(pose, torch.tensor([0.0]), torch.tensor([90.0]))
    # +z turned 90° goes to +x; the vertical part and |t| stay; no rotation added
    assert out[0, :3, 3].tolist() == pytest.approx([2.0, 0.1, 0.0], abs=1e-6)
    assert torch.allclose(out[0, :3, :3], torch.eye(3))
    out = adjust(pose, torch.tensor([30.0]), torch.tensor([0.0]))
    c, s = math.cos(math.radians(30)), math.sin(math.radians(30))
    assert torch.allclose(
        out[0, :3, :3], torch.tensor([[c, 0, s], [0, 1, 0], [-s, 0, c]]), atol=1e-6
    )
    assert out[0, :3, 3].tolist() == pytest.approx([0.0, 0.1, 2.0], abs=1e-6)  # kept


def synthetic_pair(true_pose: torch.Tensor):
    """A smooth random texture as the reference, a target depth of 1–6 m blocks (so the
    sideways motion moves near and far pixels apart), and the target rendered from the
    reference with the true T_t→r (eq. 3.11), at the data set's 120×160."""
    g = torch.Generator().manual_seed(3)
    h, w = 120, 160
    reference = F.interpolate(torch.rand(1, 3, 30, 40, generator=g), size=(h, w), mode="bicubic").clamp(0, 1)  # fmt: skip
    depth = F.interpolate(1 + 5 * torch.rand(1, 1, 6, 8, generator=g), size=(h, w), mode="nearest")
    k = torch.tensor([[[80.0, 0, 79.5], [0, 80.0, 59.5], [0, 0, 1]]])
    target = layers.warp(reference, depth, true_pose, k)
    return target, reference, depth, k


def straight(norm: float) -> torch.Tensor:
    pose = torch.eye(4)[None].clone()
    pose[0, 2, 3] = norm
    return pose


def test_the_search_recovers_a_sideways_drift_from_straight_flight():
    true = adjust(straight(0.3), torch.tensor([0.0]), torch.tensor([-9.0]))  # drifting left
    target, reference, depth, k = synthetic_pair(true)
    yaw, turn = search(target, reference, depth, straight(0.3), k)
    assert float(yaw) == pytest.approx(0.0, abs=0.25)
    assert float(turn) == pytest.approx(-9.0, abs=1.0)


def test_the_search_recovers_a_turn_error_and_the_drift_together():
    # the start is 4.5° short of the turn (a composed baseline's error) and 6° off the drift
    true = adjust(straight(0.3), torch.tensor([4.5]), torch.tensor([6.0]))
    target, reference, depth, k = synthetic_pair(true)
    yaw, turn = search(target, reference, depth, straight(0.3), k, "turn-direction")
    assert float(yaw) == pytest.approx(4.5, abs=0.25)
    assert float(turn) == pytest.approx(6.0, abs=1.0)


def test_the_turn_search_leaves_the_direction_alone():
    true = adjust(straight(0.1), torch.tensor([-3.0]), torch.tensor([0.0]))
    target, reference, depth, k = synthetic_pair(true)
    yaw, turn = search(target, reference, depth, straight(0.1), k, "turn")
    assert float(yaw) == pytest.approx(-3.0, abs=0.25)
    assert float(turn) == 0.0


def test_an_unknown_search_is_refused():
    target, reference, depth, k = synthetic_pair(straight(0.3))
    with pytest.raises(ValueError, match="turn-direction"):
        search(target, reference, depth, straight(0.3), k, "everything")


def test_a_run_with_the_search_trains_and_reports_what_it_found(tiny, tmp_path):
    seen = []
    cfg = TrainConfig(data=str(tiny), out=str(tmp_path), width=0.125, pose="net-planar", steps=2,
                      strides=(1, 2), pose_search="turn-direction", search_teach=10.0)  # fmt: skip
    train(cfg, lambda step, stats: seen.append(stats))
    assert all(0.0 <= s["search_turn_deg"] <= 21.0 for s in seen)  # inside the grids
    assert all(s["search_teach"] >= 0.0 for s in seen)
    assert (tmp_path / "pose.safetensors").is_file()


@pytest.mark.parametrize(
    ("kw", "message"),
    [
        ({"pose": "odometry", "pose_search": "turn"}, "needs --pose net"),
        ({"pose": "net", "pose_search": "sideways"}, "pose_search 'sideways'"),
        ({"pose": "net", "search_teach": 1.0}, "needs a pose_search"),
    ],
)
def test_bad_search_settings_are_refused_before_training(tiny, tmp_path, kw, message):
    cfg = TrainConfig(data=str(tiny), out=str(tmp_path / "r"), width=0.125, steps=1, **kw)
    with pytest.raises(ValueError, match=message):
        train(cfg)
    assert not (tmp_path / "r").exists()


def test_training_searches_each_reference_against_its_own_frame():
    from depthsvc.train import searched_poses

    true = adjust(straight(0.3), torch.tensor([0.0]), torch.tensor([-9.0]))
    target, reference, depth, k = synthetic_pair(true)
    g = torch.Generator().manual_seed(5)
    noise = [torch.rand(reference.shape, generator=g) for _ in range(3)]
    # batch order t−1, t, t+1, t−2, t+2: only t−2 (pose index 2) is the drifted view
    frames = torch.stack([noise[0], target, noise[1], reference, noise[2]], dim=1)
    lo, hi = 0.2, 40.0
    disp = (1 / depth - 1 / hi) / (1 / lo - 1 / hi)  # disp_to_depth's inverse
    poses = [straight(0.15), straight(-0.15), straight(0.3), straight(-0.3)]
    out, turn = searched_poses(disp, frames, k, poses, (lo, hi), "turn-direction")
    t = out[2][0, :3, 3]
    assert math.degrees(math.atan2(float(t[0]), float(t[2]))) == pytest.approx(-9.0, abs=1.0)
    for j in (0, 1):  # one frame apart: turned at most, the direction kept
        assert torch.allclose(out[j][0, :3, 3], poses[j][0, :3, 3], atol=1e-6)
    assert turn > 0  # the mean |direction turn| over the long references
