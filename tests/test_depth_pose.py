"""The learnt pose of fig. 3.7: pairs fed in time order, the forward-motion start, the
rigid inverse, the pose network's file and its evaluation against the flights' poses."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from depthsvc import checkpoint, layers
from depthsvc.evaluate import evaluate_pose, pose_errors, pose_markdown
from depthsvc.networks import PoseNet
from depthsvc.train import (
    TrainConfig,
    batch_loss,
    gyro_weight_at,
    net_poses,
    rotation_loss,
    straight_poses,
    train,
)

torch.set_num_threads(1)


def test_invert_pose_on_hand_computed_numbers():
    t = torch.eye(4)[None].clone()
    t[0, :3, :3] = torch.tensor([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])  # 90° about z
    t[0, :3, 3] = torch.tensor([1.0, 2.0, 3.0])
    inv = layers.invert_pose(t)
    assert inv[0, :3, 3].tolist() == pytest.approx([-2.0, 1.0, -3.0])  # −Rᵀt
    assert torch.allclose(inv @ t, torch.eye(4)[None], atol=1e-6)


def test_pose_net_starts_at_straight_flight_and_the_pairs_are_fed_in_time_order():
    net = PoseNet(0.125).eval()
    frames = torch.rand(2, 3, 3, 120, 160)  # t−1, t, t+1
    back, ahead = net_poses(net, frames, torch.tensor([[0.3, 0.4], [0.5, 0.6]]))
    # no rotation; T_t→t−1: the camera moved forward (+z) by |t|; T_t→t+1: back by |t|
    eye = torch.eye(3).expand(2, 3, 3)
    assert torch.allclose(back[:, :3, :3], eye, atol=1e-4)
    assert torch.allclose(ahead[:, :3, :3], eye, atol=1e-4)
    assert torch.allclose(back[:, :3, 3], torch.tensor([[0, 0, 0.3], [0, 0, 0.5]]), atol=1e-4)
    assert torch.allclose(ahead[:, :3, 3], torch.tensor([[0, 0, -0.4], [0, 0, -0.6]]), atol=1e-4)


class PairRecorder(torch.nn.Module):
    """A pose 'network' that names its pair: frame i holds the constant value i, and the
    answer is a pure yaw of (10·target + reference) mrad with a forward translation."""

    def forward(self, target: torch.Tensor, reference: torch.Tensor) -> torch.Tensor:
        code = 10 * target[:, 0, 0, 0] + reference[:, 0, 0, 0]
        zero = torch.zeros_like(code)
        return torch.stack([zero, 1e-3 * code, zero, zero, zero, torch.ones_like(code)], dim=1)


def test_with_strides_the_pose_net_reads_each_pair_in_time_order():
    # batch order t−1, t, t+1, t−2, t+2 (strides 1,2) at frame times 1, 2, 3, 0, 4
    times = [1.0, 2.0, 3.0, 0.0, 4.0]
    frames = torch.stack([torch.full((3, 4, 4), v) for v in times])[None]  # [1,5,3,4,4]
    norms = torch.tensor([[0.1, 0.2, 0.3, 0.4]])
    poses = net_poses(PairRecorder(), frames, norms, strides=(1, 2), long_poses="pairs")
    assert len(poses) == 4

    def yaw(p):  # about the camera's y axis, in mrad
        return 1e3 * math.atan2(float(p[0, 0, 2]), float(p[0, 0, 0]))

    # earlier references: the net sees (I_t, I_t−k) and its answer is T_t→t−k
    assert yaw(poses[0]) == pytest.approx(21, abs=1e-3) and float(poses[0][0, 2, 3]) == pytest.approx(0.1)  # fmt: skip
    assert yaw(poses[2]) == pytest.approx(20, abs=1e-3) and float(poses[2][0, 2, 3]) == pytest.approx(0.3)  # fmt: skip
    # later references: the net sees (I_t+k, I_t); T_t→t+k is its answer inverted
    assert yaw(poses[1]) == pytest.approx(-32, abs=1e-3) and float(poses[1][0, 2, 3]) == pytest.approx(-0.2, abs=1e-3)  # fmt: skip
    assert yaw(poses[3]) == pytest.approx(-42, abs=1e-3) and float(poses[3][0, 2, 3]) == pytest.approx(-0.4, abs=1e-3)  # fmt: skip


class OnePose(torch.nn.Module):
    """A pose 'network' that answers the same pose6 for every pair."""

    def __init__(self, pose6: torch.Tensor) -> None:
        super().__init__()
        self.pose6 = pose6

    def forward(self, target: torch.Tensor, reference: torch.Tensor) -> torch.Tensor:
        return self.pose6.expand(len(target), 6)


def test_composed_long_baselines_are_exact_on_a_constant_turn():
    from actors.sim.dataset import camera_pose
    from depthsvc.data import relative_pose

    # a circle of radius 3 m flown at 0.2 rad a frame: every one-frame motion is the same
    radius, rate = 3.0, 0.2
    flight = np.stack([camera_pose(radius * math.sin(rate * i), radius * (1 - math.cos(rate * i)), rate * i, 1.0) for i in range(5)])  # fmt: skip
    one = relative_pose(flight, 2, 1)  # T_t→t−1 = T_t+1→t
    yaw = math.atan2(float(one[0, 2]), float(one[0, 0]))  # about the camera's y (down) axis
    assert abs(yaw) == pytest.approx(rate, abs=1e-5)
    pose6 = torch.tensor([[0.0, yaw, 0.0, *one[:3, 3].tolist()]])
    refs = [1, 3, 0, 4]  # t−1, t+1, t−2, t+2 of t = 2
    truth = [relative_pose(flight, 2, r) for r in refs]
    norms = torch.tensor([[float(np.linalg.norm(p[:3, 3])) for p in truth]])
    frames = torch.zeros(1, 5, 3, 4, 4)
    poses = net_poses(OnePose(pose6), frames, norms, strides=(1, 2))
    for p, true in zip(poses, truth, strict=True):
        assert torch.allclose(p[0], torch.from_numpy(true), atol=1e-4)
    with pytest.raises(ValueError, match="long_poses 'x': compose, pairs, compose-turn"):
        net_poses(OnePose(pose6), frames, norms, strides=(1, 2), long_poses="x")


class TwistReader(torch.nn.Module):
    """A pose 'network' on a flight that repeats one camera motion D every frame (a
    constant turn of `yaw` rad with a sideways drift): frame i holds the value i, and it
    answers T_target→reference = D^(target − reference) exactly, except that on pairs
    more than one frame apart its yaw is `wrong` rad off (a turn too large to read)."""

    def __init__(self, yaw: float, t: tuple[float, float, float], wrong: float) -> None:
        super().__init__()
        self.d = layers.rigid(layers.axis_angle_to_matrix(torch.tensor([[0.0, yaw, 0.0]])), torch.tensor([[[t[0]], [t[1]], [t[2]]]]))  # fmt: skip
        self.yaw, self.wrong = yaw, wrong

    def power(self, n: int) -> torch.Tensor:
        return torch.linalg.matrix_power(self.d, n)[0]

    def forward(self, target: torch.Tensor, reference: torch.Tensor) -> torch.Tensor:
        out = []
        for a, b in zip(target[:, 0, 0, 0].tolist(), reference[:, 0, 0, 0].tolist(), strict=True):
            n = round(a - b)
            yaw = n * self.yaw + (self.wrong if abs(n) > 1 else 0.0)
            out.append(torch.cat([torch.tensor([0.0, yaw, 0.0]), self.power(n)[:3, 3]]))
        return torch.stack(out)


def test_compose_turn_takes_the_composed_rotation_and_the_read_direction():
    # batch order t−1, t, t+1, t−2, t+2 at frame times 1, 2, 3, 0, 4 (strides 1,2)
    net = TwistReader(yaw=0.1, t=(0.3, 0.0, 1.0), wrong=0.2)
    frames = torch.stack([torch.full((3, 4, 4), v) for v in (1.0, 2.0, 3.0, 0.0, 4.0)])[None]
    truth = [net.power(n) for n in (1, -1, 2, -2)]  # T_t→r = D^(t − r)
    norms = torch.stack([p[:3, 3].norm() for p in truth])[None]
    poses = net_poses(net, frames, norms, strides=(1, 2), long_poses="compose-turn")
    for p, true in zip(poses, truth, strict=True):
        assert torch.allclose(p[0], true, atol=1e-5)
    # the same pairs read whole carry the long pairs' wrong turn: 0.2 rad of yaw
    read = net_poses(net, frames, norms, strides=(1, 2), long_poses="pairs")
    assert torch.allclose(read[0][0], truth[0], atol=1e-5)
    rel = read[2][0, :3, :3] @ truth[2][:3, :3].T
    assert math.atan2(float(rel[0, 2]), float(rel[0, 0])) == pytest.approx(0.2, abs=1e-4)


def test_a_pose_net_run_with_strides_keeps_its_pose_net(tiny, tmp_path):
    cfg = TrainConfig(data=str(tiny), out=str(tmp_path), width=0.125, pose="net-planar", strides=(1, 2), steps=1)  # fmt: skip
    model = train(cfg)
    assert checkpoint.read_meta(model).extra["train"]["strides"] == [1, 2]
    net, _ = checkpoint.load_pose(tmp_path / "pose.safetensors")
    assert net.planar


def test_pose_errors_on_hand_computed_numbers():
    a = math.radians(30)
    true = np.eye(4, dtype=np.float64)[None].repeat(2, 0)
    true[0, :3, :3] = [[math.cos(a), 0, math.sin(a)], [0, 1, 0], [-math.sin(a), 0, math.cos(a)]]
    true[:, :3, 3] = [[1.0, 0.0, 1.0], [0.0, 0.0, 2.0]]
    straight = np.eye(4)[None].repeat(2, 0)
    straight[:, 2, 3] = 1.0
    e = pose_errors(straight, true)
    assert e["pairs"] == 2 and e["true_rotation_deg_mean"] == pytest.approx(15.0, abs=1e-3)
    assert e["rotation_err_deg_mean"] == pytest.approx(15.0, abs=1e-3)  # (30 + 0) / 2
    assert e["translation_dir_err_deg_mean"] == pytest.approx(22.5, abs=1e-3)  # (45 + 0) / 2
    assert e["translation_dir_err_deg_median"] == pytest.approx(22.5, abs=1e-3)


def _yawed(degrees: list[float]) -> np.ndarray:
    out = np.eye(4)[None].repeat(len(degrees), 0)
    for m, d in zip(out, degrees, strict=True):
        c, s = math.cos(math.radians(d)), math.sin(math.radians(d))
        m[:3, :3] = [[c, 0, s], [0, 1, 0], [-s, 0, c]]
        m[2, 3] = 1.0
    return out


def test_the_yaw_correlation_on_hand_computed_numbers():
    true = _yawed([-20.0, 0.0, 20.0])
    assert pose_errors(_yawed([-10.0, 0.0, 10.0]), true)["yaw_correlation"] == pytest.approx(1.0)
    assert pose_errors(_yawed([10.0, 0.0, -10.0]), true)["yaw_correlation"] == pytest.approx(-1.0)
    # predicted (5, −5, 5) against (−20, 0, 20): deviations (5/3, −10/3, 5/3)·(−20, 0, 20) sum to 0
    assert pose_errors(_yawed([5.0, -5.0, 5.0]), true)["yaw_correlation"] == pytest.approx(
        0.0, abs=1e-9
    )
    assert (
        pose_errors(_yawed([0.0, 0.0, 0.0]), true)["yaw_correlation"] is None
    )  # no turn: undefined


def test_training_with_the_pose_net_writes_it_and_it_is_scored_beside_the_prior(tiny, tmp_path):
    cfg = TrainConfig(data=str(tiny), out=str(tmp_path), width=0.125, pose="net", steps=2)
    train(cfg)
    path = tmp_path / "pose.safetensors"
    net, header = checkpoint.load_pose(path)
    assert not net.training  # loaded for scoring
    assert header["width"] == 0.125 and header["trained_with"] == "w0.125-weighted-s2"
    result = evaluate_pose(path, tiny, "test")
    assert result["pairs"] == 4  # 5 frames: 4 consecutive pairs
    turning = result["net_turning"]
    assert (turning is None) == (result["turning_pairs"] == 0)
    assert turning is None or turning["pairs"] == result["turning_pairs"] <= 4
    net_err, prior = result["net"], result["straight_flight_prior"]
    # two steps from the straight-flight start: the net is still close to that prior
    assert abs(net_err["rotation_err_deg_mean"] - prior["rotation_err_deg_mean"]) < 2.0
    assert "straight-flight prior" in pose_markdown({"two-steps": result})
    # pairs two frames apart: 3 of them, scored against the flight's own T_t→t−2
    from depthsvc.data import load_split, relative_pose
    from depthsvc.evaluate import rotation_angle_deg

    two = evaluate_pose(path, tiny, "test", gap=2)
    assert two["pairs"] == 3 and two["gap_frames"] == 2
    poses = load_split(tiny, "test")[0].poses
    turns = rotation_angle_deg(
        np.stack([relative_pose(poses, t, t - 2)[:3, :3] for t in (2, 3, 4)])
    )
    assert two["true_rotation_deg_mean"] == pytest.approx(float(turns.mean()), abs=1e-4)
    with pytest.raises(ValueError, match="no test flight has the 6 frames a pair 5 apart needs"):
        evaluate_pose(path, tiny, "test", gap=5)


def test_straight_poses_are_the_relative_poses_of_a_straight_level_flight():
    from actors.sim.dataset import camera_pose
    from depthsvc.data import relative_pose

    flight = np.stack([camera_pose(x, 2.0, 0.0, 1.0) for x in (3.0, 3.5, 4.0, 4.5, 5.0)])
    refs = [1, 3, 0, 4]  # t−1, t+1, t−2, t+2 of t = 2: 0.5 m and 1 m apart
    poses = straight_poses(torch.tensor([[0.5, 0.5, 1.0, 1.0]]))
    assert [float(p[0, 2, 3]) for p in poses] == [0.5, -0.5, 1.0, -1.0]  # z forward
    for p, r in zip(poses, refs, strict=True):
        assert torch.allclose(p[0], torch.from_numpy(relative_pose(flight, 2, r)), atol=1e-6)


def test_a_straight_pose_run_trains_the_depth_with_strides_and_keeps_no_pose_net(tiny, tmp_path):
    cfg = TrainConfig(data=str(tiny), out=str(tmp_path), width=0.125, pose="straight", strides=(1, 2), steps=2)  # fmt: skip
    model = train(cfg)
    _, meta = checkpoint.load_model(model)
    assert meta.extra["train"]["pose"] == "straight" and meta.extra["step"] == 2
    assert not (tmp_path / "pose.safetensors").exists()  # nothing learnt it


def test_a_depth_model_is_not_a_pose_file(tiny, tmp_path):
    train(TrainConfig(data=str(tiny), out=str(tmp_path), width=0.125, steps=1))
    with pytest.raises(checkpoint.CheckpointError, match="not a pose-network file"):
        checkpoint.load_pose(tmp_path / "depth.safetensors")
    assert not (tmp_path / "pose.safetensors").exists()  # odometry pose: no pose net to keep


def test_init_starts_a_fresh_run_from_a_model_and_refuses_another_width(tiny, tmp_path):
    first = train(TrainConfig(data=str(tiny), out=str(tmp_path / "a"), width=0.125, steps=1))
    cfg = TrainConfig(data=str(tiny), out=str(tmp_path / "b"), width=0.125, steps=1, lr=0.0, lr_late=0.0, init=str(first))  # fmt: skip
    tuned = train(cfg)  # lr 0: the step leaves the weights as they started (not BN's stats)
    a, _ = checkpoint.load_model(first)
    b, _ = checkpoint.load_model(tuned)
    pairs = zip(a.parameters(), b.parameters(), strict=True)
    assert all(torch.equal(x, y) for x, y in pairs)
    fresh = train(TrainConfig(data=str(tiny), out=str(tmp_path / "f"), width=0.125, steps=1, seed=1))  # fmt: skip
    assert not torch.equal(next(checkpoint.load_model(fresh)[0].parameters()), next(a.parameters()))
    wide = TrainConfig(data=str(tiny), out=str(tmp_path / "c"), width=0.25, steps=1, init=str(first))  # fmt: skip
    with pytest.raises(checkpoint.CheckpointError, match="give the same --width"):
        train(wide)


def test_the_planar_pose_net_moves_only_in_level_flight_and_its_file_says_so(tiny, tmp_path):
    net = PoseNet(0.125, planar=True).train()
    out = net(torch.rand(2, 3, 120, 160), torch.rand(2, 3, 120, 160))
    assert (out[:, [0, 2, 4]] == 0).all() and (out[:, [1, 3, 5]] != 0).all()  # yaw, x, z only
    cfg = TrainConfig(data=str(tiny), out=str(tmp_path), width=0.125, pose="net-planar", steps=1)
    train(cfg)
    loaded, header = checkpoint.load_pose(tmp_path / "pose.safetensors")
    assert header["planar"] is True and loaded.planar


def test_the_gyro_warm_up_anneals_and_scores_rotation_on_hand_computed_numbers():
    cfg = TrainConfig(data="d", out="o", pose="net", gyro_weight=2.0, gyro_steps=100)
    assert [gyro_weight_at(cfg, s) for s in (0, 50, 99, 100, 500)] == pytest.approx(
        [2.0, 1.0, 0.02, 0.0, 0.0]
    )
    assert gyro_weight_at(TrainConfig(data="d", out="o"), 0) == 0.0  # off by default
    a = math.radians(10)
    known = torch.eye(4).repeat(1, 2, 1, 1)  # [1, 2, 4, 4]
    known[0, 0, :3, :3] = torch.tensor(
        [[math.cos(a), 0, math.sin(a)], [0, 1, 0], [-math.sin(a), 0, math.cos(a)]]
    )
    ident = torch.eye(4)[None]
    # back: identity against a 10° yaw — entries off by 1 − cos a (twice) and sin a (twice),
    # over 9; ahead: exact. The mean of the two.
    want = (2 * (1 - math.cos(a)) + 2 * math.sin(a)) / 9 / 2
    assert float(rotation_loss([ident, ident], known)) == pytest.approx(want, rel=1e-5)


def test_the_gyro_warm_up_adds_its_weighted_rotation_error_to_the_loss(tiny):
    from depthsvc.data import TripletSampler, load_split
    from depthsvc.losses import WEIGHTED_SCALES
    from depthsvc.networks import DepthNet, DepthNetConfig

    batch = TripletSampler(load_split(tiny, "train"), 0).batch(2)
    depth, pose = DepthNet(DepthNetConfig(width=0.125)), PoseNet(0.125)

    def loss(**kw):
        torch.manual_seed(0)  # the same augmentation and tie-breaking noise both times
        args = (depth, pose, batch, WEIGHTED_SCALES, (0.2, 40.0), np.random.default_rng(0))
        return batch_loss(*args, "net", **kw)

    plain, stats = loss()
    assert "rotation" not in stats
    warm, stats = loss(gyro=5.0)
    assert stats["rotation"] > 0  # the fresh pose net starts at no rotation; flights turn
    assert float((warm - plain).detach()) == pytest.approx(5.0 * stats["rotation"], rel=1e-4)
    _, stats = batch_loss(depth, pose, batch, WEIGHTED_SCALES, (0.2, 40.0),
                          np.random.default_rng(0), "odometry", gyro=5.0)  # fmt: skip
    assert "rotation" not in stats  # no pose net, nothing to warm up


def test_the_pose_net_takes_its_own_width_and_its_file_records_it(tiny, tmp_path):
    cfg = TrainConfig(data=str(tiny), out=str(tmp_path), width=0.125, pose="net-planar", steps=1, pose_width=0.5)  # fmt: skip
    train(cfg)
    loaded, header = checkpoint.load_pose(tmp_path / "pose.safetensors")
    assert header["width"] == 0.5
    assert loaded.stem[0].out_channels == 8  # 16 · 0.5; the depth net keeps 0.125
    assert checkpoint.load_model(tmp_path / "depth.safetensors")[1].net.width == 0.125
    pairs = zip(loaded.parameters(), PoseNet(0.5, planar=True).parameters(), strict=True)
    assert all(a.shape == b.shape for a, b in pairs)


def test_depth_train_refuses_a_pose_width_without_a_pose_net(tiny, tmp_path):
    from typer.testing import CliRunner

    from depthsvc.depth_cli import depth_app

    runner = CliRunner(env={"COLUMNS": "200", "NO_COLOR": "1"})
    args = ["train", "--data", str(tiny), "--out", str(tmp_path / "r"), "--steps", "1"]
    result = runner.invoke(depth_app, [*args, "--pose-width", "1"])
    assert result.exit_code == 2 and "--pose-width needs --pose net" in result.output
    assert not (tmp_path / "r").exists()  # refused before anything was written


@pytest.mark.parametrize(
    ("strides", "pose", "message"),
    [
        ("1,x", "odometry", "'1,x': frame counts separated by commas"),
        ("2,1", "odometry", "strides 2,1: increasing, starting at 1"),
    ],
)
def test_depth_train_names_a_bad_strides_option(tiny, tmp_path, strides, pose, message):
    from typer.testing import CliRunner

    from depthsvc.depth_cli import depth_app

    runner = CliRunner(env={"COLUMNS": "200", "NO_COLOR": "1"})
    args = ["train", "--data", str(tiny), "--out", str(tmp_path / "r"), "--steps", "1"]
    result = runner.invoke(depth_app, [*args, "--strides", strides, "--pose", pose])
    assert result.exit_code == 2 and message in result.output
    assert not (tmp_path / "r").exists()


def test_depth_train_names_a_bad_long_poses_option(tiny, tmp_path):
    from typer.testing import CliRunner

    from depthsvc.depth_cli import depth_app

    runner = CliRunner(env={"COLUMNS": "200", "NO_COLOR": "1"})
    args = ["train", "--data", str(tiny), "--out", str(tmp_path / "r"), "--steps", "1"]
    result = runner.invoke(depth_app, [*args, "--pose", "net", "--strides", "1,2", "--long-poses", "both"])  # fmt: skip
    assert result.exit_code == 2 and "'both': compose, pairs, compose-turn" in result.output
    assert not (tmp_path / "r").exists()


def test_depth_train_names_a_bad_loss_res_option(tiny, tmp_path):
    from typer.testing import CliRunner

    from depthsvc.depth_cli import depth_app

    runner = CliRunner(env={"COLUMNS": "200", "NO_COLOR": "1"})
    args = ["train", "--data", str(tiny), "--out", str(tmp_path / "r"), "--steps", "1"]
    result = runner.invoke(depth_app, [*args, "--loss-res", "full"])
    assert result.exit_code == 2 and "'full': scale, frame, finest-frame" in result.output
    assert not (tmp_path / "r").exists()
    result = runner.invoke(depth_app, [*args, "--target-crop", "80"])
    assert result.exit_code == 2 and "target_crop 80: from 0 to under half" in result.output
    assert not (tmp_path / "r").exists()


def test_pose_eval_names_a_gap_no_flight_is_long_enough_for(tiny, tmp_path):
    from typer.testing import CliRunner

    from depthsvc.depth_cli import depth_app

    train(TrainConfig(data=str(tiny), out=str(tmp_path / "r"), width=0.125, pose="net", steps=1))
    runner = CliRunner(env={"COLUMNS": "200", "NO_COLOR": "1"})
    pose = str(tmp_path / "r" / "pose.safetensors")
    args = ["pose-eval", pose, "--data", str(tiny), "--out", str(tmp_path / "e")]
    result = runner.invoke(depth_app, [*args, "--gap", "5"])  # the test flight has 5 frames
    assert result.exit_code == 2 and "a pair 5 apart needs" in result.output
    assert not (tmp_path / "e").exists()
    result = runner.invoke(depth_app, [*args, "--gap", "4"])
    assert result.exit_code == 0, result.output
    assert '"gap_frames": 4' in (tmp_path / "e" / "pose_eval.json").read_text()
