"""Batch-1 inference speed of the shipped depth model on one CPU thread (target ≥ 100 fps).

    .venv/bin/python bench/bench_depth.py [--checkpoint PATH] [--seconds 5]

Prints a table (batch 1 and 8, frames/s, ms/frame, on 1 thread) and writes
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
    ap.add_argument("--out", type=Path, default=Path("docs/bench_depth.json"))
    args = ap.parse_args()
    pred = DepthPredictor.load(args.checkpoint, torch_threads=1)
    params = sum(p.numel() for p in pred.net.parameters())
    rows = []
    for batch in (1, 8):
        row = frames_per_second(pred, batch, args.seconds)
        rows.append({"batch": batch, "threads": torch.get_num_threads(), **row})
    print(f"model {pred.version}  ({params / 1e6:.2f} M parameters, {args.checkpoint})")
    load = os.getloadavg()[0]
    print(f"load average {load:.1f} on {os.cpu_count()} CPUs")
    print("| batch | threads | frames/s (wall) | ms/frame (wall) | frames/s (CPU time) |")
    print("|---|---|---|---|---|")
    for r in rows:
        print(
            f"| {r['batch']} | {r['threads']} | {r['fps']:.0f} | {r['ms_per_frame']:.2f} | {r['fps_cpu_time']:.0f} |"
        )
    verdict = "meets" if rows[0]["fps"] >= 100 else "MISSES"
    print(f"batch-1 on one thread: {rows[0]['fps']:.0f} fps wall ({verdict} the ≥ 100 fps target), "
          f"{rows[0]['fps_cpu_time']:.0f} fps by CPU time")  # fmt: skip
    report = {"model": pred.version, "load_average": load, "parameters": params, "cpu": platform.processor() or platform.machine(),
              "torch": torch.__version__, "rows": rows, "target_fps_batch1": 100}  # fmt: skip
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(report, indent=1))


if __name__ == "__main__":
    main()
