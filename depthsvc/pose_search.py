"""The turn and the translation direction found by a search of the photometric error
(issue 22, part 1).

The pose network (fig. 3.7) learns the one-frame turn but cannot read the flights'
sideways drift from two frames, not even when trained on the true poses
(bench/pose_probe.py). The photometric error does tell the direction: with the depth and
the true rotation held, it rises smoothly on both sides of the true direction, still
rising 20° off (bench/photometric_basin.py --perturb direction). A yaw error moves every
pixel alike and a sideways drift moves the near ones more, so the two are searched
together: each candidate turns the pose's rotation and its translation about the camera's
vertical axis (level flight), the reference is warped into the target with it (eq. 3.11)
and the candidate whose warp differs least from the target is kept. Coarse to fine: a wide
grid on small images first, then narrower grids around the winner on larger ones.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F

from depthsvc import layers


def grid(lo: float, hi: float, step: float) -> tuple[float, ...]:
    """lo, lo + step, …, hi."""
    return tuple(lo + i * step for i in range(round((hi - lo) / step) + 1))


# stages of (downscale of the frame, {what: offsets in degrees}); every combination of a
# stage's offsets is tried around the winner so far. The first stage spans the composed
# long baselines' turn errors (a turn-rate change within 0.4 s: up to ~10°) and the drift
# (up to 0.3 of the speed: ±16.7°)
SEARCHES: dict[str, tuple[tuple[int, dict[str, tuple[float, ...]]], ...]] = {
    # one frame apart (5–10 cm) the drift moves the image too little to tell it from a yaw
    # error (bench/direction_search.py: the direction comes out worse than the prior's),
    # so such a pair is only turned
    "turn": (
        (8, {"yaw": grid(-6, 6, 1)}),
        (4, {"yaw": grid(-0.75, 0.75, 0.25)}),
    ),
    "turn-direction": (
        (8, {"yaw": grid(-12, 12, 1.5), "direction": grid(-16, 16, 4)}),
        (4, {"yaw": grid(-1.5, 1.5, 0.5), "direction": grid(-4, 4, 1)}),
        (4, {"yaw": grid(-0.25, 0.25, 0.125), "direction": grid(-1, 1, 0.5)}),
    ),
}


def _yaw(deg: torch.Tensor, dtype: torch.dtype) -> torch.Tensor:
    """Rotations [B,3,3] by deg [B] about the camera's vertical axis (+z towards +x)."""
    rad = deg.to(dtype) * (math.pi / 180)
    c, s, zero, one = torch.cos(rad), torch.sin(rad), torch.zeros_like(rad), torch.ones_like(rad)
    return torch.stack([c, zero, s, zero, one, zero, -s, zero, c], 1).view(-1, 3, 3)


def adjust(poses: torch.Tensor, yaw_deg: torch.Tensor, direction_deg: torch.Tensor) -> torch.Tensor:
    """[B,4,4] rigid transforms with the rotation turned by yaw_deg [B] and the translation
    by direction_deg [B], both about the camera's vertical axis; |t| is kept."""
    rot = _yaw(yaw_deg, poses.dtype) @ poses[:, :3, :3]
    return layers.rigid(rot, _yaw(direction_deg, poses.dtype) @ poses[:, :3, 3:])


def warp_cost(
    target: torch.Tensor, reference: torch.Tensor, depth: torch.Tensor, poses: torch.Tensor,
    k: torch.Tensor,
) -> torch.Tensor:  # fmt: skip
    """Mean |I_r→t − I_t| (eq. 3.18 with α = 0: the SSIM term costs 3.5× the warp on this
    CPU and the search tries hundreds of candidates) of the reference warped into the
    target with each pose: [B]."""
    return (layers.warp(reference, depth, poses, k) - target).abs().mean(dim=(1, 2, 3))


def search(
    target: torch.Tensor,
    reference: torch.Tensor,
    depth: torch.Tensor,
    poses: torch.Tensor,
    k: torch.Tensor,
    kind: str = "turn-direction",
) -> tuple[torch.Tensor, torch.Tensor]:
    """The turns (yaw, direction) [B] each, degrees, to give each pose (`adjust`) so that
    the reference explains the target best: target, reference [B,3,H,W], depth [B,1,h,w]
    of the target (resized to each stage), poses T_t→r [B,4,4], k [B,3,3] for H×W; `kind`
    names the SEARCHES. A stage's candidates are warped in one batch. No gradient."""
    if kind not in SEARCHES:
        raise ValueError(f"pose search {kind!r}: {', '.join(SEARCHES)}")
    b, (height, width) = len(poses), target.shape[-2:]
    found = {
        "yaw": torch.zeros(b, dtype=poses.dtype),
        "direction": torch.zeros(b, dtype=poses.dtype),
    }
    with torch.no_grad():
        for downscale, stage in SEARCHES[kind]:
            h, w = max(1, height // downscale), max(1, width // downscale)
            small = [F.interpolate(x, size=(h, w), mode="area") for x in (target, reference)]
            d = F.interpolate(depth, size=(h, w), mode="bilinear", align_corners=False)
            k_s = layers.scale_intrinsics(k, h / height, w / width)
            names = list(stage)
            combos = torch.cartesian_prod(
                *[torch.tensor(stage[n], dtype=poses.dtype) for n in names]
            )
            combos = combos.view(-1, len(names))  # [C, what]
            n = len(combos)
            cand = {key: v.repeat_interleave(n) for key, v in found.items()}  # sample-major
            for i, key in enumerate(names):
                cand[key] = cand[key] + combos[:, i].repeat(b)
            posed = adjust(poses.repeat_interleave(n, 0), cand["yaw"], cand["direction"])
            each = [x.repeat_interleave(n, 0) for x in (*small, d, k_s)]
            cost = warp_cost(*each[:3], posed, each[3]).view(b, n)
            best = combos[cost.argmin(dim=1)]  # [B, what]
            for i, key in enumerate(names):
                found[key] = found[key] + best[:, i]
    return found["yaw"], found["direction"]
