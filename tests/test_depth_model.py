"""Depth/pose networks at 120×160, the checkpoint module and the predictor."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from safetensors.torch import save_file

from depthsvc.checkpoint import CheckpointError, DepthMeta, load_model, meta_to_json, save_model
from depthsvc.networks import DepthNet, DepthNetConfig, PoseNet, scaled
from depthsvc.predictor import SHIPPED_WEIGHTS, DepthPredictor

torch.set_num_threads(1)


def test_depth_net_gives_four_sigmoid_scales_at_exact_sizes():
    net = DepthNet(DepthNetConfig(width=0.125)).eval()
    with torch.no_grad():
        disps = net(torch.rand(2, 3, 120, 160))
    # 120 rows halve to 60, 30, 15, 8 (rounded up), 4: every skip matched exactly
    assert [tuple(d.shape) for d in disps] == [
        (2, 1, 8, 10),
        (2, 1, 15, 20),
        (2, 1, 30, 40),
        (2, 1, 60, 80),
    ]
    assert all(((d > 0) & (d < 1)).all() for d in disps)


def test_full_res_stage_adds_a_fifth_scale_that_starts_as_the_upsampled_fourth():
    net = DepthNet(DepthNetConfig(width=0.125, full_res=True)).eval()
    with torch.no_grad():
        disps = net(torch.rand(2, 3, 120, 160))
        net.disp_heads[3].bias.fill_(2.0)  # the fourth scale pushed away from 0.5
        d4, d5 = net(torch.rand(2, 3, 120, 160))[3:]
    assert [tuple(d.shape) for d in disps][3:] == [(2, 1, 60, 80), (2, 1, 120, 160)]
    # the correction is zero at initialisation: the full-size disparity is the fourth
    # scale's logit upsampled, so it reads what the fourth scale reads, upsampled
    up = torch.nn.functional.interpolate(d4, size=(120, 160), mode="bilinear", align_corners=False)
    assert float(d4.mean()) > 0.6
    assert torch.allclose(d5, up, atol=0.02)


def test_init_from_a_four_scale_model_grows_the_full_res_stage(tmp_path):
    from depthsvc.train import load_init

    small = DepthNet(DepthNetConfig(width=0.125))
    save_model(tmp_path / "four.safetensors", small, DepthMeta(net=small.config))
    grown = DepthNet(DepthNetConfig(width=0.125, full_res=True))
    load_init(grown, tmp_path / "four.safetensors")
    assert torch.equal(grown.disp_heads[3].weight, small.disp_heads[3].weight)
    assert float(grown.full_res.head.weight.abs().sum()) == 0.0  # the new stage, fresh
    with pytest.raises(CheckpointError, match=r"four\.safetensors: its network .* same --width"):
        load_init(
            DepthNet(DepthNetConfig(width=0.25, full_res=True)), tmp_path / "four.safetensors"
        )
    save_model(tmp_path / "five.safetensors", grown, DepthMeta(net=grown.config))
    with pytest.raises(CheckpointError, match=r"five\.safetensors: its network"):
        load_init(
            DepthNet(DepthNetConfig(width=0.125)), tmp_path / "five.safetensors"
        )  # no shrinking
    loaded, meta = load_model(tmp_path / "five.safetensors")
    assert meta.net.full_res and loaded.full_res is not None


def test_pose_net_outputs_six_dof():
    out = PoseNet(0.125)(torch.rand(3, 3, 120, 160), torch.rand(3, 3, 120, 160))
    assert out.shape == (3, 6)


def test_width_multiplier_scales_channels():
    assert scaled(512, 1.0) == 512 and scaled(512, 0.25) == 128 and scaled(32, 0.05) == 4
    small = sum(p.numel() for p in DepthNet(DepthNetConfig(width=0.125)).parameters())
    big = sum(p.numel() for p in DepthNet(DepthNetConfig(width=0.25)).parameters())
    assert 3 < big / small < 5  # parameters grow ~quadratically with width


def test_checkpoint_round_trip(tmp_path):
    net = DepthNet(DepthNetConfig(width=0.125)).eval()
    meta = DepthMeta(net=net.config, version="test-1", extra={"note": "x"})
    save_model(tmp_path / "m.safetensors", net, meta)
    loaded, meta2 = load_model(tmp_path / "m.safetensors")
    assert meta2 == meta
    x = torch.rand(1, 3, 120, 160)
    with torch.no_grad():
        assert torch.equal(net(x)[-1], loaded(x)[-1])


def test_checkpoint_of_another_size_or_width_is_refused(tmp_path):
    net = DepthNet(DepthNetConfig(width=0.125))
    path = tmp_path / "big.safetensors"
    save_model(path, net, DepthMeta(net=net.config, height=240, width_px=320))
    with pytest.raises(
        CheckpointError, match=r"big\.safetensors: trained on 240×320 frames, expected 120×160"
    ):
        load_model(path)
    # tensors of width 0.125 under metadata that claims width 0.25
    lie = DepthMeta(net=DepthNetConfig(width=0.25))
    save_file({k: v.contiguous() for k, v in net.state_dict().items()}, tmp_path / "lie.safetensors",
              {"oda_depth": meta_to_json(lie)})  # fmt: skip
    with pytest.raises(CheckpointError, match=r"lie\.safetensors: tensor .* has shape"):
        load_model(tmp_path / "lie.safetensors")


def test_corrupt_or_foreign_checkpoints_name_the_file(tmp_path):
    bad = tmp_path / "garbage.safetensors"
    bad.write_bytes(b"\x00" * 64)
    with pytest.raises(CheckpointError, match=r"garbage\.safetensors: not a readable safetensors"):
        load_model(bad)
    with pytest.raises(CheckpointError, match=r"nope\.safetensors: no such checkpoint"):
        load_model(tmp_path / "nope.safetensors")
    foreign = tmp_path / "foreign.safetensors"
    save_file({"w": torch.zeros(2)}, foreign, {"oda_depth": json.dumps({"format": "other"})})
    with pytest.raises(CheckpointError, match=r"foreign\.safetensors"):
        load_model(foreign)


def test_shipped_predictor_returns_metres_in_range():
    pred = DepthPredictor.load()
    assert SHIPPED_WEIGHTS.stat().st_size <= 10 * 2**20
    assert isinstance(pred.version, str) and pred.version
    frames = np.random.default_rng(0).integers(0, 256, (2, 120, 160, 3), dtype=np.uint8)
    depth = pred.predict(frames)
    assert depth.shape == (2, 120, 160) and depth.dtype == np.float32
    assert (depth >= pred.meta.min_depth - 1e-4).all() and (
        depth <= pred.meta.max_depth + 1e-3
    ).all()
    with pytest.raises(ValueError, match=r"uint8 \[B,120,160,3\], got uint8 \[120, 160, 3\]"):
        pred.predict(frames[0])
    with pytest.raises(ValueError, match="got float32"):
        pred.predict(frames.astype(np.float32))
