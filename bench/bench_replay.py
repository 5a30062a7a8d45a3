"""Replay buffer: bytes per stored transition and the time to sample a batch of 64 stacks.

Fills a 60,000-transition buffer at 160×120 (uint8 inverse depth) from 8 interleaved
actors in 8-record chunks, then times `sample(64)` (4-frame stacks of s and s' rebuilt
from single frames) and compares the storage with stacking s and s' per transition.
Targets (issue 3): ≤ 21 KB per transition, sampling 64 stacks ≤ 2 ms.

    .venv/bin/python bench/bench_replay.py            # writes docs/bench_replay.json
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from common.wire import ExpChunk  # noqa: E402
from learner.replay import ARRAY_NAMES, ReplayBuffer  # noqa: E402


def fill(buf: ReplayBuffer, actors: int, chunk: int, rng) -> float:
    """Insert until full (and once round the ring); returns transitions/s."""
    frames = rng.integers(0, 256, (chunk, *buf.frame_shape), dtype=np.uint8)
    vecs = rng.normal(size=(chunk, buf.vec_dim)).astype(np.float32)
    z = np.zeros(chunk, bool)
    n_chunks = (buf.capacity + buf.capacity // 4) // chunk
    t0 = time.perf_counter()
    for i in range(n_chunks):
        seq = i // actors
        first = z.copy()
        first[0] = seq % 10 == 0  # 80-record episodes
        acts = rng.integers(0, 5, chunk)
        buf.add_chunk(
            ExpChunk(f"a{i % actors}", seq, 0, frames, vecs, first, acts, vecs[:, 0], z, z)
        )
    return buf.transitions_added / (time.perf_counter() - t0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--capacity", type=int, default=60_000)
    ap.add_argument("--draws", type=int, default=2000)
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "bench_replay.json")
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    buf = ReplayBuffer(capacity=args.capacity)
    t0 = time.perf_counter()
    buf.prefault()  # as the learner does at start (page faults: docs/LEARNER.md)
    prefault_s = time.perf_counter() - t0
    insert_rate = fill(buf, actors=8, chunk=8, rng=rng)
    for _ in range(50):  # warm caches
        buf.sample(64)
    times, cpu = [], []
    for _ in range(args.draws):
        t0, c0 = time.perf_counter(), time.thread_time()
        buf.sample(64)
        times.append(time.perf_counter() - t0)
        cpu.append(time.thread_time() - c0)
    ms, cpu_ms = np.array(times) * 1e3, np.array(cpu) * 1e3
    total_bytes = sum(getattr(buf, n).nbytes for n in ARRAY_NAMES)
    frame = int(np.prod(buf.frame_shape))
    result = {
        "capacity": buf.capacity,
        "frame_shape": list(buf.frame_shape),
        "bytes_per_transition": buf.bytes_per_record(),
        "buffer_bytes_total": total_bytes,
        "buffer_gib": total_bytes / 2**30,
        "stacked_uint8_bytes_per_transition": 2 * buf.stack * frame,
        "stacked_float32_bytes_per_transition": 2 * buf.stack * frame * 4,
        "stacked_float32_gib_at_capacity": 2 * buf.stack * frame * 4 * buf.capacity / 2**30,
        "sample64_ms_median": float(np.median(ms)),
        "sample64_ms_p90": float(np.percentile(ms, 90)),
        "sample64_ms_p99": float(np.percentile(ms, 99)),
        # CPU time of the sampling thread: what sampling costs, without the waits for a
        # CPU that other processes on a shared machine cause (they inflate the wall p90)
        "sample64_cpu_ms_median": float(np.median(cpu_ms)),
        "sample64_cpu_ms_p90": float(np.percentile(cpu_ms, 90)),
        "load_average_1min": os.getloadavg()[0],
        "insert_transitions_per_s": insert_rate,
        "prefault_s": prefault_s,
        "target_bytes_per_transition": 21_000,
        "target_sample64_ms": 2.0,
        "command": "python bench/bench_replay.py",
    }
    args.out.write_text(json.dumps(result, indent=1))
    for k, v in result.items():
        print(f"{k:40s} {v:.4g}" if isinstance(v, float) else f"{k:40s} {v}")


if __name__ == "__main__":
    main()
