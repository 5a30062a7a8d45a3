"""Learner ingest: synthetic publishers → the real learner over Zenoh on loopback.

P publisher processes each send 8-record chunks of 160×120 uint8 frames through the
actors' real credit-window sender (actors/experience.py: BLOCK puts, ≤ 8 chunks in
flight, cumulative acks) as fast as acks allow; the learner (in this process, its own
thread, training off so ingest alone is measured) decodes, validates, inserts into the
60,000 replay buffer and acks. Reports transitions/s at the learner (first to last insert)
and checks that nothing was lost: every chunk acked, no seq gap, every transition stored.
Target (issue 3): ≥ 10,000 transitions/s, nothing lost.

    .venv/bin/python bench/bench_ingest.py            # writes docs/bench_ingest.json
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from common import metric_names as M  # noqa: E402

RUN = "bench-ingest"
CHUNK = 8


def publish(port: int, actor: str, chunks: int) -> None:
    """A publisher process: `chunks` chunks through CreditSender, then a JSON summary."""
    import numpy as np

    from actors.experience import CreditSender
    from common import wire
    from common.zenoh_setup import ZenohOptions, loopback, open_session

    rng = np.random.default_rng(0)
    frames = rng.integers(0, 256, (CHUNK, 120, 160), dtype=np.uint8)
    first = np.zeros(CHUNK, bool)
    z = np.zeros(CHUNK, bool)
    with open_session(ZenohOptions(connect=(loopback(port),), connect_timeout_s=20)) as s:
        sender = CreditSender(s, RUN, actor, window=8, backlog=64, ack_timeout_s=2.0)
        while not sender._pub.matching_status.matching:
            time.sleep(0.01)
        t0 = time.perf_counter()
        for seq in range(chunks):
            f = first.copy()
            f[0] = seq % 10 == 0  # 80-record episodes
            chunk = wire.ExpChunk(
                actor,
                seq,
                0,
                frames,
                np.zeros((CHUNK, 4), np.float32),
                f,
                np.full(CHUNK, 2),
                np.zeros(CHUNK, np.float32),
                z,
                z,
            )
            while sender.pending >= 32:  # a synthetic source can wait instead of dropping
                sender.pump()
                time.sleep(0.0002)
            sender.submit(chunk)
            sender.pump()
        ok = sender.drain(30.0)
        print(
            json.dumps(
                {
                    "actor": actor,
                    "seconds": time.perf_counter() - t0,
                    "drained": ok,
                    **sender.snapshot(),
                }
            )
        )
        sender.close()


def _cpu_s() -> float:
    """CPU seconds (user + system) of this process, all threads."""
    import resource

    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def run_learner_side(port: int, publishers: int, chunks: int) -> dict:
    import torch

    from common.zenoh_setup import ZenohOptions, loopback, open_session
    from learner.dqn import DQNConfig
    from learner.learner import Learner, LearnerConfig

    torch.set_num_threads(1)
    dqn = DQNConfig(min_fill=10**12)  # training off: ingest alone
    with tempfile.TemporaryDirectory() as tmp:
        cfg = LearnerConfig(
            run=RUN, runs_dir=Path(tmp), dqn=dqn, checkpoint_every_s=0, checkpoint_on_exit=False
        )
        stop = threading.Event()
        with (
            open_session(ZenohOptions(listen=(loopback(port),))) as session,
            Learner(cfg, session) as learner,
        ):
            worker = threading.Thread(target=learner.run, args=(stop,))
            worker.start()
            procs = [
                subprocess.Popen(
                    [
                        sys.executable,
                        __file__,
                        "--publisher",
                        f"p{i}",
                        "--port",
                        str(port),
                        "--chunks",
                        str(chunks),
                    ],
                    stdout=subprocess.PIPE,
                    text=True,
                )
                for i in range(publishers)
            ]
            t_first = t_last = None
            last = 0
            while any(p.poll() is None for p in procs):
                n = learner.stats.inserted
                now = time.perf_counter()
                if n and t_first is None:
                    t_first, first_n, cpu_first = now, n, _cpu_s()
                if n != last:
                    t_last, last, cpu_last = now, n, _cpu_s()
                time.sleep(0.005)
            outs = [json.loads(p.stdout.read().strip().splitlines()[-1]) for p in procs]
            time.sleep(0.2)
            stop.set()
            worker.join()
            st, rep = learner.stats, learner.replay
            expected = publishers * chunks * CHUNK - publishers * len(range(0, chunks, 10))
            return {
                "publishers": publishers,
                "chunks_per_publisher": chunks,
                "records_per_chunk": CHUNK,
                "chunk_bytes": 8 * 19_200 + 200,
                "transitions_per_s": (st.inserted - first_n) / (t_last - t_first),
                # CPU-bound capacity of the learner process (its Zenoh threads included):
                # the figure that does not depend on what else shares the machine
                "transitions_per_learner_cpu_s": (st.inserted - first_n)
                / max(cpu_last - cpu_first, 1e-9),
                "learner_cpu_share": (cpu_last - cpu_first) / (t_last - t_first),
                "transitions_inserted": st.inserted,
                "transitions_expected": expected,
                "chunks_received": st.chunks,
                "duplicates": st.duplicates,
                "lost_chunks": sum(rep.lost_by_actor.values()),
                "rejected": dict(st.rejected) | dict(learner.inbox.dropped),
                "publisher_chunks_acked": sum(o[M.CHUNKS_ACKED] for o in outs),
                "publisher_chunks_dropped": sum(o[M.CHUNKS_DROPPED] for o in outs),
                "publisher_chunks_abandoned": sum(o[M.CHUNKS_ABANDONED] for o in outs),
                "publisher_resent": sum(o[M.CHUNKS_RESENT] for o in outs),
            }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--publishers", type=int, default=2)
    ap.add_argument("--chunks", type=int, default=3000, help="chunks per publisher")
    ap.add_argument("--publisher", help=argparse.SUPPRESS)
    ap.add_argument("--port", type=int, default=0, help=argparse.SUPPRESS)
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "bench_ingest.json")
    args = ap.parse_args()
    if args.publisher:
        publish(args.port, args.publisher, args.chunks)
        return
    from common.zenoh_setup import free_port

    result = run_learner_side(free_port(), args.publishers, args.chunks)
    result["nothing_lost"] = (
        result["transitions_inserted"] == result["transitions_expected"]
        and result["lost_chunks"] == 0
        and result["publisher_chunks_dropped"] == 0
        and result["publisher_chunks_abandoned"] == 0
    )
    result["target_transitions_per_s"] = 10_000
    result["load_average_1min"] = os.getloadavg()[0]
    result["command"] = (
        f"python bench/bench_ingest.py --publishers {args.publishers} --chunks {args.chunks}"
    )
    args.out.write_text(json.dumps(result, indent=1))
    for k, v in result.items():
        print(f"{k:30s} {v:.4g}" if isinstance(v, float) else f"{k:30s} {v}")


if __name__ == "__main__":
    main()
