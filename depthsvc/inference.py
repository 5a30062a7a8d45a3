"""Faster forward passes of a trained depth network, for inference only.

The service needs one thing from the network: the finest sigmoid disparity. Backends,
each the same function of the input (checked in tests/test_depth_inference.py):

- `eager`: the training module as it is (batch norm as separate layers);
- `folded`: batch norm folded into the convolution before it (inference uses the running
  statistics, so BN(conv(x)) = conv'(x) with W' = W·γ/√(σ²+ε), b' = (b − μ)·γ/√(σ²+ε) + β);
- `compile`: the folded module through `torch.compile`;
- `onnx`: the folded module exported to ONNX and run by ONNX Runtime (fp32), one thread;
- `onnx-int8`: the same with weights quantised to int8 (ONNX Runtime's dynamic
  quantisation).

bench/bench_depth.py measures them side by side; docs/DEPTHSVC.md records which ships.
"""

from __future__ import annotations

import copy
import io
import itertools
from collections.abc import Callable

import torch
from torch import nn

from depthsvc import BACKENDS

Forward = Callable[[torch.Tensor], torch.Tensor]  # image [B,3,H,W] in [0,1] → disp [B,1,h,w]


def fold_conv_bn(conv: nn.Conv2d, bn: nn.BatchNorm2d) -> nn.Conv2d:
    """One convolution equal to `bn(conv(x))` with bn's running statistics."""
    scale = bn.weight / torch.sqrt(bn.running_var + bn.eps)  # [C_out]
    fused = nn.Conv2d(
        conv.in_channels, conv.out_channels, conv.kernel_size, conv.stride,
        conv.padding, conv.dilation, conv.groups, bias=True,
    )  # fmt: skip
    bias = conv.bias if conv.bias is not None else torch.zeros_like(bn.running_mean)
    with torch.no_grad():
        fused.weight.copy_(conv.weight * scale[:, None, None, None])
        fused.bias.copy_((bias - bn.running_mean) * scale + bn.bias)
    return fused


def fold_batchnorm(net: nn.Module) -> nn.Module:
    """A copy of `net` (in eval mode) with every Conv2d → BatchNorm2d pair inside a
    Sequential fused into one Conv2d (the BN replaced by Identity)."""
    net = copy.deepcopy(net).eval()
    for module in net.modules():
        if not isinstance(module, nn.Sequential):
            continue
        names = list(module._modules)
        for a, b in itertools.pairwise(names):
            conv, bn = module._modules[a], module._modules[b]
            if isinstance(conv, nn.Conv2d) and isinstance(bn, nn.BatchNorm2d):
                module._modules[a] = fold_conv_bn(conv, bn)
                module._modules[b] = nn.Identity()
    return net


class FinestDisparity(nn.Module):
    """The depth network reduced to what inference reads: the finest scale."""

    def __init__(self, net: nn.Module) -> None:
        super().__init__()
        self.net = net

    def forward(self, image: torch.Tensor) -> torch.Tensor:
        return self.net(image)[-1]  # [B,1,H/2,W/2], or [B,1,H,W] with full_res


def build_forward(net: nn.Module, backend: str, frame_hw: tuple[int, int]) -> Forward:
    """The finest-disparity function of `net` under `backend` (one of BACKENDS)."""
    if backend not in BACKENDS:
        raise ValueError(f"unknown depth backend {backend!r}: one of {', '.join(BACKENDS)}")
    if backend == "eager":
        return FinestDisparity(net.eval())
    folded = FinestDisparity(fold_batchnorm(net))
    if backend == "folded":
        return folded
    if backend == "compile":
        return torch.compile(folded, dynamic=True)
    return _onnx_forward(folded, frame_hw, int8=backend == "onnx-int8")


def _onnx_forward(module: nn.Module, frame_hw: tuple[int, int], int8: bool) -> Forward:
    import numpy as np
    import onnxruntime as ort

    buf = io.BytesIO()
    example = torch.zeros(1, 3, *frame_hw)
    torch.onnx.export(
        module, (example,), buf, dynamo=False, opset_version=17,
        input_names=["image"], output_names=["disp"], dynamic_axes={"image": {0: "batch"}},
    )  # fmt: skip
    model = buf.getvalue()
    if int8:
        model = _quantize_int8(model)
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = max(1, torch.get_num_threads())  # the process's thread budget
    opts.inter_op_num_threads = 1
    session = ort.InferenceSession(model, opts, providers=["CPUExecutionProvider"])

    def forward(image: torch.Tensor) -> torch.Tensor:
        x = np.ascontiguousarray(image.numpy(), dtype=np.float32)
        return torch.from_numpy(session.run(["disp"], {"image": x})[0])

    return forward


def _quantize_int8(model: bytes) -> bytes:
    import tempfile
    from pathlib import Path

    from onnxruntime.quantization import QuantType, quantize_dynamic

    with tempfile.TemporaryDirectory() as tmp:
        src, dst = Path(tmp) / "fp32.onnx", Path(tmp) / "int8.onnx"
        src.write_bytes(model)
        quantize_dynamic(str(src), str(dst), weight_type=QuantType.QInt8)
        return dst.read_bytes()
