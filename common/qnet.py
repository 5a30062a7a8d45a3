"""The Q-network of thesis sec. 4.1 F.iv (fig. 4.10), its dueling head (eq. 4.10), and an
MLP trunk for vector observations.

The network is rebuilt anywhere from a small frozen config (`NetConfig`, JSON on the wire)
that travels with the weights, so an actor never needs the learner's code or flags to act.

Conv trunk for the 4×120×160 depth stack (thesis: outputs 20×15×32, 7×5×64, 4×3×64,
2×2×64, first kernel 8×6 stride 8). Kernels are (height, width); the thesis gives only
the first layer, the others are chosen as the smallest valid-padding convs that give
exactly the listed sizes and keep the frame's 3:4 aspect in the kernel:

    layer  kernel (h×w)  stride  output (C×H×W)
    conv1  6×8           8       32×15×20   (120−6)//8+1 = 15, (160−8)//8+1 = 20
    conv2  6×8           2       64×5×7     (15−6)//2+1 = 5,   (20−8)//2+1 = 7
    conv3  3×4           1       64×3×4
    conv4  2×3           1       64×2×2     → 256 features, joined with the 4-d goal

Then two fully connected layers: 260 → hidden (512) → 5 Q-values. A cheaper option
(`small_input`, issue 17) averages the frames 2×2 to 60×80 inside the net (so the actors,
which rebuild it from the config, resize alike) before the SMALL_CONV stack. The dueling variant
splits after the trunk into a value stream (hidden → 1) and an advantage stream
(hidden → 5) and recombines them with eq. 4.10.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

from common.net_config import NetConfig


def block_mean(x: torch.Tensor, f: int) -> torch.Tensor:
    """The mean of each f×f block (= avg_pool2d(x, f)) as float, [B, C, H, W] →
    [B, C, H/f, W/f]. The frame is viewed as [N, f, W/f, f] (N = B·C·H/f: each block's f
    rows side by side) and the rows are added first, whole contiguous rows at a time, then
    the f columns; in int16 for uint8 frames (exact). Batch 64 of 4×120×160 on one CPU
    thread, warm: 3.5–3.8 ms, against 4.6–5.2 adding strided views and 14 for avg_pool2d."""
    b, c = x.shape[:2]
    h, w = x.shape[-2] // f, x.shape[-1] // f
    x = x[..., : h * f, : w * f]
    rows = x.contiguous().view(b * c * h, f, w, f)  # a copy only when cropped
    exact = x.dtype == torch.uint8 and f * f * 255 < 2**15
    acc = rows[:, 0].to(torch.int16 if exact else torch.float32)
    for i in range(1, f):
        acc = acc + rows[:, i]  # [N, W/f, f]: the blocks' rows summed
    blocks = acc[..., 0]
    for j in range(1, f):
        blocks = blocks + acc[..., j]  # [N, W/f]
    return blocks.float().mul_(1.0 / (f * f)).view(b, c, h, w)


class FrameConv2d(nn.Conv2d):
    """The first conv, fed raw frames: an nn.Conv2d (same weights, same state_dict) that
    computes `conv(x · scale)` faster when its patches do not overlap (stride ≥ kernel,
    as the thesis's 8×6 / 8 layer): the patches are gathered while still uint8 and the
    conv becomes one matmul, whose weight gradient is one matmul too (oneDNN's weight
    gradient for this strided conv is several times slower). Without gradients (actors,
    target net) the plain conv is used. Either way the ÷255 scaling is applied to the 8×
    smaller output, which is exact (the conv is linear)."""

    def _patchable(self, x: torch.Tensor) -> bool:
        (kh, kw), (sh, sw) = self.kernel_size, self.stride
        h, w = x.shape[-2:]
        oh, ow = (h - kh) // sh + 1, (w - kw) // sw + 1
        plain = self.padding == (0, 0) and self.dilation == (1, 1) and self.groups == 1
        return plain and sh >= kh and sw >= kw and oh * sh <= h and ow * sw <= w

    def forward(self, x: torch.Tensor, scale: float = 1.0) -> torch.Tensor:
        training = torch.is_grad_enabled() and self.weight.requires_grad
        if not (training and self._patchable(x)):  # inference: oneDNN's conv is fastest
            y = F.conv2d(
                x.float(), self.weight, None, self.stride, self.padding, self.dilation, self.groups
            )
            return y * scale + self.bias.view(1, -1, 1, 1)
        (kh, kw), (sh, sw) = self.kernel_size, self.stride
        b, c, h, w = x.shape
        oh, ow = (h - kh) // sh + 1, (w - kw) // sw + 1
        x = x[:, :, : oh * sh, : ow * sw].reshape(b, c, oh, sh, ow, sw)[:, :, :, :kh, :, :kw]
        patches = x.permute(0, 2, 4, 1, 3, 5).reshape(
            b * oh * ow, c * kh * kw
        )  # [B·oh·ow, C·kh·kw]
        y = patches.float() @ self.weight.reshape(self.out_channels, -1).t()  # [B·oh·ow, out]
        y = y * scale + self.bias
        return (
            y.view(b, oh, ow, self.out_channels).permute(0, 3, 1, 2).contiguous()
        )  # [B, out, oh, ow]


class ConvTrunk(nn.Module):
    """Stacked frames [B, stack, H, W(, C)] → features [B, F]. uint8 input is scaled ÷255,
    or with `frame_scale="log"` to ln(1 + q) / ln 256 (common/net_config.py FRAME_SCALES)."""

    def __init__(
        self, frame_shape: list[int], stack: int, layers: list, downsample: int = 1,
        frame_scale: str = "linear",
    ) -> None:  # fmt: skip
        super().__init__()
        self.downsample = downsample  # average-pool factor applied to the frames first
        self.log_scale = frame_scale == "log"
        channels = stack * (frame_shape[2] if len(frame_shape) == 3 else 1)
        convs: list[nn.Module] = []
        for i, (out_ch, kernel, stride) in enumerate(layers):
            conv = FrameConv2d if i == 0 else nn.Conv2d
            convs += [conv(channels, out_ch, tuple(kernel), tuple(stride)), nn.ReLU()]
            channels = out_ch
        self.body = nn.Sequential(*convs, nn.Flatten())
        self.frame_shape = list(frame_shape)
        with torch.no_grad():
            probe = torch.zeros(1, stack, *frame_shape)
            self.out_dim = int(self.body(self._resize(self._to_chw(probe))).shape[1])

    def _to_chw(self, frames: torch.Tensor) -> torch.Tensor:
        if len(self.frame_shape) == 3:  # [B, S, H, W, C] → [B, S·C, H, W]
            b, s, h, w, c = frames.shape
            frames = frames.permute(0, 1, 4, 2, 3).reshape(b, s * c, h, w)
        return frames

    def _resize(self, x: torch.Tensor) -> torch.Tensor:
        if self.downsample == 1:
            return x
        return block_mean(x, self.downsample)  # [B, C, H/f, W/f], still 0..255

    def forward(self, frames: torch.Tensor) -> torch.Tensor:
        uint8 = frames.dtype == torch.uint8
        x = self._resize(self._to_chw(frames))  # 0..255 for uint8 frames
        if uint8 and self.log_scale:  # after the resize: the log of the block's mean code
            x, scale = x.float().log1p_(), 1.0 / math.log(256.0)  # in place: one copy
        else:
            scale = 1.0 / 255.0 if uint8 else 1.0
        return self.body[1:](self.body[0](x, scale))  # [B, C1, H1, W1] → [B, F]


class MlpTrunk(nn.Module):
    """Stacked vectors [B, stack, *shape] → features [B, hidden] through two ReLU layers."""

    def __init__(self, frame_shape: list[int], stack: int, hidden: int) -> None:
        super().__init__()
        in_dim = stack * math.prod(frame_shape)
        self.body = nn.Sequential(
            nn.Flatten(), nn.Linear(in_dim, hidden), nn.ReLU(), nn.Linear(hidden, hidden), nn.ReLU()
        )
        self.out_dim = hidden

    def forward(self, frames: torch.Tensor) -> torch.Tensor:
        return self.body(frames.float())  # [B, hidden]


def dueling_combine(value: torch.Tensor, advantage: torch.Tensor) -> torch.Tensor:
    """Q = V + (A − mean_a A), thesis eq. 4.10. value [B, 1], advantage [B, A] → [B, A]."""
    return value + advantage - advantage.mean(dim=1, keepdim=True)


class QNetwork(nn.Module):
    """Q(s, ·) for s = (stacked frames, vector). Two FC layers after the joined features;
    with `dueling`, a value and an advantage stream of two FC layers each (eq. 4.10)."""

    def __init__(self, net_config: NetConfig) -> None:
        super().__init__()
        cfg = self.net_config = net_config
        if cfg.trunk == "conv":
            self.trunk: nn.Module = ConvTrunk(
                list(cfg.frame_shape), cfg.stack, list(cfg.conv), cfg.downsample, cfg.frame_scale
            )
        else:
            self.trunk = MlpTrunk(list(cfg.frame_shape), cfg.stack, cfg.hidden)
        joined = self.trunk.out_dim + cfg.vec_dim
        hidden, n_actions = cfg.hidden, cfg.n_actions
        self.dueling = cfg.dueling

        def head(out: int) -> nn.Sequential:
            return nn.Sequential(nn.Linear(joined, hidden), nn.ReLU(), nn.Linear(hidden, out))

        if self.dueling:
            self.value_head, self.advantage_head = head(1), head(n_actions)
        else:
            self.q_head = head(n_actions)

    def forward(self, frames: torch.Tensor, vecs: torch.Tensor | None = None) -> torch.Tensor:
        """frames [B, stack, *frame_shape], vecs [B, vec_dim] → Q [B, n_actions]."""
        x = self.trunk(frames)  # [B, F]
        if vecs is not None and vecs.shape[-1] > 0:
            x = torch.cat([x, vecs.float()], dim=1)  # [B, F + vec_dim]
        if self.dueling:
            return dueling_combine(self.value_head(x), self.advantage_head(x))
        return self.q_head(x)


def build_qnet(net_config: NetConfig) -> QNetwork:
    """Rebuild the network from the config that travels with its weights."""
    return QNetwork(net_config)
