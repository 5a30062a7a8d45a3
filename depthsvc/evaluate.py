"""Depth evaluation: the metrics of eq. 3.21–3.25, table 3.3-style errors by distance, the
weighted-vs-equal ablation of tables 3.4/3.5, and sample images.

Pixels count where the ground truth lies inside the model's range (min < D* < max): the
sky reads as the renderer's far plane and has no depth to score. Predictions are clipped
to the same range. Metrics are computed per image and averaged over images (as
Monodepth2 does), both *unscaled* (the metric depth the service returns, scale from the
known ego-motion) and *median-scaled* (each prediction times median(D*)/median(D), the
usual protocol for monocular models that know depth only up to scale).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from depthsvc.data import Scene, load_split

METRICS = ("abs_rel", "sq_rel", "rmse", "rmse_log", "a1", "a2", "a3")
DISTANCE_BANDS_M = (0.2, 1.0, 2.0, 4.0, 8.0, 16.0, 40.0)
WIDTH_BANDS_M = (1e-6, 0.2, 0.45, 1.2, 4.0, 1e9)  # obstacle widths (0: floor and sky)
THIN_WIDTH_M = 0.4  # a pole: scene-thin's poles are 0.1–0.4 m across, its boxes ≥ 0.5 m
RECALL_TOLERANCE = 0.25  # a pole pixel is seen when within 25 % of its true depth


def depth_metrics(pred: np.ndarray, gt: np.ndarray) -> dict[str, float]:
    """Eq. 3.21–3.25 over matching 1-D arrays of valid pixels. RMSE log uses the natural
    logarithm (Monodepth2's code, whose numbers table 3.5 compares; eq. 3.24 writes lg)."""
    ratio = np.maximum(pred / gt, gt / pred)  # eq. 3.25
    diff = pred - gt
    return {
        "abs_rel": float(np.mean(np.abs(diff) / gt)),  # eq. 3.21
        "sq_rel": float(np.mean(diff**2 / gt)),  # eq. 3.22
        "rmse": float(np.sqrt(np.mean(diff**2))),  # eq. 3.23
        "rmse_log": float(np.sqrt(np.mean((np.log(pred) - np.log(gt)) ** 2))),  # eq. 3.24
        "a1": float(np.mean(ratio < 1.25)),
        "a2": float(np.mean(ratio < 1.25**2)),
        "a3": float(np.mean(ratio < 1.25**3)),
    }


def predict_scenes(predictor, scenes: list[Scene], batch: int = 16) -> list[np.ndarray]:
    """Each scene's predicted depth, float32 [N,H,W] metres."""
    out = []
    for sc in scenes:
        parts = [predictor.predict(sc.rgb[i : i + batch]) for i in range(0, len(sc.rgb), batch)]
        out.append(np.concatenate(parts))
    return out


def evaluate_predictions(
    preds: list[np.ndarray], scenes: list[Scene], depth_range: tuple[float, float]
) -> dict:
    """Unscaled and median-scaled metrics plus distance bands for a whole split."""
    lo, hi = depth_range
    per_image = {"unscaled": [], "median_scaled": []}
    band_sums = np.zeros((len(DISTANCE_BANDS_M) - 1, 4))  # gt, pred, |err|, count
    width_sums = np.zeros((len(WIDTH_BANDS_M) - 1, 2))  # Σ |err|/gt, pixels
    thin = np.zeros(2)  # pole pixels within RECALL_TOLERANCE, pole pixels
    # per distance band: pole pixels within tolerance, read too far, read too near, all
    thin_bands = np.zeros((len(DISTANCE_BANDS_M) - 1, 4))
    by_kind: dict[str, list[float]] = {}
    scales = []
    for pred_scene, sc in zip(preds, scenes, strict=True):
        for i, (pred, gt) in enumerate(zip(pred_scene, sc.depth, strict=True)):
            valid = (gt > lo) & (gt < hi)
            if valid.sum() < 10:
                continue
            p, g = np.clip(pred[valid], lo, hi), gt[valid]
            per_image["unscaled"].append(depth_metrics(p, g))
            by_kind.setdefault(sc.kind or "unknown", []).append(
                per_image["unscaled"][-1]["abs_rel"]
            )
            if sc.width is not None:
                width, rel = sc.width[i][valid], np.abs(p - g) / g
                wb = np.digitize(width, WIDTH_BANDS_M) - 1  # −1: no obstacle
                for b in range(len(width_sums)):
                    width_sums[b] += (rel[wb == b].sum(), (wb == b).sum())
                pole = (width > 0) & (width <= THIN_WIDTH_M)
                thin += ((rel[pole] < RECALL_TOLERANCE).sum(), pole.sum())
                signed = (p[pole] - g[pole]) / g[pole]
                pole_band = np.digitize(g[pole], DISTANCE_BANDS_M) - 1
                for b in range(len(thin_bands)):
                    sb = signed[pole_band == b]
                    thin_bands[b] += (
                        (np.abs(sb) < RECALL_TOLERANCE).sum(),
                        (sb >= RECALL_TOLERANCE).sum(),
                        (sb <= -RECALL_TOLERANCE).sum(),
                        sb.size,
                    )
            scale = float(np.median(g) / np.median(p))
            scales.append(scale)
            per_image["median_scaled"].append(depth_metrics(np.clip(p * scale, lo, hi), g))
            band = np.digitize(g, DISTANCE_BANDS_M) - 1
            for b in range(len(band_sums)):
                m = band == b
                band_sums[b] += (g[m].sum(), p[m].sum(), np.abs(p[m] - g[m]).sum(), m.sum())
    if not scales:
        raise ValueError("no test image has ground truth inside the model's depth range")
    result = {
        k: {m: float(np.mean([d[m] for d in v])) for m in METRICS} for k, v in per_image.items()
    }
    result["images"] = len(scales)
    result["median_scale"] = {"mean": float(np.mean(scales)), "std": float(np.std(scales))}
    result["bands"] = [
        {
            "band_m": [DISTANCE_BANDS_M[b], DISTANCE_BANDS_M[b + 1]],
            "actual_m": float(s[0] / s[3]),
            "estimated_m": float(s[1] / s[3]),
            "abs_err_m": float(s[2] / s[3]),
            "rel_err_pct": float(100 * s[2] / s[0]),
            "pixels": int(s[3]),
        }
        for b, s in enumerate(band_sums)
        if s[3] > 0
    ]
    result["abs_rel_by_scene"] = {k: float(np.mean(v)) for k, v in sorted(by_kind.items())}
    others = [a for k, v in by_kind.items() if k != "thin" for a in v]
    result["abs_rel_without_thin"] = float(np.mean(others)) if others else None
    result["by_width"] = [
        {
            "width_m": [round(WIDTH_BANDS_M[b], 2), WIDTH_BANDS_M[b + 1]],
            "abs_rel": float(s[0] / s[1]),
            "pixels": int(s[1]),
        }
        for b, s in enumerate(width_sums)
        if s[1] > 0
    ]
    result["thin_pole_recall"] = (
        {"recall": float(thin[0] / thin[1]), "pixels": int(thin[1])} if thin[1] else None
    )
    result["thin_pole_by_distance"] = [
        {
            "band_m": [DISTANCE_BANDS_M[b], DISTANCE_BANDS_M[b + 1]],
            "recall": float(s[0] / s[3]),
            "too_far": float(s[1] / s[3]),
            "too_near": float(s[2] / s[3]),
            "pixels": int(s[3]),
        }
        for b, s in enumerate(thin_bands)
        if s[3] > 0
    ]
    return result


def save_samples(
    path: Path, predictor, scenes: list[Scene], preds: list[np.ndarray], count: int = 4
) -> None:
    """A PNG of `count` test frames: RGB | prediction | ground truth (same colour scale)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    lo, hi = predictor.meta.min_depth, predictor.meta.max_depth
    picks = [
        (i % len(scenes), (i * 7 + 5) % len(scenes[i % len(scenes)].rgb)) for i in range(count)
    ]
    fig, axes = plt.subplots(count, 3, figsize=(9, 2.3 * count), squeeze=False)
    for row, (s, f) in enumerate(picks):
        gt = np.where(scenes[s].depth[f] < hi, scenes[s].depth[f], np.nan)
        panels = [scenes[s].rgb[f], preds[s][f], gt]
        for col, (img, title) in enumerate(
            zip(panels, ("RGB", "prediction", "ground truth"), strict=True)
        ):
            ax = axes[row][col]
            kw = {} if col == 0 else {"cmap": "magma_r", "vmin": lo, "vmax": 20.0}
            im = ax.imshow(img, **kw)
            ax.set_axis_off()
            ax.set_title(
                f"{title} ({scenes[s].name}, frame {f})" if row == 0 or col == 0 else title,
                fontsize=7,
            )
        fig.colorbar(im, ax=axes[row][2], fraction=0.04, label="m")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)


def evaluate_checkpoint(
    checkpoint: Path,
    data: Path,
    split: str = "test",
    samples: Path | None = None,
    backend: str = "eager",
) -> dict:
    from depthsvc.predictor import DepthPredictor

    predictor = DepthPredictor.load(checkpoint, torch_threads=None, backend=backend)
    scenes = load_split(data, split, need_depth=True)
    preds = predict_scenes(predictor, scenes)
    result = evaluate_predictions(
        preds, scenes, (predictor.meta.min_depth, predictor.meta.max_depth)
    )
    result["checkpoint"] = str(checkpoint)
    result["version"] = predictor.version
    result["backend"] = backend
    if samples is not None:
        save_samples(samples, predictor, scenes, preds)
    return result


def markdown_report(results: dict[str, dict]) -> str:
    """Tables 3.5 (metrics, both protocols) and 3.3 (by distance) for named results."""
    head = "| model | protocol | Abs Rel | Sq Rel | RMSE | RMSE log | δ<1.25 | δ<1.25² | δ<1.25³ |"
    lines = [head, "|" + "---|" * 9]
    for name, r in results.items():
        for proto in ("unscaled", "median_scaled"):
            vals = " | ".join(f"{r[proto][m]:.3f}" for m in METRICS)
            lines.append(f"| {name} | {proto.replace('_', '-')} | {vals} |")
    for name, r in results.items():
        lines += ["", f"Errors by distance, {name} (unscaled, table 3.3 style):", ""]
        lines += [
            "| GT band (m) | actual (m) | estimated (m) | abs err (m) | rel err (%) | pixels |"
        ]
        lines += ["|---|---|---|---|---|---|"]
        for b in r["bands"]:
            lo, hi = b["band_m"]
            lines.append(
                f"| {lo:g}–{hi:g} | {b['actual_m']:.2f} | {b['estimated_m']:.2f} | "
                f"{b['abs_err_m']:.2f} | {b['rel_err_pct']:.1f} | {b['pixels']} |"
            )
        lines += _thin_lines(name, r)
    return "\n".join(lines) + "\n"


def _thin_lines(name: str, r: dict) -> list[str]:
    """Abs Rel by scene type and by obstacle width, and the thin-pole recall (issue 22)."""
    if not r.get("by_width"):
        return []
    kinds = ", ".join(f"{k} {v:.3f}" for k, v in r["abs_rel_by_scene"].items())
    lines = ["", f"Abs Rel by scene type, {name} (unscaled): {kinds}", ""]
    lines += ["| obstacle width (m) | Abs Rel | pixels |", "|---|---|---|"]
    for b in r["by_width"]:
        lo, hi = b["width_m"]
        span = f"≥ {lo:g}" if hi > 100 else f"{lo:g}–{hi:g}"
        lines.append(f"| {span} | {b['abs_rel']:.3f} | {b['pixels']} |")
    if r.get("thin_pole_recall"):
        t = r["thin_pole_recall"]
        lines += ["", f"Thin-pole recall (≤ {THIN_WIDTH_M:g} m across, within "
                  f"{RECALL_TOLERANCE:.0%} of the true depth): **{t['recall']:.3f}** of {t['pixels']} pixels"]  # fmt: skip
    if r.get("thin_pole_by_distance"):
        lines += ["", "| pole's true depth (m) | recall | read too far | read too near | pixels |"]
        lines += ["|---|---|---|---|---|"]
        for b in r["thin_pole_by_distance"]:
            lo, hi = b["band_m"]
            lines.append(f"| {lo:g}–{hi:g} | {b['recall']:.3f} | {b['too_far']:.3f} | "
                         f"{b['too_near']:.3f} | {b['pixels']} |")  # fmt: skip
    return lines


def write_report(results: dict[str, dict], out: Path) -> tuple[Path, Path]:
    out.mkdir(parents=True, exist_ok=True)
    json_path, md_path = out / "depth_eval.json", out / "depth_eval.md"
    json_path.write_text(json.dumps(results, indent=1))
    md_path.write_text(markdown_report(results))
    return json_path, md_path


TURNING_DEG = 1.0  # a pair whose camera turned at least this much between its frames


def rotation_angle_deg(r: np.ndarray) -> np.ndarray:
    """The angle of rotation matrices [N,3,3], degrees: arccos((tr R − 1)/2)."""
    cos = (np.trace(r, axis1=1, axis2=2) - 1.0) / 2.0
    return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))


def direction_angle_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The angle between vectors a [N,3] and b [N,3], degrees."""
    cos = (a * b).sum(1) / (np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1) + 1e-12)
    return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))


def yaw_deg(r: np.ndarray) -> np.ndarray:
    """The turn about the camera's vertical axis (y) of rotations [N,3,3], degrees:
    arcsin R[0,2] (exact for a pure yaw, as level flight has)."""
    return np.degrees(np.arcsin(np.clip(r[:, 0, 2], -1.0, 1.0)))


def pose_errors(predicted: np.ndarray, true: np.ndarray) -> dict[str, float | None]:
    """Errors of relative poses [N,4,4] against the true ones: the rotation error (the
    angle of R_predᵀ·R_true) and the translation direction error, degrees, mean and median;
    and the Pearson correlation of the predicted yaw with the true (None where either is
    constant, as the straight-flight prior's is): 1 for a net that reads every turn's
    size and side, about 0 for one whose turns are unrelated to the flight's."""
    rot = rotation_angle_deg(np.transpose(predicted[:, :3, :3], (0, 2, 1)) @ true[:, :3, :3])
    direction = direction_angle_deg(predicted[:, :3, 3], true[:, :3, 3])
    yaw_pred, yaw_true = yaw_deg(predicted[:, :3, :3]), yaw_deg(true[:, :3, :3])
    constant = len(true) < 2 or yaw_pred.std() < 1e-9 or yaw_true.std() < 1e-9
    return {
        "yaw_correlation": None if constant else float(np.corrcoef(yaw_pred, yaw_true)[0, 1]),
        "pairs": len(true),
        "true_rotation_deg_mean": float(rotation_angle_deg(true[:, :3, :3]).mean()),
        "rotation_err_deg_mean": float(rot.mean()),
        "rotation_err_deg_median": float(np.median(rot)),
        "translation_dir_err_deg_mean": float(direction.mean()),
        "translation_dir_err_deg_median": float(np.median(direction)),
    }


def evaluate_pose(
    pose_path: Path, data: Path, split: str = "test", batch: int = 16, gap: int = 1
) -> dict:
    """The pose network's T_t→t−gap on every pair `gap` frames apart (1: consecutive) of a
    split's flights, against the flights' own relative poses; beside it the straight-flight
    prior (no rotation, straight ahead), which is what a pose net that learnt nothing would
    score."""
    import torch

    from depthsvc import checkpoint
    from depthsvc.data import relative_pose
    from depthsvc.layers import pose_to_matrix

    if gap < 1:
        raise ValueError(f"gap {gap}: the pairs' distance in frames must be ≥ 1")
    net, header = checkpoint.load_pose(pose_path)
    predicted, true = [], []
    for sc in load_split(data, split):
        frames = torch.from_numpy(sc.rgb).permute(0, 3, 1, 2).float() / 255.0
        rel = [relative_pose(sc.poses, t, t - gap) for t in range(gap, len(sc.rgb))]
        if not rel:
            continue
        rel = np.stack(rel)
        norms = torch.from_numpy(np.linalg.norm(rel[:, :3, 3], axis=1))
        with torch.no_grad():
            for i in range(0, len(rel), batch):
                j = min(i + batch, len(rel))  # pairs i … j−1: frames i+gap … against i …
                six = net(frames[i + gap : j + gap], frames[i:j])
                predicted.append(pose_to_matrix(six, norms[i:j]).numpy())
        true.append(rel)
    if not true:
        raise ValueError(f"{data}: no {split} flight has the {gap + 1} frames a pair {gap} apart needs")  # fmt: skip
    pred, gt = np.concatenate(predicted), np.concatenate(true)
    straight = np.repeat(np.eye(4, dtype=np.float32)[None], len(gt), 0)
    straight[:, 2, 3] = 1.0
    # the turning pairs alone: a net that never turns is right on every straight pair
    turning = rotation_angle_deg(gt[:, :3, :3]) >= TURNING_DEG
    return {
        "pose": str(pose_path),
        "trained_with": header.get("trained_with"),
        "gap_frames": gap,
        "pairs": len(gt),
        "turning_pairs": int(turning.sum()),
        "true_rotation_deg_mean": float(rotation_angle_deg(gt[:, :3, :3]).mean()),
        "net": pose_errors(pred, gt),
        "straight_flight_prior": pose_errors(straight, gt),
        "net_turning": pose_errors(pred[turning], gt[turning]) if turning.any() else None,
    }


def pose_markdown(results: dict[str, dict]) -> str:
    lines = [
        "| pose | pairs | true rotation (° mean) | rotation error (° mean / median) "
        "| translation direction error (° mean / median) | yaw correlation |",
        "|---|---|---|---|---|---|",
    ]
    for name, r in results.items():
        for who in ("net", "net_turning", "straight_flight_prior"):
            e = r.get(who)
            if e is None:
                continue
            label = {"net": name, "net_turning": f"{name}: turning pairs only",
                     "straight_flight_prior": f"{name}: straight-flight prior"}[who]  # fmt: skip
            corr = e.get("yaw_correlation")
            lines.append(
                f"| {label} | {e['pairs']} | {e['true_rotation_deg_mean']:.1f} | "
                f"{e['rotation_err_deg_mean']:.2f} / {e['rotation_err_deg_median']:.2f} | "
                f"{e['translation_dir_err_deg_mean']:.2f} / "
                f"{e['translation_dir_err_deg_median']:.2f} | "
                f"{'–' if corr is None else f'{corr:.2f}'} |"
            )
    return "\n".join(lines) + "\n"
