"""The inference backends compute the same depth as the training module."""

import numpy as np
import pytest
import torch
from torch import nn

from depthsvc.inference import BACKENDS, fold_batchnorm, fold_conv_bn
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
