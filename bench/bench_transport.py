"""Transport overhead: the actor loop publishing to a learner vs the same loop without.

Side by side in one run: blocks of the same actor loop (same env, same seeds, the thesis
Q-network acting with ε = 0.1) alternate between (a) a sender that discards chunks (no
transport) and (b) the real credit-window sender publishing to a receiver process over
Zenoh on loopback that does what the learner's ingest does per chunk (decode, validate,
ack). Target (issue 3): (b) keeps ≥ 0.95 of (a)'s env steps/s.

    .venv/bin/python bench/bench_transport.py            # writes docs/bench_transport.json
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from common import metric_names as M  # noqa: E402

RUN = "bench-transport"


class NullSender:
    """The same interface as CreditSender, without transport: chunks are discarded."""

    def __init__(self) -> None:
        self.submitted = 0

    def submit(self, chunk) -> None:
        self.submitted += 1

    def pump(self) -> None:
        pass

    def drain(self, timeout_s: float) -> bool:
        return True

    pending = 0

    def snapshot(self) -> dict:
        return {M.CHUNKS_SUBMITTED: self.submitted, M.CHUNKS_ACKED: self.submitted}

    def close(self) -> None:
        pass


class TimedSender:
    """Wraps the real sender and adds up the wall time the env loop spends in it."""

    def __init__(self, inner) -> None:
        self.inner, self.seconds, self.cpu_seconds = inner, 0.0, 0.0

    def _timed(self, fn, *args) -> None:
        t0, c0 = time.perf_counter(), time.thread_time()
        fn(*args)
        self.seconds += time.perf_counter() - t0
        self.cpu_seconds += time.thread_time() - c0  # this thread's CPU: no preemption

    def submit(self, chunk) -> None:
        self._timed(self.inner.submit, chunk)  # includes msgpack encoding of the chunk

    def pump(self) -> None:
        self._timed(self.inner.pump)  # acks, credit, zenoh put

    def drain(self, timeout_s: float) -> bool:
        return self.inner.drain(timeout_s)

    @property
    def pending(self) -> int:
        return self.inner.pending

    def snapshot(self) -> dict:
        return self.inner.snapshot()

    def close(self) -> None:
        self.inner.close()


def receive(port: int) -> None:
    """The receiver process: decode + validate every chunk, ack it (the learner's rule)."""
    import threading

    from common import keys, wire
    from common.zenoh_setup import ZenohOptions, loopback, open_session

    done = threading.Event()
    with open_session(ZenohOptions(listen=(loopback(port),))) as session:

        def on_exp(sample) -> None:
            chunk = wire.decode(sample.payload.to_bytes(), wire.ExpChunk)
            session.put(keys.ack(RUN, chunk.actor), wire.encode(wire.Ack(chunk.actor, chunk.seq)))

        sub = session.declare_subscriber(keys.exp_all(RUN), on_exp)
        stop = session.declare_subscriber(f"oda/{RUN}/stop", lambda _s: done.set())
        done.wait(600)
        sub.undeclare()
        stop.undeclare()


def thesis_weights():
    import torch

    from common import wire
    from common.net_config import uav_net_config
    from common.qnet import build_qnet
    from common.weights import net_to_bytes

    torch.manual_seed(0)
    cfg = uav_net_config()
    return wire.Weights(1, "dqn", cfg.to_json(), 1_000_000, net_to_bytes(build_qnet(cfg)))


def run_block(session, name: str, steps: int, null: bool, seed: int) -> tuple[float, dict]:
    from actors.actor import Actor, ActorConfig
    from actors.experience import CreditSender

    cfg = ActorConfig(run=RUN, name=name, chunk_steps=8, seed=seed, max_env_steps=steps)
    sender = NullSender() if null else TimedSender(CreditSender(session, RUN, name))
    actor = Actor(cfg, session, sender=sender)
    t0, c0 = time.perf_counter(), time.process_time()
    result = actor.run()
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    return steps / wall, result | {
        "steps_per_cpu_s": steps / cpu,
        "wall_s": wall,
        "cpu_s": cpu,  # the whole process (Zenoh's threads included)
        "in_loop_s": getattr(sender, "seconds", 0.0),
        "in_loop_cpu_s": getattr(sender, "cpu_seconds", 0.0),
    }


def bench(blocks: int, steps: int) -> dict:
    import torch

    from common import keys, wire
    from common.zenoh_setup import ZenohOptions, free_port, loopback, open_session

    torch.set_num_threads(1)
    port = free_port()
    receiver = subprocess.Popen(
        [sys.executable, __file__, "--receive", str(port)], stdout=subprocess.DEVNULL
    )
    rows = []
    try:
        with open_session(ZenohOptions(connect=(loopback(port),), connect_timeout_s=30)) as s:
            w = wire.encode(thesis_weights())
            q = s.declare_queryable(keys.weights(RUN), lambda q: q.reply(keys.weights(RUN), w))
            run_block(s, "warmup", 50, False, 0)
            for b in range(blocks):
                order = (True, False) if b % 2 == 0 else (False, True)  # alternate who goes first
                rates = {}
                for null in order:
                    rate, res = run_block(s, f"{'n' if null else 't'}{b}", steps, null, 100 + b)
                    label = "no_transport" if null else "transport"
                    rates[label] = round(rate, 2)
                    rates[f"{label}_per_cpu_s"] = round(res["steps_per_cpu_s"], 2)
                    if not null:
                        rates["in_loop_ms_per_step"] = round(1000 * res["in_loop_s"] / steps, 4)
                        rates["in_loop_fraction"] = round(res["in_loop_s"] / res["wall_s"], 5)
                        rates["in_loop_cpu_fraction"] = round(
                            res["in_loop_cpu_s"] / res["cpu_s"], 5
                        )
                        rates["chunks_acked"] = res[M.CHUNKS_ACKED]
                        rates["chunks_submitted"] = res[M.CHUNKS_SUBMITTED]
                rows.append(rates)
                print(f"block {b}: {rates}")
            q.undeclare()
            s.put(f"oda/{RUN}/stop", b"")
    finally:
        try:
            receiver.wait(10)
        except subprocess.TimeoutExpired:
            receiver.kill()
    t = sum(r["transport"] for r in rows) / len(rows)
    n = sum(r["no_transport"] for r in rows) / len(rows)
    pair = sorted(r["transport"] / r["no_transport"] for r in rows)
    cpu = sorted(r["transport_per_cpu_s"] / r["no_transport_per_cpu_s"] for r in rows)
    frac = sorted(r["in_loop_fraction"] for r in rows)
    cfrac = sorted(r["in_loop_cpu_fraction"] for r in rows)
    ms = sorted(r["in_loop_ms_per_step"] for r in rows)
    return {
        "in_loop_ms_per_step": ms[len(ms) // 2],
        "in_loop_fraction": frac[len(frac) // 2],
        "in_loop_ratio": round(1 - frac[len(frac) // 2], 4),
        "in_loop_cpu_fraction": cfrac[len(cfrac) // 2],
        "in_loop_cpu_ratio": round(1 - cfrac[len(cfrac) // 2], 4),
        "in_loop_note": "median share of the loop's wall time spent in the sender (encode, "
        "acks, credit, put): the ratio it implies, free of the shared machine's drift",
        "what": "actor env steps/s with the credit-window sender to a receiver over Zenoh "
        "loopback vs the same loop discarding chunks; UavNav-v0 gt depth, thesis net, "
        "chunk 8, window 8",
        "blocks": rows,
        "steps_per_block": steps,
        "transport_steps_per_s": round(t, 1),
        "no_transport_steps_per_s": round(n, 1),
        "ratio_of_means": round(t / n, 4),
        "ratio": round(pair[len(pair) // 2], 4),
        "ratio_note": "median over adjacent block pairs (the machine is shared: pairs cancel drift)",
        "cpu_ratio": round(cpu[len(cpu) // 2], 4),
        "cpu_ratio_note": "median ratio of env steps per CPU-second of the actor process",
        "target_ratio": 0.95,
        "load_average_1min": round(os.getloadavg()[0], 1),
        "lost_chunks": sum(r["chunks_submitted"] - r["chunks_acked"] for r in rows),
        "command": "python bench/bench_transport.py",
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--blocks", type=int, default=10)
    ap.add_argument("--steps", type=int, default=300, help="env steps per block")
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "bench_transport.json")
    ap.add_argument("--receive", type=int, default=None, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.receive is not None:
        receive(args.receive)
        return
    result = bench(args.blocks, args.steps)
    print(f"\n{'':24}{'env steps/s':>12}")
    print(f"{'no transport':24}{result['no_transport_steps_per_s']:>12.1f}")
    print(f"{'transport (Zenoh)':24}{result['transport_steps_per_s']:>12.1f}")
    print(f"{'ratio (target ≥ 0.95)':24}{result['ratio']:>12.3f}   (median of block pairs)")
    print(
        f"{'CPU-time ratio':24}{result['cpu_ratio']:>12.3f}   lost chunks: {result['lost_chunks']}"
    )
    print(
        f"{'in-loop ratio (wall)':24}{result['in_loop_ratio']:>12.4f}   sender's share of loop time"
    )
    print(f"{'in-loop ratio (CPU)':24}{result['in_loop_cpu_ratio']:>12.4f}   sender's share of CPU")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()
