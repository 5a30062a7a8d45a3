"""Replay buffer: bytes per stored transition and the time to sample a batch of 64 stacks.

Fills a 60,000-transition buffer at 160×120 (uint8 inverse depth) from 8 interleaved
actors in 8-record chunks, then times `sample(64)` (4-frame stacks of s and s' rebuilt
from single frames) and compares the storage with stacking s and s' per transition.
Targets (issue 3): ≤ 21 KB per transition, sampling 64 stacks ≤ 2 ms. Issue 17: the same
sampling, uniform vs prioritized (sum tree, α = 0.6, priorities spread by 10,000 random
write-backs) vs prioritized with 3-step returns, side by side on the same full buffer (the
prioritized buffer shares its frame arrays), and the insert rate with the sum tree.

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
from learner.replay import ARRAY_NAMES, DERIVED_NAMES, ReplayBuffer  # noqa: E402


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


def time_sampling(buf: ReplayBuffer, draws: int) -> tuple[np.ndarray, np.ndarray]:
    """Wall and thread-CPU ms of `sample(64)`, `draws` times after a warm-up."""
    for _ in range(50):  # warm caches
        buf.sample(64)
    times, cpu = [], []
    for _ in range(draws):
        t0, c0 = time.perf_counter(), time.thread_time()
        buf.sample(64)
        times.append(time.perf_counter() - t0)
        cpu.append(time.thread_time() - c0)
    return np.array(times) * 1e3, np.array(cpu) * 1e3


def sharing(buf: ReplayBuffer, **recipe) -> ReplayBuffer:
    """A buffer with other recipe switches over the same stored records (arrays shared:
    the full-size arrays it allocates are never touched, so they cost no memory)."""
    opts = {"prioritized": buf.prioritized, "n_step": buf.n_step, **recipe}
    other = ReplayBuffer(capacity=buf.capacity, **opts)
    for name in (*ARRAY_NAMES, *DERIVED_NAMES):
        setattr(other, name, getattr(buf, name))
    other.total, other.streams = buf.total, buf.streams
    if other.tree is not None and buf.tree is not None:
        other.tree = buf.tree
    elif other.tree is not None:
        live = buf.is_transition.astype(np.float64)
        other.tree.update(np.arange(buf.capacity), live)
    return other


def insert_rate_prioritized(buf: ReplayBuffer, rng, chunks: int = 4000) -> float:
    """Transitions/s of 8-record chunks into a prioritized buffer (sum-tree writes included)."""
    before = buf.transitions_added
    frames = rng.integers(0, 256, (8, *buf.frame_shape), dtype=np.uint8)
    vecs = rng.normal(size=(8, buf.vec_dim)).astype(np.float32)
    z = np.zeros(8, bool)
    t0 = time.perf_counter()
    for i in range(chunks):
        first = z.copy()
        first[0] = i % 10 == 0
        acts = rng.integers(0, 5, 8)
        buf.add_chunk(ExpChunk("p", i, 0, frames, vecs, first, acts, vecs[:, 0], z, z))
    return (buf.transitions_added - before) / (time.perf_counter() - t0)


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
    ms, cpu_ms = time_sampling(buf, args.draws)
    per = sharing(buf, prioritized=True)
    rng_p = np.random.default_rng(1)
    for _ in range(10_000 // 64):  # priorities as after training: spread over 4 decades
        b = per.sample(64)
        per.update_priorities(b.indices, 10 ** rng_p.uniform(-2, 2, 64))
    per_ms, per_cpu_ms = time_sampling(per, args.draws)
    nstep_ms, nstep_cpu_ms = time_sampling(sharing(per, n_step=3), args.draws)
    total_bytes = sum(getattr(buf, n).nbytes for n in (*ARRAY_NAMES, *DERIVED_NAMES))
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
        "prioritized_sample64_ms_median": float(np.median(per_ms)),
        "prioritized_sample64_ms_p90": float(np.percentile(per_ms, 90)),
        "prioritized_sample64_cpu_ms_median": float(np.median(per_cpu_ms)),
        "prioritized_sample64_cpu_ms_p90": float(np.percentile(per_cpu_ms, 90)),
        "prioritized_nstep3_sample64_ms_median": float(np.median(nstep_ms)),
        "prioritized_nstep3_sample64_cpu_ms_median": float(np.median(nstep_cpu_ms)),
        "prioritized_insert_transitions_per_s": insert_rate_prioritized(per, rng),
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
