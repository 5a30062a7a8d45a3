"""Why near surfaces read too far (issue 22 part 2, docs/DEPTH.md "The fifth round").

Two measurements on a data set's test split (it keeps the true depth and the obstacle
widths):

1. **Does the loss see it?** Every target frame t with near obstacle pixels is warped from
   its references (t ± each stride, the flights' true relative poses, eq. 3.1) with the
   *true* depth, then with the true depth times f on one class of pixels (poles under 1 m,
   poles 1–2 m, wide obstacles under 1 m, poles 2–4 m). The mean per-pixel minimum
   photometric error (eq. 3.12, 3.18) of that class, against f, says whether the loss the
   depth net learns from has its minimum at the true depth, and how steep it is.
2. **Where does the model go wrong?** A model's thin-pole recall and its error on wide
   obstacles in fine distance bands. A level camera at altitude h with a vertical field of
   view v sees the floor only from h / tan(v/2) on (1.73 m for 1 m and 60°): nearer than
   that, a single frame shows no floor contact to place an obstacle by.

One thread.

    .venv/bin/python bench/near_range.py --data data/depth-thin-close-dt025 --strides 1,2,4 --every 3 \\
        --model depthsvc/weights/depth-thin-round3.safetensors --model depthsvc/weights/depth-thin-round5.safetensors \\
        --score-data data/depth-thin --out docs/depth/near_range.json
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from common.depth_codec import DEPTH_MAX_M, DEPTH_MIN_M  # noqa: E402
from depthsvc.evaluate import RECALL_TOLERANCE, THIN_WIDTH_M  # noqa: E402

FACTORS = (0.6, 0.8, 0.9, 1.0, 1.1, 1.25, 1.5, 2.0, 3.0)
FINE_BANDS_M = (0.5, 1.0, 1.25, 1.5, 1.75, 2.0, 2.5, 3.0, 4.0)
MIN_PIXELS = 20  # a class needs this many pixels in a frame to be scored there


def pixel_classes(depth: np.ndarray, width: np.ndarray) -> dict[str, np.ndarray]:
    pole, wide = (width > 0) & (width <= THIN_WIDTH_M), width > THIN_WIDTH_M
    return {
        "pole <1 m": pole & (depth < 1),
        "pole 1-2 m": pole & (depth >= 1) & (depth < 2),
        "pole 2-4 m": pole & (depth >= 2) & (depth < 4),
        "wide <1 m": wide & (depth < 1),
    }


def loss_basin(data: Path, strides: list[int], every: int) -> dict:
    import torch

    from depthsvc import layers, losses
    from depthsvc.data import load_split, relative_pose

    sums: dict[str, np.ndarray] = {}  # class → [factor…, identity] × (Σ error, pixels)
    for sc in load_split(data, "test", need_depth=True):
        if sc.width is None:
            raise SystemExit(f"{data}: its test split has no obstacle widths (render it again)")
        frames = torch.from_numpy(sc.rgb).permute(0, 3, 1, 2).float() / 255
        k = torch.from_numpy(sc.k)[None]
        for t in range(strides[-1], len(sc.rgb) - strides[-1], every):
            classes = {c: m for c, m in pixel_classes(sc.depth[t], sc.width[t]).items()
                       if m.sum() >= MIN_PIXELS}  # fmt: skip
            if not classes:
                continue
            refs = [r for s in strides for r in (t - s, t + s)]
            target = frames[t : t + 1]
            poses = [torch.from_numpy(relative_pose(sc.poses, t, r))[None] for r in refs]
            true = torch.from_numpy(np.clip(sc.depth[t], DEPTH_MIN_M, DEPTH_MAX_M))[None, None]
            identity = losses.min_reprojection(
                [losses.photometric_error(frames[r : r + 1], target) for r in refs]
            )
            for name, mask in classes.items():
                m = torch.from_numpy(mask)[None, None]
                row = sums.setdefault(name, np.zeros((len(FACTORS) + 1, 2)))
                for j, f in enumerate(FACTORS):
                    depth = torch.where(m, true * f, true)
                    warped = [
                        layers.warp(frames[r : r + 1], depth, p, k)
                        for r, p in zip(refs, poses, strict=True)
                    ]
                    err = losses.min_reprojection(
                        [losses.photometric_error(w, target) for w in warped]
                    )
                    row[j] += (float(err[m].sum()), int(m.sum()))
                row[-1] += (float(identity[m].sum()), int(m.sum()))
    return {
        name: {
            "pixels": int(row[0, 1]),
            "error_by_factor": {
                f"{f:g}": float(row[j, 0] / row[j, 1]) for j, f in enumerate(FACTORS)
            },
            "identity": float(row[-1, 0] / row[-1, 1]),
        }
        for name, row in sums.items()
    }


def fine_bands(model: Path, data: Path) -> list[dict]:
    from depthsvc.data import load_split
    from depthsvc.evaluate import predict_scenes
    from depthsvc.predictor import DepthPredictor

    scenes = [s for s in load_split(data, "test", need_depth=True) if s.width is not None]
    preds = predict_scenes(DepthPredictor.load(model), scenes)
    n = len(FINE_BANDS_M) - 1
    pole, wide = np.zeros((n, 2)), np.zeros((n, 3))  # (seen, all); (Σ|err|, Σgt, Σerr)
    for pred_scene, sc in zip(preds, scenes, strict=True):
        for p, g, w in zip(pred_scene, sc.depth, sc.width, strict=True):
            p, band = np.clip(p, DEPTH_MIN_M, DEPTH_MAX_M), np.digitize(g, FINE_BANDS_M) - 1
            for b in range(n):
                m = (w > 0) & (w <= THIN_WIDTH_M) & (band == b)
                pole[b] += ((np.abs(p[m] - g[m]) / g[m] < RECALL_TOLERANCE).sum(), m.sum())
                m = (w > THIN_WIDTH_M) & (band == b)
                wide[b] += (np.abs(p[m] - g[m]).sum(), g[m].sum(), (p[m] - g[m]).sum())
    return [
        {
            "band_m": [FINE_BANDS_M[b], FINE_BANDS_M[b + 1]],
            "pole_recall": float(pole[b, 0] / pole[b, 1]) if pole[b, 1] else None,
            "pole_pixels": int(pole[b, 1]),
            "wide_rel_err_pct": float(100 * wide[b, 0] / wide[b, 1]) if wide[b, 1] else None,
            "wide_signed_pct": float(100 * wide[b, 2] / wide[b, 1]) if wide[b, 1] else None,
        }
        for b in range(n)
    ]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=Path("data/depth-thin-close-dt025"),
                    help="data set whose test split's consecutive frames the loss is measured on")  # fmt: skip
    ap.add_argument("--strides", default="1,2,4", help="reference baselines in frames")
    ap.add_argument("--every", type=int, default=2, help="score every N-th target frame")
    ap.add_argument("--model", type=Path, action="append", default=[],
                    help="a depth model to score by fine distance band (repeatable)")  # fmt: skip
    ap.add_argument("--score-data", type=Path, default=Path("data/depth-thin"),
                    help="data set whose test split the models are scored on")  # fmt: skip
    ap.add_argument("--out", type=Path, help="results JSON")
    args = ap.parse_args()
    import torch

    from actors.sim.spec import CameraConfig

    torch.set_num_threads(1)
    cam = CameraConfig()
    floor_from = cam.altitude_m / math.tan(math.radians(cam.vfov_deg / 2))
    strides = [int(s) for s in args.strides.split(",")]
    result = {"data": str(args.data), "strides": strides, "floor_visible_from_m": floor_from,
              "loss": loss_basin(args.data, strides, args.every), "models": {}}  # fmt: skip
    print(f"photometric error against the true depth × f on each class ({args.data}, strides {args.strides}):")  # fmt: skip
    print(f"  {'class':12s} {'pixels':>7s} " + " ".join(f"{f:>6g}" for f in FACTORS) + "  identity")
    for name, r in result["loss"].items():
        errs = " ".join(f"{e:6.3f}" for e in r["error_by_factor"].values())
        print(f"  {name:12s} {r['pixels']:7d} {errs}  {r['identity']:.3f}")
    print(f"a level camera sees the floor from {floor_from:.2f} m on")
    for model in args.model:
        bands = result["models"][str(model)] = fine_bands(model, args.score_data)
        print(f"{model} on {args.score_data}'s test split:")
        for b in bands:
            lo, hi = b["band_m"]
            recall = "–" if b["pole_recall"] is None else f"{b['pole_recall']:.3f}"
            wide = "–" if b["wide_rel_err_pct"] is None else f"{b['wide_rel_err_pct']:.1f} % ({b['wide_signed_pct']:+.1f} %)"  # fmt: skip
            print(f"  {lo:.2f}–{hi:.2f} m: pole recall {recall} of {b['pole_pixels']} px; wide obstacles {wide}")  # fmt: skip
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(result, indent=1) + "\n")


if __name__ == "__main__":
    main()
