"""The inference backends compute the same depth as the training module."""

import numpy as np
import pytest
import torch
from torch import nn

from depthsvc.inference import BACKENDS, fold_batchnorm, fold_conv_bn
from depthsvc.layers import disp_to_depth
from depthsvc.predictor import DepthPredictor

torch.set_num_threads(1)


def test_folding_one_conv_and_batch_norm_by_hand():
    conv = nn.Conv2d(1, 1, 1, bias=False)
    bn = nn.BatchNorm2d(1).eval()
    with torch.no_grad():
        conv.weight.fill_(2.0)
        bn.weight.fill_(3.0)
        bn.bias.fill_(1.0)
        bn.running_mean.fill_(4.0)
        bn.running_var.fill_(9.0 - bn.eps)  # √(σ² + ε) = 3
    fused = fold_conv_bn(conv, bn)
    # BN(2x) = 3·(2x − 4)/3 + 1 = 2x − 3
    assert fused.weight.item() == pytest.approx(2.0)
    assert fused.bias.item() == pytest.approx(-3.0)
    x = torch.tensor([[[[5.0]]]])
    assert fused(x).item() == pytest.approx(7.0)
    assert bn(conv(x)).item() == pytest.approx(7.0)


def test_folded_network_has_no_batch_norm_left_and_the_same_output():
    pred = DepthPredictor.load()
    folded = fold_batchnorm(pred.net)
    assert not any(isinstance(m, nn.BatchNorm2d) for m in folded.modules())
    assert any(isinstance(m, nn.BatchNorm2d) for m in pred.net.modules())  # a copy
    x = torch.rand(2, 3, 120, 160, generator=torch.Generator().manual_seed(0))
    with torch.inference_mode():
        torch.testing.assert_close(folded(x)[-1], pred.net(x)[-1], atol=1e-5, rtol=1e-4)


@pytest.mark.parametrize("backend", [b for b in BACKENDS if b not in ("eager", "compile")])
def test_every_backend_gives_the_eager_depth(backend):
    frames = np.random.default_rng(1).integers(0, 256, (2, 120, 160, 3), dtype=np.uint8)
    eager = DepthPredictor.load().predict(frames)
    other = DepthPredictor.load(backend=backend).predict(frames)
    rel = np.abs(other - eager) / eager
    limit = 0.05 if backend == "onnx-int8" else 1e-4  # int8 weights: close, not equal
    assert np.median(rel) < limit, (backend, float(np.median(rel)))


def test_an_unknown_backend_is_named():
    with pytest.raises(ValueError, match="unknown depth backend 'tpu'"):
        DepthPredictor.load(backend="tpu")


def test_a_full_res_model_predicts_at_frame_size_under_every_backend(tmp_path):
    from depthsvc.checkpoint import DepthMeta, save_model
    from depthsvc.networks import DepthNet, DepthNetConfig

    torch.manual_seed(0)
    net = DepthNet(DepthNetConfig(width=0.125, full_res=True)).eval()
    with torch.no_grad():  # a correction that is not zero, so the fifth stage counts
        net.full_res.head.weight.normal_(0, 0.5)
    path = tmp_path / "full.safetensors"
    save_model(path, net, DepthMeta(net=net.config))
    frames = np.random.default_rng(2).integers(0, 256, (2, 120, 160, 3), dtype=np.uint8)
    eager = DepthPredictor.load(path).predict(frames)
    assert eager.shape == (2, 120, 160)
    x = torch.from_numpy(frames).permute(0, 3, 1, 2).float() / 255
    with torch.no_grad():  # the fourth scale upsampled: what a four-stage model would give
        up = torch.nn.functional.interpolate(net(x)[3], size=(120, 160), mode="bilinear")
    half = disp_to_depth(up, 0.2, 40.0)[:, 0].numpy()
    assert np.median(np.abs(half - eager) / eager) > 0.01  # the fifth stage is what it reads
    for backend in ("folded", "onnx"):
        other = DepthPredictor.load(path, backend=backend).predict(frames)
        assert np.median(np.abs(other - eager) / eager) < 1e-4, backend
