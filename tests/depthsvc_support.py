"""What the depth-service tests share: a tiny real depth model and loopback Zenoh sessions.

`MeanDisparityNet` is a real torch conv net with fixed weights whose disparity is the
pixel's channel mean, so a frame filled with value v comes back as the known depth
`expected_depth(v)` (eq. 3.26): each client can tell its own frame's answer from others'.
"""

from __future__ import annotations

import threading
from collections.abc import Iterator
from contextlib import ExitStack, contextmanager

import numpy as np
import torch
import zenoh
from torch import nn

from common.zenoh_setup import ZenohOptions, build_config, free_port, loopback
from depthsvc.checkpoint import DepthMeta
from depthsvc.predictor import DepthPredictor

FRAME_SHAPE = (120, 160, 3)


class MeanDisparityNet(nn.Module):
    """disp = mean over RGB of the input at half resolution, the predictor's finest scale."""

    def __init__(self) -> None:
        super().__init__()
        self.mix = nn.Conv2d(3, 1, kernel_size=1, bias=False)
        with torch.no_grad():
            self.mix.weight.fill_(1.0 / 3.0)
        self.pool = nn.AvgPool2d(2)

    def forward(self, x: torch.Tensor) -> list[torch.Tensor]:  # x: [B, 3, H, W] in [0, 1]
        return [self.pool(self.mix(x))]  # [B, 1, H/2, W/2]


def tiny_predictor(version: str = "tiny-mean") -> DepthPredictor:
    return DepthPredictor(MeanDisparityNet(), DepthMeta(version=version), torch_threads=1)


def expected_depth(value: int) -> float:
    """Depth of a frame filled with `value`: D = 1 / ((1/Dmin − 1/Dmax)·v/255 + 1/Dmax)."""
    meta = DepthMeta()
    a, b = 1.0 / meta.min_depth, 1.0 / meta.max_depth
    return 1.0 / ((a - b) * value / 255.0 + b)


def filled_frame(value: int) -> np.ndarray:
    return np.full(FRAME_SHAPE, value, dtype=np.uint8)  # [120, 160, 3]


class GatedPredictor:
    """The tiny predictor behind a gate: holds each batch until the test opens it."""

    def __init__(self) -> None:
        self.inner = tiny_predictor("tiny-gated")
        self.version = self.inner.version
        self.gate = threading.Event()
        self.entered = threading.Event()

    def predict(self, frames: np.ndarray) -> np.ndarray:
        self.entered.set()
        if not self.gate.wait(20):
            raise TimeoutError("test never opened the gate")
        return self.inner.predict(frames)


@contextmanager
def loopback_sessions(n: int) -> Iterator[tuple[str, list[zenoh.Session]]]:
    """n peers connected to a hub that listens on a free loopback port (all closed after)."""
    endpoint = loopback(free_port())
    with ExitStack() as stack:
        hub = zenoh.open(build_config(ZenohOptions(listen=(endpoint,))))
        stack.callback(hub.close)
        peers = []
        for _ in range(n):
            peer = zenoh.open(build_config(ZenohOptions(connect=(endpoint,))))
            stack.callback(peer.close)
            peers.append(peer)
        yield endpoint, peers
