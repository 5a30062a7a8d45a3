"""Which frames make the 0.2–1 m error? (issue 22 part 2, docs/DEPTH.md "The tenth round").

`oda depth eval` reports the near band as Σ|D − D*| / ΣD* over every pixel whose true
depth is 0.2–1 m. This splits that sum by frame: each frame's pixels, its share of the
band's error, its signed error (+: read too far), the columns its near pixels span and
whether they touch the frame's left or right edge (an obstacle entering the view, seen
as a strip a few pixels wide). One thread.

    .venv/bin/python bench/near_band_frames.py --data data/depth-thin --split test \\
        --model depthsvc/weights/depth-thin-round9.safetensors --out docs/depth/near_band_frames.json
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

BAND_M = (0.2, 1.0)
STRIP_COLUMNS = 24  # near pixels this few columns wide, at an edge, are an entering obstacle


def frame_rows(pred_scenes, scenes) -> list[dict]:
    rows = []
    for pred_scene, sc in zip(pred_scenes, scenes, strict=True):
        for i, (pred, gt) in enumerate(zip(pred_scene, sc.depth, strict=True)):
            near = (gt > BAND_M[0]) & (gt < BAND_M[1])
            if not near.any():
                continue
            p, g = np.clip(pred[near], DEPTH_MIN_M, DEPTH_MAX_M), gt[near]
            cols = np.flatnonzero(near.any(axis=0))
            rows.append({
                "scene": Path(sc.name).name, "kind": sc.kind, "frame": i, "pixels": int(near.sum()),
                "abs_err_sum": float(np.abs(p - g).sum()), "gt_sum": float(g.sum()),
                "signed_rel": float((p - g).sum() / g.sum()),
                "columns": [int(cols[0]), int(cols[-1])],
                "edge": bool(cols[0] == 0 or cols[-1] == gt.shape[1] - 1),
            })  # fmt: skip
    return rows


def summary(rows: list[dict]) -> dict:
    err, gt = sum(r["abs_err_sum"] for r in rows), sum(r["gt_sum"] for r in rows)
    for r in rows:
        r["share"] = r["abs_err_sum"] / err
    rows.sort(key=lambda r: -r["share"])
    strips = [r for r in rows if r["edge"] and r["columns"][1] - r["columns"][0] < STRIP_COLUMNS]
    return {
        "rel_err_pct": 100 * err / gt,
        "frames": len(rows),
        "pixels": sum(r["pixels"] for r in rows),
        "top10_share": sum(r["share"] for r in rows[:10]),
        "edge_strips": {
            "frames": len(strips),
            "pixels": sum(r["pixels"] for r in strips),
            "share": sum(r["share"] for r in strips),
        },
        "without_edge_strips_pct": 100
        * (err - sum(r["abs_err_sum"] for r in strips))
        / (gt - sum(r["gt_sum"] for r in strips)),
        "worst": rows[:15],
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", type=Path, required=True, help="a data set with ground truth")
    ap.add_argument("--split", default="test")
    ap.add_argument("--model", type=Path, action="append", required=True, help="repeatable")
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args()

    import torch

    torch.set_num_threads(1)
    from depthsvc.data import load_split
    from depthsvc.evaluate import predict_scenes
    from depthsvc.predictor import DepthPredictor

    scenes = load_split(args.data, args.split, need_depth=True)
    result = {"data": str(args.data), "split": args.split, "models": {}}
    for path in args.model:
        preds = predict_scenes(DepthPredictor.load(path), scenes)
        s = result["models"][str(path)] = summary(frame_rows(preds, scenes))
        e = s["edge_strips"]
        print(f"{path}: {s['rel_err_pct']:.2f} % over {s['frames']} frames; the worst 10 make "
              f"{s['top10_share']:.0%}; {e['frames']} edge strips ({e['pixels']} px) make "
              f"{e['share']:.0%}; without them {s['without_edge_strips_pct']:.2f} %")  # fmt: skip
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()
