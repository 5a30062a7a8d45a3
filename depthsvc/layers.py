"""The pure geometry of thesis ch. 3: disparity → depth, pose matrices, projection, warping.

Shared by training (the losses compare a frame with its neighbours warped into it) and
inference (the predictor turns disparity into metres), so neither reaches into the other.
Depths [B,1,H,W]; poses 4×4 camera-to-camera transforms [B,4,4] in the OpenCV camera
convention (x right, y down, z forward); K [B,3,3] with pixel centres at integer coordinates.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F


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


def rigid(rot: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
    """[B,4,4] rigid transforms [R t; 0 1] from rotations [B,3,3] and translations [B,3,1]."""
    bottom = torch.tensor([0.0, 0.0, 0.0, 1.0], dtype=rot.dtype, device=rot.device)
    return torch.cat([torch.cat([rot, t], dim=2), bottom.expand(len(rot), 1, 4)], dim=1)


def pose_to_matrix(pose6: torch.Tensor, known_norm: torch.Tensor | None = None) -> torch.Tensor:
    """[B,6] (axis-angle, translation) → [B,4,4] T_t→r. With `known_norm` [B] the translation
    keeps the network's direction but takes the known ego-motion magnitude |t| (the UAV's
    v·Δt), which is what gives the depth its metric scale."""
    t = pose6[:, 3:, None]
    if known_norm is not None:
        t = with_length(t, known_norm)
    return rigid(axis_angle_to_matrix(pose6[:, :3]), t)


def with_length(t: torch.Tensor, norm: torch.Tensor) -> torch.Tensor:
    """Vectors t [B,3,…] along their own direction with length norm [B]."""
    shape = (-1,) + (1,) * (t.dim() - 1)
    return t / t.norm(dim=1, keepdim=True).clamp_min(1e-6) * norm.view(shape)


def with_translation_norm(pose: torch.Tensor, norm: torch.Tensor) -> torch.Tensor:
    """[B,4,4] rigid transforms with the translation rescaled to |t| = norm [B]."""
    return rigid(pose[:, :3, :3], with_length(pose[:, :3, 3:], norm))


def invert_pose(t: torch.Tensor) -> torch.Tensor:
    """The inverse of rigid transforms [B,4,4]: [R t]⁻¹ = [Rᵀ −Rᵀt] (|t| is kept)."""
    rot_t = t[:, :3, :3].transpose(1, 2)
    return rigid(rot_t, -rot_t @ t[:, :3, 3:])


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
    """K·T·P of eq. 3.1: target-frame points [B,3,N] → pixel coordinates in an h×w
    reference, normalised for `grid_sample(align_corners=True)`: [B,N,2] in [-1, 1]."""
    p = t_tr[:, :3, :3] @ points + t_tr[:, :3, 3:]  # [B,3,N]
    uvz = k @ p
    z = uvz[:, 2:].clamp_min(1e-3)
    u = uvz[:, 0] / z[:, 0]
    v = uvz[:, 1] / z[:, 0]
    # align_corners=True: -1 and +1 are the centres of the first and last pixel
    grid = torch.stack([2 * u / (w - 1) - 1, 2 * v / (h - 1) - 1], dim=-1)
    # far-off (or behind-camera) points sample the border either way; clamping keeps the
    # sampler's index arithmetic finite (huge or NaN coordinates corrupt it on CPU)
    return torch.nan_to_num(grid, nan=2.0).clamp(-2.0, 2.0)


def warp(
    reference: torch.Tensor,
    depth: torch.Tensor,
    t_tr: torch.Tensor,
    k: torch.Tensor,
    k_ref: torch.Tensor | None = None,
) -> torch.Tensor:
    """I_r→t = I_r⟨proj(D_t, T_t→r, K)⟩, eq. 3.11, with the bilinear sampler of eq. 3.3–3.7.
    The reference may be a wider view than the target (a crop of it): `k_ref` is then
    its own intrinsics (default: `k`, the same camera and size). Pixels that project
    outside I_r take the border colour (padding_mode="border")."""
    (_, _, h, w), (h_ref, w_ref) = depth.shape, reference.shape[-2:]
    points = backproject(depth, torch.linalg.inv(k))
    grid = project(points, k if k_ref is None else k_ref, t_tr, h_ref, w_ref).view(-1, h, w, 2)
    return F.grid_sample(
        reference.contiguous(), grid, mode="bilinear", padding_mode="border", align_corners=True
    )


def scale_intrinsics(k: torch.Tensor, sy: float, sx: float) -> torch.Tensor:
    """K for an image resized by (sy, sx) under the pixel-centre convention u' = (u+½)s − ½."""
    out = k.clone()
    out[:, 0, 0] *= sx
    out[:, 1, 1] *= sy
    out[:, 0, 2] = (k[:, 0, 2] + 0.5) * sx - 0.5
    out[:, 1, 2] = (k[:, 1, 2] + 0.5) * sy - 0.5
    return out
