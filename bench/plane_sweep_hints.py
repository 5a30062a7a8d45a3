"""Would depth hints help the near band? (issue 22 part 2, docs/DEPTH.md "The tenth round").

Depth Hints (Watson et al., ICCV 2019) pull a self-supervised depth net towards a
classical depth estimate wherever that estimate explains the pixel photometrically better
than the net's own depth. Here the classical estimate would be a plane sweep with the
flights' known poses: each target pixel warped from its references at `--planes` depths
spaced evenly in inverse depth over the model's range, the depth with the lowest
per-pixel minimum photometric error (eq. 3.12, 3.18) refined between planes by a
parabola, kept where the sweep has a clear minimum (below half its mean over the planes).

The measurement, on a split that keeps the true depth: (1) the sweep's own error by
distance band; (2) on the pixels where the hint would be used (its photometric error
below `margin` × the model's, and below the un-warped reference's), the hint's error and
the model's by the true depth. Hints help only if (2) shows them nearer the truth than
the model.

One thread. The sweep is CPU-heavy: its defaults (a quarter of the frame, 32 planes, the
references t±1, t±2) are what a training step could afford (about 3× the step time).

    .venv/bin/python bench/plane_sweep_hints.py --data data/depth-thin-close-dt025-tex960w \\
        --model depthsvc/weights/depth-thin-round9.safetensors --out docs/depth/plane_sweep_hints.json
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from common.depth_codec import DEPTH_MAX_M, DEPTH_MIN_M  # noqa: E402

BANDS_M = ((0.2, 1.0), (1.0, 2.0), (2.0, 4.0), (4.0, 8.0), (8.0, 40.0))
PEAK_RATIO = 0.5  # a clear minimum: below half the sweep's mean error over the planes
MARGINS = (1.0, 0.8, 0.6)


def resized(frames, k, size):
    """(target, references, K) of frames [B,F,3,H,W] (target at index 1) at `size`."""
    import torch.nn.functional as F

    from depthsvc import layers

    (b, n), (h, w) = frames.shape[:2], size
    small = F.interpolate(frames.flatten(0, 1), size=size, mode="area").view(b, n, 3, h, w)
    k_s = layers.scale_intrinsics(k, h / frames.shape[-2], w / frames.shape[-1])
    return small[:, 1], [small[:, i] for i in range(n) if i != 1], k_s


def min_error(target, refs, depth, poses, k):  # the loss's own, for one depth map
    """min_r pe(I_t, I_r→t) of one depth map [B,1,h,w] (eq. 3.12, 3.18): [B,1,h,w]."""
    from depthsvc import layers, losses

    warped = [layers.warp(r, depth, t, k) for r, t in zip(refs, poses, strict=True)]
    return losses.min_reprojection([losses.photometric_error(w, target) for w in warped])


def sweep_costs(target, refs, poses, k, planes):
    """Per-reference photometric errors [R,B,P,h,w] of constant-depth warps at `planes`
    depths evenly spaced in inverse depth, and those inverse depths [P]."""
    import torch

    from depthsvc import layers, losses

    b, _, h, w = target.shape
    inv = torch.linspace(1.0 / DEPTH_MAX_M, 1.0 / DEPTH_MIN_M, planes)

    def rep(x):  # [B,…] → [B·P,…]: every plane of a sample side by side
        return x.repeat_interleave(planes, dim=0)

    plane = (1.0 / inv).repeat(b).view(b * planes, 1, 1, 1).expand(b * planes, 1, h, w)
    costs = [
        losses.photometric_error(layers.warp(rep(r), plane, rep(t), rep(k)), rep(target))
        for r, t in zip(refs, poses, strict=True)
    ]
    return torch.stack(costs).view(len(refs), b, planes, h, w), inv


def best_plane(cost, inv):
    """(depth, clear minimum) [B,1,h,w] from errors [B,P,h,w] over the planes: the lowest,
    refined by the parabola through its neighbours."""
    import torch

    planes = cost.shape[1]
    best = cost.argmin(dim=1, keepdim=True)
    c0 = cost.gather(1, best)
    lower = cost.gather(1, (best - 1).clamp_min(0))
    upper = cost.gather(1, (best + 1).clamp_max(planes - 1))
    curve = lower - 2 * c0 + upper
    offset = torch.where(curve > 1e-9, (lower - upper) / (2 * curve), torch.zeros_like(c0))
    offset = torch.where((best > 0) & (best < planes - 1), offset.clamp(-0.5, 0.5), 0 * offset)
    depth = 1.0 / (inv[best] + offset * (inv[1] - inv[0]))
    return depth, c0 < PEAK_RATIO * cost.mean(dim=1, keepdim=True)


def plane_sweep(target, refs, poses, k, planes, agree):
    """(depth, usable) [B,1,h,w]: the per-pixel minimum over every reference (eq. 3.12) at
    each plane; usable where that minimum is clear and, with `agree` > 0, where the
    earlier references alone (t−1, t−2, …) and the later alone give depths within
    `agree` of each other (a match one side cannot confirm is dropped)."""
    costs, inv = sweep_costs(target, refs, poses, k, planes)
    depth, clear = best_plane(costs.min(dim=0).values, inv)
    if agree > 0:
        earlier, _ = best_plane(costs[0::2].min(dim=0).values, inv)
        later, _ = best_plane(costs[1::2].min(dim=0).values, inv)
        clear = clear & ((earlier - later).abs() < agree * depth)
    return depth, clear


def rel_stats(est, gt) -> dict:
    rel = (est - gt).abs() / gt
    return {"mean": float(rel.mean()), "median": float(rel.median()), "pixels": int(rel.numel())}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", type=Path, required=True, help="data set with a val split")
    ap.add_argument("--split", default="val")
    ap.add_argument("--model", type=Path, required=True, help="the depth model to compare with")
    ap.add_argument("--strides", default="1,2,4", help="the references, as in training")
    ap.add_argument("--sweep-references", type=int, default=4, help="first N references swept")
    ap.add_argument("--planes", type=int, default=32)
    ap.add_argument("--sweep-size", default="30,40", help="rows,columns of the sweep")
    ap.add_argument(
        "--agree",
        type=float,
        default=0.0,
        help="earlier and later references' depths within this fraction (0: not asked)",
    )
    ap.add_argument("--targets", type=int, default=64, help="target frames, evenly spread")
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args()

    import torch
    import torch.nn.functional as F

    torch.set_num_threads(1)
    from depthsvc import losses
    from depthsvc.data import TripletSampler, load_split
    from depthsvc.predictor import DepthPredictor

    scenes = load_split(args.data, args.split, need_depth=True)
    sampler = TripletSampler(scenes, 0, tuple(int(s) for s in args.strides.split(",")))
    idx = np.linspace(0, len(sampler) - 1, args.targets).astype(int)
    batch = sampler.batch(len(idx), idx)
    frames, k, poses = batch["frames"], batch["K"], list(batch["T_known"].unbind(1))
    gt = torch.from_numpy(np.stack([scenes[s].depth[t] for s, t in (sampler.items[i] for i in idx)]))  # fmt: skip
    gt = gt[:, None].clamp(DEPTH_MIN_M, DEPTH_MAX_M)
    sweep_size = tuple(int(v) for v in args.sweep_size.split(","))

    with torch.no_grad():
        target, refs, k_s = resized(frames, k, sweep_size)
        n = args.sweep_references
        hint, clear = plane_sweep(target, refs[:n], poses[:n], k_s, args.planes, args.agree)
        gt_sweep = 1.0 / F.interpolate(1.0 / gt, size=sweep_size, mode="area")
        sweep = {}
        for lo, hi in BANDS_M:
            band = (gt_sweep > lo) & (gt_sweep < hi)
            sweep[f"{lo:g}-{hi:g} m"] = {
                "all": rel_stats(hint[band], gt_sweep[band]),
                "clear": rel_stats(hint[band & clear], gt_sweep[band & clear]),
            }
        # the comparison a training step would make, at the finest decoder scale (half size)
        size = (frames.shape[-2] // 2, frames.shape[-1] // 2)
        rgb = (frames[:, 1].permute(0, 2, 3, 1) * 255).round().to(torch.uint8).numpy()
        net = torch.from_numpy(DepthPredictor.load(args.model).predict(rgb))[:, None]
        net = 1.0 / F.interpolate(1.0 / net, size=size, mode="area")
        gt_half = 1.0 / F.interpolate(1.0 / gt, size=size, mode="area")
        hint_half = 1.0 / F.interpolate(1.0 / hint, size=size, mode="bilinear", align_corners=False)
        clear_half = F.interpolate(clear.float(), size=size, mode="nearest") > 0
        target, refs, k_h = resized(frames, k, size)
        net_pe = min_error(target, refs, net, poses, k_h)
        hint_pe = min_error(target, refs, hint_half, poses, k_h)
        identity = losses.min_reprojection([losses.photometric_error(r, target) for r in refs])
        used = {}
        for margin in MARGINS:
            use = clear_half & (hint_pe < margin * net_pe) & (hint_pe < identity)
            rows = {}
            for lo, hi in BANDS_M:
                m = use & (gt_half > lo) & (gt_half < hi)
                if m.any():
                    rows[f"{lo:g}-{hi:g} m"] = {"hint": rel_stats(hint_half[m], gt_half[m]), "model": rel_stats(net[m], gt_half[m])}  # fmt: skip
            used[f"{margin:g}"] = {"fraction": float(use.float().mean()), "by_true_depth": rows}
    result = {"config": {k: str(v) for k, v in vars(args).items()}, "sweep": sweep, "used": used}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n")
    for margin, u in used.items():
        print(f"hint used where its error < {margin} × the model's: {u['fraction']:.1%} of pixels")
        for band, r in u["by_true_depth"].items():
            print(f"  {band:>8}: hint mean rel {r['hint']['mean']:.3f} (median {r['hint']['median']:.3f}) | model {r['model']['mean']:.3f} ({r['model']['median']:.3f}), {r['hint']['pixels']} px")  # fmt: skip


if __name__ == "__main__":
    main()
