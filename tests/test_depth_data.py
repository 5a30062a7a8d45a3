"""The depth data set (rendered by actors/sim/dataset.py), its errors, and a tiny
end-to-end training + evaluation run."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import torch

from actors.sim.dataset import (
    TEST_TEXTURE_SEED,
    DatasetConfig,
    camera_pose,
    clearance,
    fly,
    scene_plan,
)
from actors.sim.scenes import make_layout
from depthsvc import checkpoint, layers, losses
from depthsvc.data import (
    DatasetError,
    TripletSampler,
    color_augment,
    flip_batch,
    load_split,
    relative_pose,
)
from depthsvc.evaluate import depth_metrics, evaluate_checkpoint, markdown_report
from depthsvc.train import TrainConfig, lr_at, train

torch.set_num_threads(1)


def test_camera_pose_axes():
    pose = camera_pose(1.0, 2.0, math.pi / 2, 1.0)  # facing +y
    assert pose[:3, 2].tolist() == pytest.approx([0, 1, 0], abs=1e-6)  # forward
    assert pose[:3, 0].tolist() == pytest.approx([1, 0, 0], abs=1e-6)  # right
    assert pose[:3, 1].tolist() == pytest.approx([0, 0, -1])  # down
    assert pose[:3, 3].tolist() == [1.0, 2.0, 1.0]


def test_flights_keep_clear_and_splits_are_disjoint():
    cfg = DatasetConfig("unused", train_scenes=8, val_scenes=2, test_scenes=4)
    plan = scene_plan(cfg)
    seeds = {s: {p[1] for p in plan if p[0] == s} for s in ("train", "val", "test")}
    assert not (seeds["train"] & seeds["test"]) and not (seeds["train"] & seeds["val"])
    assert all(p[2] == TEST_TEXTURE_SEED for p in plan if p[0] == "test")
    assert all(p[2] != TEST_TEXTURE_SEED for p in plan if p[0] != "test")  # held out
    for _, seed, _, kind in plan:
        layout = make_layout(kind, np.random.default_rng(seed))
        path = fly(layout, np.random.default_rng(seed + 1), cfg)
        assert len(path) == cfg.frames
        assert min(clearance(layout, x, y) for x, y, _ in path) > 0.6


def test_texture_banks_cycle_over_training_and_val_scenes_and_the_test_bank_stays_held_out():
    def banks(cfg: DatasetConfig) -> dict[str, list[int]]:
        plan = scene_plan(cfg)
        return {s: [p[2] for p in plan if p[0] == s] for s in ("train", "val", "test")}

    small = dict(train_scenes=6, val_scenes=2, test_scenes=2, thin_train_scenes=3)
    default = banks(DatasetConfig("unused", **small))
    assert default["train"] == [11, 12, 13, 14, 11, 12, 11, 12, 13]  # 6 scenes, then 3 thin
    six = banks(DatasetConfig("unused", **small, texture_banks=6))
    assert six["train"] == [11, 12, 13, 14, 15, 16, 11, 12, 13]
    assert six["val"] == default["val"] == [11, 12]
    assert six["test"] == default["test"] == [TEST_TEXTURE_SEED] * 2
    assert max(banks(DatasetConfig("unused", train_scenes=988, texture_banks=988))["train"]) < TEST_TEXTURE_SEED  # fmt: skip
    for bad in (0, 989):
        with pytest.raises(ValueError, match=f"texture_banks must be 1–988, got {bad}"):
            DatasetConfig("unused", texture_banks=bad)


def test_depth_dataset_names_a_bad_texture_banks_option(tmp_path):
    from typer.testing import CliRunner

    from common.app.cli import app

    runner = CliRunner(env={"COLUMNS": "200", "NO_COLOR": "1"})
    result = runner.invoke(app, ["depth", "dataset", "--out", str(tmp_path / "d"), "--texture-banks", "5000"])  # fmt: skip
    assert result.exit_code == 2 and "texture_banks must be 1–988, got 5000" in result.output
    assert not (tmp_path / "d").exists()  # refused before anything was rendered


def test_a_shorter_frame_interval_shortens_every_step_and_turn_in_proportion():
    _, seed, _, kind = scene_plan(DatasetConfig("unused", train_scenes=1))[0]
    steps = {}
    for dt in (0.5, 0.2):
        layout = make_layout(kind, np.random.default_rng(seed))
        path = np.array(
            fly(layout, np.random.default_rng(seed + 1), DatasetConfig("unused", dt=dt))
        )
        moved = np.hypot(*np.diff(path[:, :2], axis=0).T)
        turned = np.abs(np.diff(path[:, 2]))
        steps[dt] = (moved, turned)
    # speed 0.5–1 m/s (× √(1 + drift²) ≤ 1.05); the yaw rate at most π/4 rad/s, unless boxed in
    for dt, (moved, turned) in steps.items():
        assert moved.max() <= 1.0 * 1.05 * dt + 1e-6
        assert moved[moved > 0].min() >= 0.5 * dt - 1e-6  # 0: a turn on the spot
        assert np.quantile(turned, 0.9) <= math.pi / 4 * dt + 1e-6
    assert steps[0.2][0].mean() < 0.5 * steps[0.5][0].mean()


def test_close_approach_flights_come_nearer_but_never_inside_their_clearance():
    close = DatasetConfig("unused", look_ahead_m=0.6, turn_within_m=0.3, min_clearance_m=0.4)
    near = {"default": [], "close": []}
    for name, cfg in (("default", DatasetConfig("unused")), ("close", close)):
        for _, seed, _, kind in scene_plan(DatasetConfig("unused", train_scenes=8))[:8]:
            layout = make_layout(kind, np.random.default_rng(seed))
            path = fly(layout, np.random.default_rng(seed + 1), cfg)
            near[name] += [clearance(layout, x, y) for x, y, _ in path]
    assert min(near["close"]) > 0.4
    frac = {k: float(np.mean(np.array(v) < 0.8)) for k, v in near.items()}
    assert frac["close"] > 1.3 * frac["default"]  # more frames within 0.8 m of a surface
    with pytest.raises(ValueError, match="min_clearance_m"):
        DatasetConfig("unused", min_clearance_m=0.0)


def test_ground_truth_poses_and_depth_explain_the_next_frame(tiny):
    sc = load_split(tiny, "test", need_depth=True)[0]
    assert sc.rgb.shape == (5, 120, 160, 3) and sc.depth.shape == (5, 120, 160)
    img = lambda i: torch.from_numpy(sc.rgb[i]).permute(2, 0, 1)[None].float() / 255  # noqa: E731
    depth = torch.from_numpy(sc.depth[2])[None, None].clamp(max=40)
    pose = torch.from_numpy(relative_pose(sc.poses, 2, 3))[None]
    warped = layers.warp(img(3), depth, pose, torch.from_numpy(sc.k)[None])
    valid = (depth < 40) & (warped.sum(1, keepdim=True) > 0)
    err = lambda a: (a - img(2)).abs().mean(1, keepdim=True)[valid].mean().item()  # noqa: E731
    assert err(warped) < err(img(3))  # the recorded geometry is consistent with the frames


def test_train_split_has_no_ground_truth_and_bad_files_are_named(tiny, tmp_path):
    assert load_split(tiny, "train")[0].depth is None
    with pytest.raises(DatasetError, match=r"dataset\.json: missing"):
        load_split(tmp_path, "train")
    broken = tmp_path / "broken"
    broken.mkdir()
    index = json.loads((tiny / "dataset.json").read_text())
    (broken / "dataset.json").write_text(json.dumps(index))
    scene = broken / index["splits"]["test"][0]
    scene.mkdir(parents=True)
    (scene / "meta.json").write_text((tiny / index["splits"]["test"][0] / "meta.json").read_text())
    with pytest.raises(DatasetError, match=r"frames\.npz: missing"):
        load_split(broken, "test", need_depth=True)
    (scene / "frames.npz").write_bytes(b"not a zip")
    with pytest.raises(DatasetError, match="corrupt file"):
        load_split(broken, "test", need_depth=True)
    np.savez(
        scene / "frames.npz",
        rgb=np.zeros((5, 60, 80, 3), np.uint8),
        poses=np.zeros((5, 4, 4), np.float32),
    )
    with pytest.raises(
        DatasetError, match=r"rgb is uint8 \[5, 60, 80, 3\], expected uint8 \[5, 120, 160, 3\]"
    ):
        load_split(broken, "test", need_depth=True)


def test_sampler_and_augmentation(tiny):
    sampler = TripletSampler(load_split(tiny, "train"), seed=0)
    assert len(sampler) == 3  # 5 frames → triplets centred on frames 1..3
    batch = sampler.batch(2)
    assert batch["frames"].shape == (2, 3, 3, 120, 160)
    assert batch["t_norm"].shape == (2, 2) and (batch["t_norm"] > 0.2).all()
    aug = color_augment(batch["frames"], np.random.default_rng(1))
    assert aug.shape == batch["frames"].shape and aug.min() >= 0 and aug.max() <= 1


def test_sampler_with_strides_adds_the_farther_references_in_order(tiny):
    sc = load_split(tiny, "test", need_depth=True)
    sampler = TripletSampler(sc, seed=0, strides=(1, 2))
    assert [t for _, t in sampler.items] == [2]  # 5 frames: only frame 2 has t±2
    batch = sampler.batch(1, indices=np.array([0]))
    assert batch["frames"].shape == (1, 5, 3, 120, 160)
    expect = [1, 2, 3, 0, 4]  # t−1, t, t+1, then t−2, t+2
    got = (batch["frames"][0] * 255).round().byte().permute(0, 2, 3, 1).numpy()
    assert all(np.array_equal(got[i], sc[0].rgb[f]) for i, f in enumerate(expect))
    for j, r in enumerate([1, 3, 0, 4]):  # one T_t→r per reference, in reference order
        np.testing.assert_allclose(batch["T_known"][0, j].numpy(), relative_pose(sc[0].poses, 2, r), atol=1e-6)  # fmt: skip
    # the references 2 frames away moved twice as far (the flights keep their speed)
    norms = batch["t_norm"][0].tolist()
    assert sum(norms[2:]) == pytest.approx(2 * sum(norms[:2]), rel=0.1)
    # with the true depth, each reference's warp reproduces the target better than no warp
    depth = torch.from_numpy(sc[0].depth[2]).clamp(max=40)[None, None]
    target = batch["frames"][:, 1]
    for j, i in enumerate([0, 2, 3, 4]):
        ref = batch["frames"][:, i]
        warped = layers.warp(ref, depth, batch["T_known"][:, j], batch["K"])
        assert (warped - target).abs().mean() < (ref - target).abs().mean()
    with pytest.raises(ValueError, match="increasing, starting at 1"):
        TripletSampler(sc, seed=0, strides=(2,))
    with pytest.raises(DatasetError, match="no scene has 7 consecutive frames"):
        TripletSampler(sc, seed=0, strides=(1, 3))


def test_training_with_strides_and_a_refusal(tiny, tmp_path):
    cfg = TrainConfig(data=str(tiny), out=str(tmp_path / "s"), width=0.125, steps=1, batch=2, strides=(1, 2))  # fmt: skip
    model = train(cfg)
    assert checkpoint.read_meta(model).extra["train"]["strides"] == [1, 2]
    with pytest.raises(ValueError, match="strides 2,1: increasing"):
        train(TrainConfig(**{**cfg.__dict__, "strides": (2, 1), "out": str(tmp_path / "n")}))
    assert not (tmp_path / "n").exists()


def test_training_at_the_frames_size_is_recorded_and_a_bad_choice_refused(tiny, tmp_path):
    cfg = TrainConfig(data=str(tiny), out=str(tmp_path / "f"), width=0.125, steps=1, batch=2, loss_res="finest-frame")  # fmt: skip
    model = train(cfg)
    assert checkpoint.read_meta(model).extra["train"]["loss_res"] == "finest-frame"
    with pytest.raises(ValueError, match="loss_res 'full': scale, frame, finest-frame"):
        train(TrainConfig(**{**cfg.__dict__, "loss_res": "full", "out": str(tmp_path / "n")}))
    assert not (tmp_path / "n").exists()


def test_training_through_a_window_of_the_target_and_a_refusal(tiny, tmp_path):
    cfg = TrainConfig(data=str(tiny), out=str(tmp_path / "c"), width=0.125, steps=1, batch=2, target_crop=32)  # fmt: skip
    model = train(cfg)
    net, meta = checkpoint.load_model(model)
    assert meta.extra["train"]["target_crop"] == 32 and meta.width_px == 160  # serves whole frames
    with torch.no_grad():
        assert net(torch.rand(1, 3, 120, 160))[-1].shape == (1, 1, 60, 80)
    with pytest.raises(ValueError, match=r"target_crop 80: from 0 to under half the frame's width \(160 px\)"):  # fmt: skip
        train(TrainConfig(**{**cfg.__dict__, "target_crop": 80, "out": str(tmp_path / "n")}))
    assert not (tmp_path / "n").exists()


def test_flip_mirrors_the_known_motion_with_the_frames(tiny):
    sc = load_split(tiny, "test", need_depth=True)
    sampler = TripletSampler(sc, seed=0)
    batch = sampler.batch(3, indices=np.arange(3))
    depth = torch.stack([torch.from_numpy(sc[0].depth[t]) for _, t in sampler.items])[:, None]
    depth = depth.clamp(max=40)

    def error(b, d):
        warped = layers.warp(b["frames"][:, 2], d, b["T_known"][:, 1], b["K"])
        return (warped - b["frames"][:, 1]).abs().mean().item()

    flipped = flip_batch(batch, np.random.default_rng(0), p=1.0)
    assert error(flipped, depth.flip(-1)) == pytest.approx(error(batch, depth), rel=1e-4)
    unmirrored = {**flipped, "T_known": batch["T_known"]}
    assert error(unmirrored, depth.flip(-1)) > 1.2 * error(batch, depth)


def test_lr_schedule_drops_after_25_of_30():
    cfg = TrainConfig(data="", out="", steps=300)
    assert lr_at(cfg, 0) == 2e-4 and lr_at(cfg, 249) == 2e-4 and lr_at(cfg, 250) == 1e-4


def test_metrics_on_hand_computed_numbers():
    gt = np.array([1.0, 2.0, 4.0])
    perfect = depth_metrics(gt, gt)
    assert perfect["abs_rel"] == 0 and perfect["rmse"] == 0 and perfect["a1"] == 1
    double = depth_metrics(2 * gt, gt)
    assert double["abs_rel"] == pytest.approx(1.0)
    assert double["sq_rel"] == pytest.approx((1 + 2 + 4) / 3)  # (d)²/d = d
    assert double["rmse"] == pytest.approx(math.sqrt((1 + 4 + 16) / 3))
    assert double["rmse_log"] == pytest.approx(math.log(2))
    assert (double["a1"], double["a2"], double["a3"]) == (0.0, 0.0, 0.0)  # 2 > 1.25³ ≈ 1.95


def test_tiny_end_to_end_train_resume_and_eval(tiny, tmp_path):
    cfg = TrainConfig(
        data=str(tiny), out=str(tmp_path / "run"), width=0.125, steps=2, batch=2, save_every=1
    )
    seen = []
    model = train(cfg, lambda step, stats: seen.append((step, stats["loss"])))
    assert [s for s, _ in seen] == [1, 2] and all(math.isfinite(v) for _, v in seen)
    longer = TrainConfig(**{**cfg.__dict__, "steps": 3})
    resumed = []
    train(longer, lambda step, stats: resumed.append(step))
    assert resumed == [3]  # continued from the saved step 2
    assert checkpoint.read_meta(model).version == "w0.125-weighted-s3"
    result = evaluate_checkpoint(model, tiny, "test", samples=tmp_path / "s.png")
    assert result["images"] == 5 and 0 <= result["unscaled"]["a1"] <= 1
    assert (tmp_path / "s.png").stat().st_size > 1000
    assert "| weighted | unscaled |" in markdown_report({"weighted": result})


def test_full_res_fine_tune_from_a_four_stage_model_trains_and_resumes(tiny, tmp_path):
    four = train(TrainConfig(data=str(tiny), out=str(tmp_path / "four"), width=0.125, steps=1, batch=2))  # fmt: skip
    cfg = TrainConfig(data=str(tiny), out=str(tmp_path / "five"), width=0.125, steps=2, batch=2,
                      save_every=1, init=str(four), full_res=True)  # fmt: skip
    model = train(cfg)
    net, meta = checkpoint.load_model(model)
    assert meta.net.full_res and float(net.full_res.head.weight.abs().sum()) > 0  # it learnt
    train(TrainConfig(**{**cfg.__dict__, "steps": 3}))  # resumes with the fifth stage
    assert checkpoint.read_meta(model).version == "w0.125-weighted-s3"
    half = TrainConfig(**{**cfg.__dict__, "steps": 4, "full_res": False})
    with pytest.raises(checkpoint.CheckpointError, match=r"state\.safetensors: it trains .*--full-res"):  # fmt: skip
        train(half)


def test_pose_network_mode_trains_the_pose_network(tiny, tmp_path):
    from depthsvc.train import batch_loss, build

    cfg = TrainConfig(data=str(tiny), out=str(tmp_path), width=0.125, pose="net")
    depth_net, pose_net, _ = build(cfg)
    batch = TripletSampler(load_split(tiny, "train"), seed=0).batch(2)
    rng = np.random.default_rng(0)
    loss, _ = batch_loss(
        depth_net, pose_net, batch, losses.WEIGHTED_SCALES, (0.2, 40.0), rng, "net"
    )
    loss.backward()
    assert all(p.grad is not None for p in pose_net.parameters())
    with pytest.raises(ValueError, match="pose 'gps'"):
        train(TrainConfig(data=str(tiny), out=str(tmp_path), pose="gps"))
