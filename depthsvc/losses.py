"""The self-supervised training signal of thesis ch. 3 as pure functions (the geometry it
warps with is in depthsvc/layers.py).

Images are float tensors in [0, 1], [B,3,H,W]; depths and disparities [B,1,H,W]; poses
4×4 camera-to-camera transforms [B,4,4] in the OpenCV camera convention (x right, y down,
z forward). Every function cites the equation it implements; weights and switches are
arguments, never globals read inside.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

SSIM_C1 = 0.01**2  # eq. 3.17, from [91]
SSIM_C2 = 0.03**2
ALPHA = 0.85  # eq. 3.18
SMOOTHNESS_LAMBDA = 1e-3  # λ of eq. 3.20, sec. 3.2 B
WEIGHTED_SCALES = (0.125, 0.25, 0.5, 1.0)  # w of eq. 3.20, coarsest → finest
EQUAL_SCALES = (0.25, 0.25, 0.25, 0.25)  # "ours w/o wt": the plain average over scales
SCALE_WEIGHTINGS = ("weighted", "equal")


def scale_weights(kind: str, scales: int) -> tuple[float, ...]:
    """w of eq. 3.20 for `scales` decoder scales, coarsest first: "weighted" halves from
    the finest (1) towards the coarsest (WEIGHTED_SCALES for four), "equal" is 1/scales."""
    if kind == "weighted":
        return tuple(0.5 ** (scales - 1 - i) for i in range(scales))
    if kind == "equal":
        return (1.0 / scales,) * scales
    raise ValueError(f"scale weights {kind!r}: choose one of {', '.join(SCALE_WEIGHTINGS)}")


def ssim(x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    """Per-pixel SSIM over 3×3 windows, eq. 3.17 (C1 = 0.01², C2 = 0.03²): [B,C,H,W]."""
    x, y = F.pad(x, (1, 1, 1, 1), mode="reflect"), F.pad(y, (1, 1, 1, 1), mode="reflect")
    mu_x, mu_y = F.avg_pool2d(x, 3, 1), F.avg_pool2d(y, 3, 1)
    sigma_x = F.avg_pool2d(x * x, 3, 1) - mu_x**2
    sigma_y = F.avg_pool2d(y * y, 3, 1) - mu_y**2
    sigma_xy = F.avg_pool2d(x * y, 3, 1) - mu_x * mu_y
    num = (2 * mu_x * mu_y + SSIM_C1) * (2 * sigma_xy + SSIM_C2)
    den = (mu_x**2 + mu_y**2 + SSIM_C1) * (sigma_x + sigma_y + SSIM_C2)
    return (num / den).clamp(0, 1)


def photometric_error(pred: torch.Tensor, target: torch.Tensor, alpha: float = ALPHA):
    """pe = α/2·(1 − SSIM) + (1 − α)·|I_r→t − I_t|₁, eq. 3.18, averaged over colour: [B,1,H,W]."""
    l1 = (pred - target).abs().mean(1, keepdim=True)
    dssim = (1 - ssim(pred, target)).mean(1, keepdim=True)
    return alpha / 2 * dssim + (1 - alpha) * l1


def min_reprojection(errors: list[torch.Tensor]) -> torch.Tensor:
    """L_p = min_r pe(I_t, I_r→t) per pixel, eq. 3.12: list of [B,1,H,W] → [B,1,H,W]."""
    return torch.cat(errors, dim=1).min(dim=1, keepdim=True).values


def automask(warped_min: torch.Tensor, identity_min: torch.Tensor) -> torch.Tensor:
    """μ = [min_r pe(I_t, I_r→t) < min_r pe(I_t, I_r)], eq. 3.10, as a float 0/1 mask."""
    return (warped_min < identity_min).to(warped_min.dtype)


def smoothness(disp: torch.Tensor, image: torch.Tensor) -> torch.Tensor:
    """Edge-aware smoothness L_s = |∂x d*| e^−|∂x I| + |∂y d*| e^−|∂y I|, d* = d / mean(d),
    eq. 3.19, averaged over pixels: scalar."""
    d = disp / disp.mean(dim=(2, 3), keepdim=True).clamp_min(1e-7)
    dx_d = (d[..., :, 1:] - d[..., :, :-1]).abs()
    dy_d = (d[..., 1:, :] - d[..., :-1, :]).abs()
    dx_i = (image[..., :, 1:] - image[..., :, :-1]).abs().mean(1, keepdim=True)
    dy_i = (image[..., 1:, :] - image[..., :-1, :]).abs().mean(1, keepdim=True)
    return (dx_d * torch.exp(-dx_i)).mean() + (dy_d * torch.exp(-dy_i)).mean()


def multiscale_total(
    photometric: list[torch.Tensor],
    smooth: list[torch.Tensor],
    weights: tuple[float, ...],
    smoothness_lambda: float = SMOOTHNESS_LAMBDA,
) -> torch.Tensor:
    """L = Σ_i w_i (μ L_p,i + λ L_s,i), eq. 3.20: each scale's *whole* loss is weighted.
    `photometric[i]` is that scale's already-masked mean μ·L_p; coarsest scale first."""
    if not len(photometric) == len(smooth) == len(weights):
        raise ValueError(f"{len(photometric)} scales but {len(weights)} weights")
    return sum(
        w * (lp + smoothness_lambda * ls)
        for w, lp, ls in zip(weights, photometric, smooth, strict=True)
    )
