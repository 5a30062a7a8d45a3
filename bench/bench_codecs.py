"""Images on the wire: bytes per env step before and after, each codec's CPU per frame,
and the depth model's Abs Rel on JPEG input against raw.

    .venv/bin/python bench/bench_codecs.py [--data data/depth] [--qualities 75,90,95]

The frames are the depth data set's test split (`oda depth dataset`: unseen layouts, an
unseen texture bank; RGB and the simulator's depth of consecutive flight steps). In one run:

1. **Bytes per env step**, each the length of the real `wire.encode` payload: the depth
   request (raw RGB → JPEG at each quality), the reply (float32 metres → float16 → the
   uint8 code), and the experience chunk per transition (8 records a chunk, raw → PNG),
   its frames the learned depth (`--depth svc`: what an actor stores from the service)
   and the simulator's (`--depth gt`). Before = raw request + float32 reply + raw chunk;
   after = JPEG request + uint8 reply + PNG chunk (the actors' defaults).
2. **CPU per frame** (thread CPU time, one OpenCV thread): JPEG encode (actor) and decode
   (service), PNG encode (actor) and decode (learner), next to the raw pack / unpack.
3. **Abs Rel** (depthsvc/evaluate.py, unscaled, eq. 3.21) of the shipped model on the whole
   test split, raw RGB vs each JPEG quality: the target is ≤ 0.005 worse than raw.

Writes docs/bench_codecs.json and prints a table.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np
import torch

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from common import image_codec, wire  # noqa: E402
from common.depth_codec import quantize  # noqa: E402
from depthsvc.data import load_split  # noqa: E402
from depthsvc.evaluate import evaluate_predictions, predict_scenes  # noqa: E402
from depthsvc.predictor import DepthPredictor  # noqa: E402

OUT = REPO / "docs" / "bench_codecs.json"
CHUNK = 8  # records per experience chunk (ActorConfig.chunk_steps)
ABS_REL_BUDGET = 0.005
TARGET_RATIO = 0.25


def request_bytes(rgb: np.ndarray, quality: int | None) -> int:
    codec = None if quality is None else image_codec.JPEG
    return len(wire.encode(wire.DepthRequest(rgb, codec=codec, quality=quality or 90)))


def reply_bytes(depth_m: np.ndarray, dtype: str) -> int:
    return len(wire.encode(wire.DepthReply.of(depth_m, dtype, "bench", 1.25, 3.5)))


def chunk(frames: np.ndarray, codec: str | None) -> wire.ExpChunk:
    n = len(frames)
    return wire.ExpChunk(
        actor="a0-bench", seq=12345, policy_version=678, frames=frames,
        vecs=np.zeros((n, 4), np.float32), first=np.zeros(n, bool),
        actions=np.full(n, 2, np.int64), rewards=np.full(n, -0.01, np.float32),
        terminated=np.zeros(n, bool), truncated=np.zeros(n, bool),
        incarnation=2**63 + 5, frame_codec=codec,
    )  # fmt: skip


def chunk_bytes_per_transition(codes: list[np.ndarray], codec: str | None) -> float:
    """Mean payload bytes per record over every whole chunk of consecutive frames."""
    total, records = 0, 0
    for scene in codes:
        for i in range(0, len(scene) - CHUNK + 1, CHUNK):
            total += len(wire.encode(chunk(scene[i : i + CHUNK], codec)))
            records += CHUNK
    return total / records


def cpu_us(fn, items: list, reps: int) -> float:
    """Thread CPU microseconds per call of `fn` on each item, over `reps` passes."""
    fn(items[0])  # warm (imports, tables)
    t0 = time.thread_time()
    for _ in range(reps):
        for x in items:
            fn(x)
    return (time.thread_time() - t0) / (reps * len(items)) * 1e6


def codec_cpu(rgbs: list[np.ndarray], codes: list[np.ndarray], quality: int, reps: int) -> dict:
    jpegs = [image_codec.encode(f, image_codec.JPEG, quality) for f in rgbs]
    pngs = [image_codec.encode(c, image_codec.PNG) for c in codes]
    rgb_shape, code_shape = rgbs[0].shape, codes[0].shape
    raw_rgb = [wire.pack_array(f) for f in rgbs]
    return {
        "jpeg_encode_us": cpu_us(lambda f: image_codec.encode(f, "jpeg", quality), rgbs, reps),
        "jpeg_decode_us": cpu_us(lambda b: image_codec.decode(b, "jpeg", rgb_shape), jpegs, reps),
        "png_encode_us": cpu_us(lambda c: image_codec.encode(c, "png"), codes, reps),
        "png_decode_us": cpu_us(lambda b: image_codec.decode(b, "png", code_shape), pngs, reps),
        "raw_pack_rgb_us": cpu_us(wire.pack_array, rgbs, reps),
        "raw_unpack_rgb_us": cpu_us(
            lambda m: wire.unpack_array(m, "frame", ("uint8",), shape=rgb_shape), raw_rgb, reps
        ),
        "quantize_us": cpu_us(quantize, [c.astype(np.float32) for c in codes[:50]], reps),
    }


def abs_rel(predictor, scenes, quality: int | None) -> float:
    if quality is not None:
        scenes = [
            dataclasses.replace(sc, rgb=np.stack([jpeg_round_trip(f, quality) for f in sc.rgb]))
            for sc in scenes
        ]
    preds = predict_scenes(predictor, scenes)
    rng = (predictor.meta.min_depth, predictor.meta.max_depth)
    return evaluate_predictions(preds, scenes, rng)["unscaled"]["abs_rel"]


def jpeg_round_trip(rgb: np.ndarray, quality: int) -> np.ndarray:
    return image_codec.decode(image_codec.encode(rgb, "jpeg", quality), "jpeg", rgb.shape)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=REPO / "data" / "depth", help="depth data set")
    ap.add_argument("--qualities", default="75,90,95", help="JPEG qualities to measure")
    ap.add_argument("--default-quality", type=int, default=image_codec.DEFAULT_JPEG_QUALITY)
    ap.add_argument("--reps", type=int, default=3, help="passes over the frames for CPU")
    ap.add_argument("--out", type=Path, default=OUT)
    args = ap.parse_args()
    torch.set_num_threads(1)
    load_at_start = os.getloadavg()[0]  # the machine is shared: say how busy it was
    qualities = sorted({int(q) for q in args.qualities.split(",")} | {args.default_quality})
    predictor = DepthPredictor.load(torch_threads=1)
    scenes = load_split(args.data, "test", need_depth=True)
    rgbs = [f for sc in scenes for f in sc.rgb]
    print(f"{len(rgbs)} test frames in {len(scenes)} scenes ({args.data})", flush=True)

    # 1. bytes: the learned depth of the raw frames is what the service would return
    learned = [predict_scenes(predictor, [sc])[0] for sc in scenes]  # float32 metres
    svc_codes = [quantize(d) for d in learned]
    gt_codes = [quantize(sc.depth) for sc in scenes]
    depth_m = [d for scene in learned for d in scene]
    req = {"raw": np.mean([request_bytes(f, None) for f in rgbs])}
    for q in qualities:
        req[f"jpeg{q}"] = np.mean([request_bytes(f, q) for f in rgbs])
    rep = {t: np.mean([reply_bytes(d, t) for d in depth_m]) for t in wire.DEPTH_REPLY_DTYPES}
    exp = {
        "svc_raw": chunk_bytes_per_transition(svc_codes, None),
        "svc_png": chunk_bytes_per_transition(svc_codes, "png"),
        "gt_raw": chunk_bytes_per_transition(gt_codes, None),
        "gt_png": chunk_bytes_per_transition(gt_codes, "png"),
    }
    q = args.default_quality
    before_svc = req["raw"] + rep["float32"] + exp["svc_raw"]
    after_svc = req[f"jpeg{q}"] + rep["uint8"] + exp["svc_png"]
    per_step = {
        "svc_before": before_svc,
        "svc_after": after_svc,
        "svc_ratio": after_svc / before_svc,
        "gt_before": exp["gt_raw"],
        "gt_after": exp["gt_png"],
        "gt_ratio": exp["gt_png"] / exp["gt_raw"],
    }
    print(json.dumps({"request": req, "reply": rep, "experience": exp, "per_step": per_step},
                     indent=1, default=float), flush=True)  # fmt: skip

    # 2. CPU per frame
    cpu = codec_cpu(rgbs, [c for s in svc_codes for c in s], q, args.reps)
    print(json.dumps(cpu, indent=1), flush=True)

    # 3. Abs Rel, raw vs JPEG
    quality_rows = {"raw": abs_rel(predictor, scenes, None)}
    for qq in qualities:
        quality_rows[f"jpeg{qq}"] = abs_rel(predictor, scenes, qq)
    worse = {k: v - quality_rows["raw"] for k, v in quality_rows.items() if k != "raw"}
    print(json.dumps({"abs_rel": quality_rows, "worse_than_raw": worse}, indent=1), flush=True)

    doc = {
        "command": "python bench/bench_codecs.py " + " ".join(sys.argv[1:]),
        "machine": f"{platform.machine()} {os.cpu_count()} vCPU (shared), torch threads 1, CPU",
        "load_avg_1m_at_start": load_at_start,
        "load_avg_1m_at_end": os.getloadavg()[0],
        "frames": {"test_frames": len(rgbs), "scenes": len(scenes), "chunk_records": CHUNK},
        "default_jpeg_quality": q,
        "bytes": {"request": req, "reply": rep, "experience_per_transition": exp},
        "bytes_per_env_step": per_step,
        "cpu_us_per_frame": cpu,
        "abs_rel_unscaled": quality_rows,
        "abs_rel_worse_than_raw": worse,
        "targets": {
            "bytes_ratio_at_most": TARGET_RATIO,
            "bytes_ratio_met": per_step["svc_ratio"] <= TARGET_RATIO,
            "abs_rel_budget": ABS_REL_BUDGET,
            "abs_rel_met_at_default": worse[f"jpeg{q}"] <= ABS_REL_BUDGET,
        },
        "predictor": {"version": predictor.version, "backend": predictor.backend},
    }
    args.out.write_text(json.dumps(doc, indent=2, default=float))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
