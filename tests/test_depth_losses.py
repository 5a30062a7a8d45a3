"""The losses of thesis ch. 3 on hand-computed numbers."""

from __future__ import annotations

import math

import pytest
import torch

from depthsvc import layers, losses

K = torch.tensor([[[100.0, 0.0, 15.5], [0.0, 100.0, 11.5], [0.0, 0.0, 1.0]]])  # 32×24 image


def const(value: float, h: int = 6, w: int = 8) -> torch.Tensor:
    return torch.full((1, 3, h, w), value, dtype=torch.float64)  # exact variances


def test_ssim_of_identical_images_is_one():
    img = torch.rand(2, 3, 12, 16)
    assert torch.allclose(losses.ssim(img, img), torch.ones_like(img), atol=1e-5)


def test_ssim_of_two_constant_images_is_the_luminance_term():
    # σ = 0 for both, so eq. 3.17 reduces to (2ab + C1) / (a² + b² + C1)
    expect = (2 * 0.5 * 0.3 + 1e-4) / (0.25 + 0.09 + 1e-4)
    assert losses.ssim(const(0.5), const(0.3)).mean().item() == pytest.approx(expect, rel=1e-5)


def test_photometric_error_mixes_ssim_and_l1_with_alpha():
    ssim = (2 * 0.5 * 0.3 + 1e-4) / (0.25 + 0.09 + 1e-4)
    expect = 0.85 / 2 * (1 - ssim) + 0.15 * 0.2  # eq. 3.18
    pe = losses.photometric_error(const(0.5), const(0.3))
    assert pe.shape == (1, 1, 6, 8)
    assert pe.mean().item() == pytest.approx(expect, rel=1e-5)


def test_warp_with_identity_pose_reproduces_the_image():
    img = torch.rand(2, 3, 24, 32)
    depth = torch.rand(2, 1, 24, 32) * 10 + 1
    eye = torch.eye(4).repeat(2, 1, 1)
    out = layers.warp(img, depth, eye, K.repeat(2, 1, 1))
    assert torch.allclose(out, img, atol=1e-5)


def test_sideways_motion_shifts_by_f_t_over_z_pixels():
    # a plane at Z = 10 m, camera moved 0.1 m along x: u' = u + f·t/Z = u + 1 pixel
    img = torch.rand(1, 3, 24, 32)
    t = torch.eye(4)[None].clone()
    t[0, 0, 3] = 0.1
    out = layers.warp(img, torch.full((1, 1, 24, 32), 10.0), t, K)
    assert torch.allclose(out[..., :-1], img[..., 1:], atol=1e-5)
    t[0, 0, 3] = 0.05  # half a pixel: the bilinear sampler averages the two neighbours
    out = layers.warp(img, torch.full((1, 1, 24, 32), 10.0), t, K)
    assert torch.allclose(out[..., :-1], (img[..., :-1] + img[..., 1:]) / 2, atol=1e-5)


def test_smoothness_of_a_constant_map_is_zero():
    assert losses.smoothness(torch.full((1, 1, 6, 8), 0.3), torch.rand(1, 3, 6, 8)).item() == 0


def test_smoothness_is_mean_normalised_and_edge_aware():
    disp = torch.tensor([[[[1.0, 3.0], [1.0, 3.0]]]])  # d* = [0.5, 1.5]: |∂x d*| = 1, ∂y = 0
    flat = torch.zeros(1, 3, 2, 2)
    assert losses.smoothness(disp, flat).item() == pytest.approx(1.0)
    assert losses.smoothness(disp * 7, flat).item() == pytest.approx(1.0)  # scale-free
    edge = torch.tensor([[0.0, 0.5], [0.0, 0.5]]).expand(1, 3, 2, 2)  # |∂x I| = 0.5
    assert losses.smoothness(disp, edge).item() == pytest.approx(math.exp(-0.5), rel=1e-6)


def test_min_reprojection_and_automask():
    warped = [torch.tensor([0.1, 0.5]).view(1, 1, 1, 2), torch.tensor([0.3, 0.45]).view(1, 1, 1, 2)]
    identity = [torch.tensor([0.2, 0.4]).view(1, 1, 1, 2)]
    m = losses.min_reprojection(warped)
    assert m.flatten().tolist() == pytest.approx([0.1, 0.45])
    mask = losses.automask(m, losses.min_reprojection(identity))
    assert mask.flatten().tolist() == [1.0, 0.0]  # eq. 3.10: kept only where warping helps


def test_scale_weights_and_the_multiscale_sum():
    assert sum(losses.WEIGHTED_SCALES) == pytest.approx(1.875)
    assert sum(losses.EQUAL_SCALES) == pytest.approx(1.0)
    assert losses.WEIGHTED_SCALES == (0.125, 0.25, 0.5, 1.0)  # coarsest → finest
    lp = [torch.tensor(v) for v in (1.0, 2.0, 3.0, 4.0)]
    ls = [torch.tensor(1000.0)] * 4  # λ·L_s = 1 per scale: the weight covers it too
    total = losses.multiscale_total(lp, ls, losses.WEIGHTED_SCALES)
    assert total.item() == pytest.approx(0.125 * 2 + 0.25 * 3 + 0.5 * 4 + 1.0 * 5)
    with pytest.raises(ValueError, match="4 scales but 3 weights"):
        losses.multiscale_total(lp, ls, (1.0, 1.0, 1.0))


def test_scale_weights_for_four_and_five_scales():
    assert losses.scale_weights("weighted", 4) == losses.WEIGHTED_SCALES
    assert losses.scale_weights("equal", 4) == losses.EQUAL_SCALES
    assert losses.scale_weights("weighted", 5) == (0.0625, 0.125, 0.25, 0.5, 1.0)
    assert losses.scale_weights("equal", 5) == pytest.approx((0.2,) * 5)
    with pytest.raises(ValueError, match="'linear': choose one of weighted, equal"):
        losses.scale_weights("linear", 4)


def test_disp_to_depth_spans_the_range():
    d = layers.disp_to_depth(torch.tensor([0.0, 0.5, 1.0]), 0.2, 40.0)
    assert d.tolist() == pytest.approx([40.0, 1 / (0.5 * (5 - 0.025) + 0.025), 0.2], rel=1e-5)


def test_pose_takes_the_known_translation_magnitude():
    pose = torch.tensor([[0.0, 0.0, math.pi / 2, 3.0, 4.0, 0.0]])
    t = layers.pose_to_matrix(pose, torch.tensor([1.0]))
    assert t[0, :3, 3].tolist() == pytest.approx([0.6, 0.8, 0.0], abs=1e-6)
    assert (t[0, :3, :3] @ torch.tensor([1.0, 0.0, 0.0])).tolist() == pytest.approx(
        [0, 1, 0], abs=1e-6
    )
    assert layers.pose_to_matrix(pose)[0, :3, 3].tolist() == pytest.approx([3.0, 4.0, 0.0])


def test_scale_intrinsics_keeps_pixel_centres():
    k = torch.tensor([[[103.9, 0.0, 79.5], [0.0, 103.9, 59.5], [0.0, 0.0, 1.0]]])
    half = layers.scale_intrinsics(k, 0.5, 0.5)
    expect = [51.95, 0, 39.5, 0, 51.95, 29.5, 0, 0, 1]
    assert half[0].flatten().tolist() == pytest.approx(expect, rel=1e-6)


def test_the_frame_size_loss_scores_a_one_pixel_shift_exactly_where_half_size_blurs_it():
    from depthsvc.train import scale_loss

    # a plane at 10 m, camera 0.1 m along x: the target's pixel u is the reference's u + 1
    # at the frame's size (f = 100), half a pixel at half size (f = 50)
    target = torch.rand(1, 3, 24, 32)
    ref = torch.roll(target, 1, dims=-1)
    frames = torch.stack([ref, target, ref], dim=1)  # t−1, t, t+1
    t = torch.eye(4)[None].clone()
    t[0, 0, 3] = 0.1
    disp = torch.full((1, 1, 12, 16), (1 / 10 - 1 / 40) / (1 / 0.2 - 1 / 40))  # 10 m, half size
    at_scale, smooth_s, _ = scale_loss(disp, frames, K, [t, t], (0.2, 40.0))
    at_frame, smooth_f, _ = scale_loss(disp, frames, K, [t, t], (0.2, 40.0), at_frame=True)
    # only the last column misses: it leaves the reference (the SSIM windows blur it a little)
    assert at_frame.item() < 0.15 * at_scale.item()
    assert smooth_f.item() == smooth_s.item() == 0  # smoothness stays at the scale's size


def test_a_cropped_target_is_warped_from_whole_references_so_its_edge_is_scored_too():
    from depthsvc.train import scale_loss

    # the same plane and motion: the target's pixel u is the reference's u + 1. Without a
    # crop the last column leaves the reference; through a window 4 columns in, every
    # pixel, the window's last column too, finds its match in the whole reference
    target = torch.rand(1, 3, 24, 32)
    ref = torch.roll(target, 1, dims=-1)
    frames = torch.stack([ref, target, ref], dim=1)
    t = torch.eye(4)[None].clone()
    t[0, 0, 3] = 0.1
    ten_m = (1 / 10 - 1 / 40) / (1 / 0.2 - 1 / 40)
    whole, _, _ = scale_loss(torch.full((1, 1, 24, 32), ten_m), frames, K, [t, t], (0.2, 40.0))
    crop = (torch.tensor([4]), 24)
    window, _, mask = scale_loss(torch.full((1, 1, 24, 24), ten_m), frames, K, [t, t], (0.2, 40.0), crop=crop)  # fmt: skip
    assert whole.item() > 1e-3 and window.item() < 1e-5
    assert mask.item() == 1.0  # the un-warped window (the reference's own columns 4…27) is worse
    # a wrong depth through the same window is not explained
    wrong, _, _ = scale_loss(torch.full((1, 1, 24, 24), 2 * ten_m), frames, K, [t, t], (0.2, 40.0), crop=crop)  # fmt: skip
    assert wrong.item() > 100 * window.item()
