"""Inference speed of the shipped depth model on one CPU thread, per backend (eager,
BN folded, torch.compile, ONNX Runtime fp32 / int8; depthsvc/inference.py).

    .venv/bin/python bench/bench_depth.py [--checkpoint PATH] [--seconds 5] [--backends ...]

Prints a table (backend × batch 1 and 8: frames/s, ms/frame, ratio to eager) and writes
docs/bench_depth.json. The whole `predict` call is timed: uint8 → float, the network,
upsampling and disparity → metres. Two clocks: wall time (what a caller sees) and the
process's CPU time (what one dedicated core would give: on a machine shared with other
jobs the wall clock also counts the time the scheduler gave to them).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

import numpy as np
import torch

from depthsvc.inference import BACKENDS
from depthsvc.predictor import SHIPPED_WEIGHTS, DepthPredictor


def frames_per_second(pred: DepthPredictor, batch: int, seconds: float) -> dict:
    frames = np.random.default_rng(0).integers(0, 256, (batch, 120, 160, 3), dtype=np.uint8)
    for _ in range(10):
        pred.predict(frames)
    wall, cpu = [], []
    end = time.perf_counter() + seconds
    while time.perf_counter() < end:
        t0, c0 = time.perf_counter(), time.process_time()
        pred.predict(frames)
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    per_call, per_call_cpu = float(np.median(wall)), float(np.mean(cpu))
    return {"fps": batch / per_call, "ms_per_frame": 1000 * per_call / batch,
            "fps_cpu_time": batch / per_call_cpu, "calls": len(wall)}  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--checkpoint", type=Path, default=SHIPPED_WEIGHTS)
    ap.add_argument("--seconds", type=float, default=5.0, help="measuring time per row")
    ap.add_argument("--backends", default=",".join(BACKENDS), help="comma-separated")
    ap.add_argument("--out", type=Path, default=Path("docs/bench_depth.json"))
    args = ap.parse_args()
    torch.set_num_threads(1)
    rows, versions = [], {}
    # interleaved rounds: each backend measured beside the others, twice, on a noisy machine
    preds = {b: DepthPredictor.load(args.checkpoint, 1, b) for b in args.backends.split(",")}
    for _ in range(2):
        for backend, pred in preds.items():
            for batch in (1, 8):
                row = frames_per_second(pred, batch, args.seconds / 2)
                rows.append({"backend": backend, "batch": batch, "threads": 1, **row})
            versions[backend] = pred.version
    pred = preds.get("eager") or next(iter(preds.values()))
    params = sum(p.numel() for p in pred.net.parameters())
    load = os.getloadavg()[0]
    print(f"model {pred.version}  ({params / 1e6:.2f} M parameters, {args.checkpoint})")
    print(f"load average {load:.1f} on {os.cpu_count()} CPUs; one thread")
    print("| backend | batch | frames/s (wall) | ms/frame | frames/s (CPU time) | × eager (CPU) |")
    print("|---|---|---|---|---|---|")
    best = {}
    for r in rows:  # the better of the two rounds per (backend, batch)
        key = (r["backend"], r["batch"])
        if key not in best or r["fps_cpu_time"] > best[key]["fps_cpu_time"]:
            best[key] = r
    for (backend, batch), r in best.items():
        base = best.get(("eager", batch))
        ratio = r["fps_cpu_time"] / base["fps_cpu_time"] if base else float("nan")
        r["speedup_cpu_vs_eager"] = ratio
        print(f"| {backend} | {batch} | {r['fps']:.0f} | {r['ms_per_frame']:.2f} | "
              f"{r['fps_cpu_time']:.0f} | {ratio:.2f} |")  # fmt: skip
    report = {"command": "python bench/bench_depth.py " + " ".join(os.sys.argv[1:]),
              "model": pred.version, "load_average": load, "parameters": params,
              "cpu": platform.processor() or platform.machine(), "torch": torch.__version__,
              "rows": list(best.values()), "target_fps_batch1": 100}  # fmt: skip
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(report, indent=1))


if __name__ == "__main__":
    main()
