"""The self-supervised training signal of thesis ch. 3 as pure functions.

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


def disp_to_depth(disp: torch.Tensor, min_depth: float, max_depth: float) -> torch.Tensor:
    """Sigmoid disparity σ → depth, D = 1 / [(a − b)σ + b] written with a = 1/D_min
    (σ = 1 → nearest) and b = 1/D_max (σ = 0 → farthest), eq. 3.26 after Monodepth2."""
    a, b = 1.0 / min_depth, 1.0 / max_depth
    return 1.0 / ((a - b) * disp + b)


def axis_angle_to_matrix(axis_angle: torch.Tensor) -> torch.Tensor:
    """Rodrigues' formula: [B,3] rotation vectors → [B,3,3] rotation matrices."""
    angle = axis_angle.norm(dim=1, keepdim=True).clamp_min(1e-8)  # [B,1]
    axis = axis_angle / angle
    x, y, z = axis.unbind(1)
    zero = torch.zeros_like(x)
    k = torch.stack([zero, -z, y, z, zero, -x, -y, x, zero], 1).view(-1, 3, 3)  # [B,3,3]
    s, c = torch.sin(angle)[..., None], torch.cos(angle)[..., None]
    eye = torch.eye(3, dtype=axis_angle.dtype, device=axis_angle.device).expand_as(k)
    return eye + s * k + (1 - c) * (k @ k)


def pose_to_matrix(pose6: torch.Tensor, known_norm: torch.Tensor | None = None) -> torch.Tensor:
    """[B,6] (axis-angle, translation) → [B,4,4] T_t→r. With `known_norm` [B] the translation
    keeps the network's direction but takes the known ego-motion magnitude |t| (the UAV's
    v·Δt), which is what gives the depth its metric scale."""
    rot = axis_angle_to_matrix(pose6[:, :3])
    t = pose6[:, 3:]
    if known_norm is not None:
        t = t / t.norm(dim=1, keepdim=True).clamp_min(1e-6) * known_norm[:, None]
    out = torch.eye(4, dtype=pose6.dtype, device=pose6.device).repeat(len(pose6), 1, 1)
    out[:, :3, :3] = rot
    out[:, :3, 3] = t
    return out


def pixel_grid(h: int, w: int, like: torch.Tensor) -> torch.Tensor:
    """Homogeneous pixel centres [3, H·W]: (u, v, 1) with u ∈ 0..W-1 (pixel i's centre at i)."""
    v, u = torch.meshgrid(
        torch.arange(h, dtype=like.dtype, device=like.device),
        torch.arange(w, dtype=like.dtype, device=like.device),
        indexing="ij",
    )
    return torch.stack([u, v, torch.ones_like(u)]).view(3, -1)


def backproject(depth: torch.Tensor, k_inv: torch.Tensor) -> torch.Tensor:
    """D·K⁻¹·p of eq. 3.1: depth [B,1,H,W], K⁻¹ [B,3,3] → camera points [B,3,H·W]."""
    b, _, h, w = depth.shape
    rays = k_inv @ pixel_grid(h, w, depth)  # [B,3,HW]
    return rays * depth.view(b, 1, -1)


def project(points: torch.Tensor, k: torch.Tensor, t_tr: torch.Tensor, h: int, w: int):
    """K·T·P of eq. 3.1: target-frame points [B,3,N] → reference pixel coordinates
    normalised for `grid_sample(align_corners=True)`: [B,H,W,2] in [-1, 1]."""
    p = t_tr[:, :3, :3] @ points + t_tr[:, :3, 3:]  # [B,3,N]
    uvz = k @ p
    z = uvz[:, 2:].clamp_min(1e-3)
    u = uvz[:, 0] / z[:, 0]
    v = uvz[:, 1] / z[:, 0]
    # align_corners=True: -1 and +1 are the centres of the first and last pixel
    grid = torch.stack([2 * u / (w - 1) - 1, 2 * v / (h - 1) - 1], dim=-1)
    # far-off (or behind-camera) points sample the border either way; clamping keeps the
    # sampler's index arithmetic finite (huge or NaN coordinates corrupt it on CPU)
    grid = torch.nan_to_num(grid, nan=2.0).clamp(-2.0, 2.0)
    return grid.view(-1, h, w, 2)


def warp(
    reference: torch.Tensor, depth: torch.Tensor, t_tr: torch.Tensor, k: torch.Tensor
) -> torch.Tensor:
    """I_r→t = I_r⟨proj(D_t, T_t→r, K)⟩, eq. 3.11, with the bilinear sampler of eq. 3.3–3.7.
    Pixels that project outside I_r take the border colour (padding_mode="border")."""
    _, _, h, w = depth.shape
    grid = project(backproject(depth, torch.linalg.inv(k)), k, t_tr, h, w)
    return F.grid_sample(
        reference.contiguous(), grid, mode="bilinear", padding_mode="border", align_corners=True
    )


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


def scale_intrinsics(k: torch.Tensor, sy: float, sx: float) -> torch.Tensor:
    """K for an image resized by (sy, sx) under the pixel-centre convention u' = (u+½)s − ½."""
    out = k.clone()
    out[:, 0, 0] *= sx
    out[:, 1, 1] *= sy
    out[:, 0, 2] = (k[:, 0, 2] + 0.5) * sx - 0.5
    out[:, 1, 2] = (k[:, 1, 2] + 0.5) * sy - 0.5
    return out
