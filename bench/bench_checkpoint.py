"""Checkpoint cost of a run on demonstration files: the first checkpoint writes the
demonstration partition; the next ones, while it is unchanged, hard-link it from the one
before (learner/checkpoint.py). Both are timed side by side in one run, with the bytes
each wrote to disk, on a partition of UAV frames (120×160 uint8).

    .venv/bin/python bench/bench_checkpoint.py [--records 20000]   # writes docs/bench_checkpoint.json
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from common.net_config import uav_net_config  # noqa: E402
from common.wire import ExpChunk  # noqa: E402
from learner.checkpoint import take_snapshot, write_checkpoint  # noqa: E402
from learner.dqn import DQNAgent, DQNConfig  # noqa: E402
from learner.replay import ReplayBuffer  # noqa: E402


def demo_buffer(records: int) -> ReplayBuffer:
    net = uav_net_config()
    buf = ReplayBuffer(capacity=1_000, frame_shape=net.frame_shape, frame_dtype=net.frame_dtype,
                       vec_dim=net.vec_dim, stack=net.stack, demo_capacity=records)  # fmt: skip
    rng, n = np.random.default_rng(0), 1_000
    for seq in range(records // n):
        first, z = np.arange(n) % 100 == 0, np.zeros(n, bool)
        buf.add_chunk(ExpChunk(
            actor="demos:0", seq=seq, policy_version=0,
            frames=rng.integers(0, 255, (n, *net.frame_shape), dtype=np.uint8),
            vecs=rng.normal(size=(n, net.vec_dim)).astype(np.float32), first=first,
            actions=rng.integers(0, net.n_actions, n), rewards=np.ones(n, np.float32),
            terminated=z, truncated=z, demo=True,
        ))  # fmt: skip
    return buf


def disk_bytes(folder: Path, seen: set[int]) -> int:
    """Bytes of the files under `folder` whose inode no earlier checkpoint holds."""
    total = 0
    for p in folder.rglob("*"):
        if p.is_file() and (st := p.stat()).st_ino not in seen:
            seen.add(st.st_ino)
            total += st.st_size
    return total


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--records", type=int, default=20_000, help="demonstration records")
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "bench_checkpoint.json")
    args = ap.parse_args()
    torch.set_num_threads(1)
    buf = demo_buffer(args.records)
    agent = DQNAgent(DQNConfig(), uav_net_config())
    rows, seen = [], set()
    (ROOT / "runs").mkdir(exist_ok=True)  # the disk real checkpoints go to
    with tempfile.TemporaryDirectory(dir=ROOT / "runs") as tmp:
        for i, label in enumerate(("first (written)", "next (linked)", "next (linked)")):
            agent.updates = i + 1
            t0 = time.perf_counter()
            path = write_checkpoint(Path(tmp), take_snapshot(agent, {"updates": i + 1}, buf), buf)
            wall = time.perf_counter() - t0
            rows.append({"checkpoint": label, "wall_s": round(wall, 3),
                         "new_bytes": disk_bytes(path, seen)})  # fmt: skip
            print(f"{label:16s} {wall:7.2f} s  {rows[-1]['new_bytes'] / 1e6:8.1f} MB new on disk")
    result = {"records": args.records, "rows": rows,
              "speedup": round(rows[0]["wall_s"] / rows[1]["wall_s"], 1)}  # fmt: skip
    args.out.write_text(json.dumps(result, indent=1))
    print(f"next / first: {result['speedup']}× faster; wrote {args.out}")


if __name__ == "__main__":
    main()
