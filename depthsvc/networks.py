"""The depth U-Net (thesis fig. 3.6, tables 3.1/3.2) and the pose network (fig. 3.7).

Both take a width multiplier: `width=1.0` is the thesis's channel plan (32, 64, 128, 256,
512 in the encoder; 512→256→128→64→32→1 in the decoder), smaller widths scale every
channel count so that a CPU-sized variant exists. Every stride-2 step rounds up, so a
120-pixel-high frame gives 60, 30, 15, 8, 4 rows: 120 is not divisible by 32, and each
decoder stage is upsampled to the *exact* size of its skip feature (never a pad or crop).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn

ENCODER_CHANNELS = (32, 64, 128, 256, 512)  # table 3.1: conv1, resblock1..4
DECODER_CHANNELS = (256, 128, 64, 32)  # table 3.2: upconv1..4 / conv3..5 outputs
POSE_CHANNELS = (16, 32, 64, 128, 256, 512)  # fig. 3.7: "from 16 to 512 exponentially"


def scaled(channels: int, width: float) -> int:
    """Channel count under the width multiplier (at least 4, a multiple of 4)."""
    return max(4, round(channels * width / 4.0) * 4)


@dataclass(frozen=True)
class DepthNetConfig:
    """What fixes the depth network's architecture; stored in every checkpoint."""

    width: float = 0.25  # channel multiplier; 1.0 is the thesis's network
    blocks_per_stage: int = 3  # table 3.1: each resblock repeated 3 times
    decoder_convs: int = 1  # table 3.2 repeats conv2..4 3 times; 1 keeps CPU inference fast
    # a fifth decoder stage at the frame's own size (FullResStage); without it the finest
    # disparity is at H/2, and a pole 3–5 pixels wide is 1.5–2.5 there
    full_res: bool = False


def conv_bn_relu(c_in: int, c_out: int, k: int = 3, stride: int = 1) -> nn.Sequential:
    return nn.Sequential(
        nn.Conv2d(c_in, c_out, k, stride, padding=k // 2, bias=False),
        nn.BatchNorm2d(c_out),
        nn.ReLU(inplace=True),
    )


class Bottleneck(nn.Module):
    """ResNet bottleneck 1×1 → 3×3 → 1×1 with an identity shortcut, H(x) = F(x) + x (eq. 3.9)."""

    def __init__(self, c_in: int, c_out: int, stride: int) -> None:
        super().__init__()
        mid = max(4, c_out // 4)
        self.body = nn.Sequential(
            conv_bn_relu(c_in, mid, 1),
            conv_bn_relu(mid, mid, 3, stride),
            nn.Conv2d(mid, c_out, 1, bias=False),
            nn.BatchNorm2d(c_out),
        )
        self.shortcut = nn.Identity()
        if stride != 1 or c_in != c_out:
            self.shortcut = nn.Sequential(
                nn.Conv2d(c_in, c_out, 1, stride, bias=False), nn.BatchNorm2d(c_out)
            )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return F.relu(self.body(x) + self.shortcut(x))


def res_stage(c_in: int, c_out: int, blocks: int, stride: int) -> nn.Sequential:
    layers = [Bottleneck(c_in, c_out, stride)]
    layers += [Bottleneck(c_out, c_out, 1) for _ in range(blocks - 1)]
    return nn.Sequential(*layers)


class DepthEncoder(nn.Module):
    """Table 3.1: conv1 7×7/2, max-pool 3×3/2, four stages of bottleneck blocks."""

    def __init__(self, in_channels: int, channels: tuple[int, ...], blocks: int) -> None:
        super().__init__()
        self.conv1 = conv_bn_relu(in_channels, channels[0], 7, 2)
        self.pool = nn.MaxPool2d(3, 2, padding=1)
        strides = (1, 2, 2, 2)  # stage 1 keeps the pooled size, as in ResNet
        self.stages = nn.ModuleList(
            res_stage(channels[i], channels[i + 1], blocks, strides[i]) for i in range(4)
        )

    def forward(self, x: torch.Tensor) -> list[torch.Tensor]:
        feats = [self.conv1(x)]  # [B, c0, H/2, W/2]
        y = self.pool(feats[0])
        for stage in self.stages:
            y = stage(y)
            feats.append(y)  # [B, c1..c4, H/4 .. H/32]
        return feats


class FullResStage(nn.Module):
    """The decoder's last step to the frame's own size (the thesis's decoder restores "the
    original size"; the four stages of table 3.2 stop at H/2): the H/2 features upsampled
    and fused with the frame itself, the only full-resolution input there is, and a
    correction added to the bilinearly upsampled H/2 disparity logit. The correction is
    zero at initialisation, so a model fine-tuned from a four-stage one starts where that
    one stood."""

    def __init__(self, c_in: int, channels: int) -> None:
        super().__init__()
        self.up = conv_bn_relu(c_in, channels)
        self.fuse = conv_bn_relu(channels + 3, channels)
        self.head = nn.Conv2d(channels, 1, 3, padding=1)
        nn.init.zeros_(self.head.weight)
        nn.init.zeros_(self.head.bias)

    def forward(self, x: torch.Tensor, logit: torch.Tensor, image: torch.Tensor) -> torch.Tensor:
        size = image.shape[-2:]
        x = F.interpolate(self.up(x), size=size, mode="nearest")
        x = self.fuse(torch.cat([x, image], dim=1))
        base = F.interpolate(logit, size=size, mode="bilinear", align_corners=False)
        return torch.sigmoid(base + self.head(x))


class DepthNet(nn.Module):
    """U-Net of fig. 3.6(a): sigmoid disparity at four decoder scales, coarsest first
    (five with `full_res`)."""

    def __init__(self, config: DepthNetConfig = DepthNetConfig()) -> None:
        super().__init__()
        self.config = config
        enc = tuple(scaled(c, config.width) for c in ENCODER_CHANNELS)
        dec = tuple(scaled(c, config.width) for c in DECODER_CHANNELS)
        self.encoder = DepthEncoder(3, enc, config.blocks_per_stage)
        # Conv 2: 3×3 blocks on the bottleneck feature (table 3.2, first row)
        self.bottleneck = nn.Sequential(
            *[conv_bn_relu(enc[4], enc[4]) for _ in range(config.decoder_convs)]
        )
        skips = (enc[3], enc[2], enc[1], enc[0])
        ins = (enc[4], *dec[:-1])
        self.upconvs = nn.ModuleList(conv_bn_relu(ins[i], dec[i]) for i in range(4))
        self.fuse = nn.ModuleList(
            nn.Sequential(
                conv_bn_relu(dec[i] + skips[i], dec[i]),
                *[conv_bn_relu(dec[i], dec[i]) for _ in range(config.decoder_convs - 1)],
            )
            for i in range(4)
        )
        self.disp_heads = nn.ModuleList(nn.Conv2d(dec[i], 1, 3, padding=1) for i in range(4))
        self.full_res = FullResStage(dec[3], scaled(16, config.width)) if config.full_res else None
        self.register_buffer("rgb_mean", torch.tensor([0.45, 0.45, 0.45]).view(1, 3, 1, 1))
        self.register_buffer("rgb_std", torch.tensor([0.225, 0.225, 0.225]).view(1, 3, 1, 1))

    @property
    def scales(self) -> int:
        """How many disparities `forward` returns (the loss weighs each: eq. 3.20)."""
        return len(self.disp_heads) + (self.full_res is not None)

    def forward(self, image: torch.Tensor) -> list[torch.Tensor]:
        """image [B,3,H,W] in [0,1] → sigmoid disparities, coarsest first:
        [B,1,H/16,W/16], [B,1,H/8,W/8], [B,1,H/4,W/4], [B,1,H/2,W/2] (sizes rounded up),
        and [B,1,H,W] with `full_res`."""
        normed = (image - self.rgb_mean) / self.rgb_std
        feats = self.encoder(normed)
        x = self.bottleneck(feats[4])
        disps = []
        for i in range(4):
            skip = feats[3 - i]
            x = self.upconvs[i](x)
            # upsample to the skip's exact size: 4→8 rows, 8→15, 15→30, 30→60 at 120 px
            x = F.interpolate(x, size=skip.shape[-2:], mode="nearest")
            x = self.fuse[i](torch.cat([x, skip], dim=1))
            logit = self.disp_heads[i](x)
            disps.append(torch.sigmoid(logit))
        if self.full_res is not None:
            disps.append(self.full_res(x, logit, normed))
        return disps


class PoseNet(nn.Module):
    """Fig. 3.7: ResNet-style encoder on two stacked frames (6 channels, 16→512 channels),
    a decoder of conv blocks and global average pooling to 6 numbers: axis-angle rotation
    and translation of the target→reference camera motion."""

    def __init__(self, width: float = 0.25, planar: bool = False) -> None:
        super().__init__()
        # planar: level flight at a fixed altitude — rotation about the camera's vertical
        # axis (y, down) and translation in its horizontal plane (x, z) only
        self.planar = planar
        dof = [0.0, 1, 0, 1, 0, 1] if planar else [1.0] * 6
        self.register_buffer("dof", torch.tensor(dof), persistent=False)
        ch = tuple(scaled(c, width) for c in POSE_CHANNELS)
        self.stem = conv_bn_relu(6, ch[0], 7, 2)
        self.stages = nn.Sequential(*[Bottleneck(ch[i], ch[i + 1], 2) for i in range(5)])
        self.decoder = nn.Sequential(
            conv_bn_relu(ch[5], ch[4], 1),
            conv_bn_relu(ch[4], ch[4]),
            conv_bn_relu(ch[4], ch[4]),
            conv_bn_relu(ch[4], ch[4]),
            nn.Conv2d(ch[4], 6, 1),
        )
        # training feeds each pair in time order (later frame as target: depthsvc/train.py
        # `net_poses`), so the camera always moved forward (+z): start there, not at a
        # random direction, and rotation at the identity
        nn.init.constant_(self.decoder[-1].bias, 0.0)
        with torch.no_grad():
            self.decoder[-1].bias[5] = 1.0

    def forward(self, target: torch.Tensor, reference: torch.Tensor) -> torch.Tensor:
        """target, reference [B,3,H,W] in [0,1] → [B,6] (axis-angle [:3], translation [3:]):
        T_target→reference."""
        x = torch.cat([target, reference], dim=1) - 0.45
        x = self.decoder(self.stages(self.stem(x)))  # [B, 6, h, w]
        # small outputs at initialisation (training starts near the identity motion), but
        # not Monodepth2's 0.01: at 0.1 a 0.2 rad turn is learnt in far fewer CPU steps
        return 0.1 * x.mean(dim=(2, 3)) * self.dof
