"""Depth service: throughput and latency vs the raw model, and one actor's decision rate.

    .venv/bin/python bench/bench_depthsvc.py [--checkpoint PATH] [--seconds 4]

In one run, on this machine: (1) the model's raw forward throughput (`predict` on a
stacked batch, torch threads 1) at batch 1, 4, 8, 16; (2) `oda depthsvc` as a real
subprocess, with 1, 4, 8, 16 closed-loop clients (each sends its next frame when its
reply lands) — throughput, p50/p99 latency, mean batch size; (3) one actor's decision
frequency, RGB in → depth service → quantise → 4-frame stack → Q-network → action.
Writes docs/bench_depthsvc.json and prints a table. Criteria (issue 5): at saturation
(16 clients) ≥ 0.9 of the raw throughput at that batch size; p99 ≤ max-delay + 2 × one
batch's compute; decision frequency ≥ 100 Hz.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import psutil
import torch
import zenoh
from rich.console import Console
from rich.table import Table

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from actors.frame_stack import FrameStack  # noqa: E402
from common import metric_names as M  # noqa: E402
from common.depth_client import DepthClient, DepthClientConfig  # noqa: E402
from common.depth_codec import quantize  # noqa: E402
from common.net_config import uav_net_config  # noqa: E402
from common.qnet import build_qnet  # noqa: E402
from common.zenoh_setup import ZenohOptions, build_config, free_port, loopback  # noqa: E402
from depthsvc.checkpoint import DepthMeta, read_meta, save_model  # noqa: E402
from depthsvc.networks import DepthNet, DepthNetConfig  # noqa: E402
from depthsvc.predictor import SHIPPED_WEIGHTS, DepthPredictor  # noqa: E402
from depthsvc.service_cli import (  # noqa: E402
    DEFAULT_MAX_BATCH,
    DEFAULT_MAX_DELAY_MS,
    DEFAULT_QUEUE_SIZE,
)

RUN = "bench-depthsvc"
LEVELS = (1, 4, 8, 16)
MAX_BATCH, MAX_DELAY_MS, QUEUE = DEFAULT_MAX_BATCH, DEFAULT_MAX_DELAY_MS, DEFAULT_QUEUE_SIZE
OUT = REPO / "docs" / "bench_depthsvc.json"


def model_checkpoint(arg: str | None, tmp: Path) -> tuple[Path, str]:
    """The checkpoint to serve: --checkpoint, the shipped one, else a random-init default net
    (the same compute as a trained one: weights do not change the cost of a forward pass)."""
    if arg:
        return Path(arg), "given"
    if SHIPPED_WEIGHTS.exists():
        return SHIPPED_WEIGHTS, "shipped"
    torch.manual_seed(0)
    path = tmp / "random-init.safetensors"
    config = DepthNetConfig()
    save_model(path, DepthNet(config).eval(), DepthMeta(net=config, version="random-init"))
    return path, "random-init default DepthNetConfig (no shipped checkpoint yet)"


def raw_throughput(
    predictor: DepthPredictor, frames: np.ndarray, batch: int, seconds: float
) -> dict:
    """Frames/s and ms per batch of `predict` on one stacked batch of `batch` frames."""
    x = frames[:batch]  # [batch, 120, 160, 3]
    predictor.predict(x)  # warm-up
    n, t0, cpu0 = 0, time.perf_counter(), time.thread_time()
    while time.perf_counter() - t0 < seconds:
        predictor.predict(x)
        n += 1
    dt, cpu = (time.perf_counter() - t0) / n, (time.thread_time() - cpu0) / n
    return {"batch_ms": dt * 1000.0, "fps": batch / dt, "cpu_fps": batch / cpu}


class RawWorker:
    """`raw_throughput` in a process of its own, started like the service: the two then
    compete for the shared CPUs on equal terms (one process each, torch threads 1)."""

    def __init__(self, checkpoint: Path) -> None:
        argv = [sys.executable, __file__, "--raw-worker", "--checkpoint", str(checkpoint)]
        env = {**os.environ, "OMP_NUM_THREADS": "1"}
        self.proc = subprocess.Popen(
            argv, cwd=REPO, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, env=env
        )

    def measure(self, batch: int, seconds: float) -> dict:
        self.proc.stdin.write(f"{batch} {seconds}\n")
        self.proc.stdin.flush()
        return json.loads(self.proc.stdout.readline())

    def close(self) -> None:
        self.proc.stdin.close()
        self.proc.wait(10)


def serve_raw(checkpoint: str) -> None:
    """The raw worker's loop: read `batch seconds`, answer one JSON line."""
    predictor = DepthPredictor.load(checkpoint, torch_threads=1)
    frames = np.random.default_rng(0).integers(0, 256, (32, 120, 160, 3), dtype=np.uint8)
    for line in sys.stdin:
        batch, seconds = line.split()
        print(json.dumps(raw_throughput(predictor, frames, int(batch), float(seconds))), flush=True)


def raw_beside(raw: RawWorker, batch: int, seconds: float, service_level) -> tuple[dict, dict]:
    """Raw throughput measured just before and just after a service level, averaged: the
    machine is shared, so the two are compared under the same load."""
    before = raw.measure(batch, seconds / 2)
    level = service_level()
    after = raw.measure(batch, seconds / 2)
    ms = (before["batch_ms"] + after["batch_ms"]) / 2
    cpu_fps = (before["cpu_fps"] + after["cpu_fps"]) / 2
    return {"batch_ms": ms, "fps": batch / ms * 1000.0, "cpu_fps": cpu_fps}, level


def closed_loop(
    sessions: list, frames: np.ndarray, clients: int, seconds: float, service: psutil.Process
) -> dict:
    """`clients` threads, each asking for its next frame as soon as its reply lands; also
    the service process's CPU seconds over the window (frames per CPU-second)."""
    latencies: list[list[float]] = [[] for _ in range(clients)]
    infer: list[list[float]] = [[] for _ in range(clients)]  # the service's batch compute
    errors = [0] * clients
    start, stop = threading.Barrier(clients + 1), threading.Event()

    def fly(i: int) -> None:
        with DepthClient(sessions[i % len(sessions)], f"bench-{i}", DepthClientConfig(RUN)) as c:
            c.wait_for_replica(10)
            c.depth(frames[i])  # warm
            start.wait()
            while not stop.is_set():
                t0 = time.perf_counter()
                try:
                    result = c.depth(frames[(i + len(latencies[i])) % len(frames)])
                    latencies[i].append((time.perf_counter() - t0) * 1000.0)
                    infer[i].append(result.infer_ms)
                except RuntimeError:
                    errors[i] += 1

    threads = [threading.Thread(target=fly, args=(i,)) for i in range(clients)]
    for t in threads:
        t.start()
    start.wait()
    t0, cpu0 = time.perf_counter(), sum(service.cpu_times()[:2])
    time.sleep(seconds)  # the measurement window (benchmark, not a synchronisation)
    stop.set()
    elapsed, svc_cpu = time.perf_counter() - t0, sum(service.cpu_times()[:2]) - cpu0
    for t in threads:
        t.join(30)
    lat = np.concatenate([np.asarray(x) for x in latencies])
    inf = np.concatenate([np.asarray(x) for x in infer])
    return {
        "clients": clients,
        "fps": lat.size / elapsed,
        "cpu_fps": lat.size / max(svc_cpu, 1e-9),
        "p50_ms": float(np.percentile(lat, 50)),
        "p99_ms": float(np.percentile(lat, 99)),
        "infer_ms_p50": float(np.percentile(inf, 50)),
        "infer_ms_p99": float(np.percentile(inf, 99)),
        "errors": sum(errors),
        "requests": int(lat.size),
    }


def service_metrics(session) -> dict:
    from common.metrics import collect_metrics

    found = [c for c in collect_metrics(session, RUN, 3.0) if c.role == "depthsvc"]
    return found[0].values if found else {}


def decision_frequency(session, rgb: np.ndarray, seconds: float, service: psutil.Process) -> dict:
    """One actor: RGB → service → quantise → 4-stack → Q-network → argmax, back to back.

    Also the CPU it costs (this process + the service process, per decision): on a shared
    machine the wall-clock rate depends on the neighbours, the CPU cost does not, and
    1 / (CPU per decision + max delay) is the rate on an otherwise idle core."""
    qnet = build_qnet(uav_net_config()).eval()
    goal = torch.zeros(1, 4)
    stack = FrameStack(4)
    with DepthClient(session, "bench-actor", DepthClientConfig(RUN)) as client:
        client.wait_for_replica(10)
        stack.reset(quantize(client.depth(rgb[0]).depth))
        n, t0, rtt = 0, time.perf_counter(), []
        cpu0 = time.process_time() + sum(service.cpu_times()[:2])
        while time.perf_counter() - t0 < seconds:
            result = client.depth(rgb[n % len(rgb)])
            frames = stack.push(quantize(result.depth))  # [4, 120, 160] uint8
            with torch.inference_mode():
                q = qnet(torch.from_numpy(frames)[None], goal)  # [1, 5]
            int(q.argmax(dim=1).item())
            rtt.append(result.round_trip_ms)
            n += 1
        elapsed = time.perf_counter() - t0
        cpu_ms = (time.process_time() + sum(service.cpu_times()[:2]) - cpu0) / n * 1000.0
    return {
        "hz": n / elapsed,
        "depth_rtt_ms_p50": float(np.percentile(rtt, 50)),
        "cpu_ms_per_decision": cpu_ms,
        "idle_core_hz_estimate": 1000.0 / (cpu_ms + MAX_DELAY_MS),
    }


def start_service(checkpoint: Path, endpoint: str, log: Path) -> subprocess.Popen:
    argv = [sys.executable, "-m", "common.app.cli", "depthsvc", "--run", RUN, "--replica", "bench"]
    argv += ["--checkpoint", str(checkpoint), "--connect", endpoint, "--torch-threads", "1"]
    argv += ["--max-batch", str(MAX_BATCH), "--max-delay-ms", str(MAX_DELAY_MS)]
    argv += ["--queue-size", str(QUEUE)]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    return subprocess.Popen(argv, cwd=REPO, stdout=log.open("w"), stderr=subprocess.STDOUT, env=env)


def one_round(raw_worker: RawWorker, peers: list, service: psutil.Process,
              frames: np.ndarray, seconds: float) -> dict:  # fmt: skip
    """Every level (raw beside service) and the decision rate, once."""
    raw, levels = {}, []
    for clients in LEVELS:
        before = service_metrics(peers[0])
        raw[clients], lv = raw_beside(
            raw_worker, min(clients, MAX_BATCH), seconds,
            lambda c=clients: closed_loop(peers, frames, c, seconds, service),
        )  # fmt: skip
        after = service_metrics(peers[0])
        batches = after[M.SVC_BATCHES] - before.get(M.SVC_BATCHES, 0)
        served = after[M.SVC_REPLIES] - before.get(M.SVC_REPLIES, 0)
        lv["batch_size_mean"] = served / max(batches, 1)
        levels.append(lv)
    decision = decision_frequency(peers[0], frames, seconds, service)
    return {"raw": raw, "levels": levels, "decision": decision}


def median_of(rows: list[dict]) -> dict:
    """Field-wise median over rounds (the machine is shared: one round can be unlucky)."""
    out = {}
    for k in rows[0]:
        med = float(np.median([r[k] for r in rows]))
        out[k] = int(med) if all(isinstance(r[k], int) for r in rows) else med
    return out


def verdicts(raw: dict, levels: list[dict]) -> dict:
    sat = levels[-1]
    ratio = sat["fps"] / raw[sat["clients"]]["fps"]
    cpu_ratio = sat["cpu_fps"] / raw[sat["clients"]]["cpu_fps"]
    p99_ok = all(lv["p99_ms"] <= p99_bound(raw, lv) for lv in levels)
    # the same bound with "one batch's compute" as the service itself saw it in this run
    # (its p99 forward pass): on a shared machine both sides then carry the same load
    p99_ok_same_run = all(lv["p99_ms"] <= MAX_DELAY_MS + 2 * lv["infer_ms_p99"] for lv in levels)
    return {
        "saturation_ratio": ratio,
        "saturation_ok": ratio >= 0.9,
        "saturation_cpu_ratio": cpu_ratio,
        "p99_ok": p99_ok,
        "p99_ok_vs_service_compute": p99_ok_same_run,
    }


def p99_bound(raw: dict, level: dict) -> float:
    """max-delay + 2 × one batch's raw compute at this level's batch size."""
    return MAX_DELAY_MS + 2 * raw[min(level["clients"], MAX_BATCH)]["batch_ms"]


def print_table(raw: dict, levels: list[dict], decision: dict, verdict: dict, load: float) -> None:
    table = Table(title="depth service vs raw model (medians of interleaved rounds, one run)")
    for col in ("clients / batch", "raw fps", "raw ms/batch", "svc fps", "ratio", "cpu ratio",
                "p50 ms", "p99 ms", "p99 bound ms", "svc infer p99", "mean batch"):  # fmt: skip
        table.add_column(col, justify="right")
    for lv in levels:
        r = raw[lv["clients"]]
        bound = p99_bound(raw, lv)
        table.add_row(
            str(lv["clients"]), f"{r['fps']:.0f}", f"{r['batch_ms']:.1f}", f"{lv['fps']:.0f}",
            f"{lv['fps'] / r['fps']:.2f}", f"{lv['cpu_fps'] / r['cpu_fps']:.2f}",
            f"{lv['p50_ms']:.1f}", f"{lv['p99_ms']:.1f}",
            f"{bound:.1f}", f"{lv['infer_ms_p99']:.1f}", f"{lv['batch_size_mean']:.1f}",
        )  # fmt: skip
    console = Console(width=120)
    console.print(table)
    console.print(
        f"saturation ratio {verdict['saturation_ratio']:.2f} (≥ 0.9: {verdict['saturation_ok']}; "
        f"per CPU-second {verdict['saturation_cpu_ratio']:.2f}), "
        f"p99 within bound at every level: {verdict['p99_ok']} (with the service's own p99 "
        f"compute: {verdict['p99_ok_vs_service_compute']}); decision frequency "
        f"{decision['hz']:.0f} Hz (≥ 100: {decision['hz'] >= 100}; CPU per decision "
        f"{decision['cpu_ms_per_decision']:.1f} ms → {decision['idle_core_hz_estimate']:.0f} Hz "
        f"on an idle core); load avg at start {load:.1f}"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--checkpoint", help="depth checkpoint (default: shipped, else random-init)")
    ap.add_argument("--seconds", type=float, default=3.0, help="measurement window per level")
    ap.add_argument("--rounds", type=int, default=3, help="interleaved rounds (medians reported)")
    ap.add_argument("--out", type=Path, default=OUT)
    ap.add_argument("--raw-worker", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.raw_worker:
        return serve_raw(args.checkpoint)
    torch.set_num_threads(1)
    load_at_start = os.getloadavg()[0]  # the machine is shared: say how busy it was
    rng = np.random.default_rng(0)
    frames = rng.integers(0, 256, (32, 120, 160, 3), dtype=np.uint8)
    with tempfile.TemporaryDirectory() as tmp:
        checkpoint, origin = model_checkpoint(args.checkpoint, Path(tmp))
        version = read_meta(checkpoint).version
        endpoint = loopback(free_port())
        hub = zenoh.open(build_config(ZenohOptions(listen=(endpoint,))))
        peers = [zenoh.open(build_config(ZenohOptions(connect=(endpoint,)))) for _ in range(2)]
        proc = start_service(checkpoint, endpoint, Path(tmp) / "svc.log")
        service = psutil.Process(proc.pid)
        raw_worker = RawWorker(checkpoint)
        try:
            with DepthClient(peers[0], "bench-probe", DepthClientConfig(RUN)) as probe:
                if not probe.wait_for_replica(120):
                    raise SystemExit(f"the depth service did not come up; see {tmp}/svc.log")
            rounds = [
                one_round(raw_worker, peers, service, frames, args.seconds)
                for _ in range(args.rounds)
            ]
        finally:
            raw_worker.close()
            proc.terminate()
            proc.wait(10)
            for s in (*peers, hub):
                s.close()
    raw = {b: median_of([r["raw"][b] for r in rounds]) for b in LEVELS}
    levels = [median_of([r["levels"][i] for r in rounds]) for i in range(len(LEVELS))]
    decision = median_of([r["decision"] for r in rounds])
    verdict = verdicts(raw, levels)
    print_table(raw, levels, decision, verdict, load_at_start)
    doc = {
        "command": "python bench/bench_depthsvc.py " + " ".join(sys.argv[1:]),
        "machine": f"{platform.machine()} {os.cpu_count()} vCPU, torch threads 1, CPU",
        "load_avg_1m_at_start": load_at_start,
        "model": {"checkpoint": origin, "version": version},
        "service": {"max_batch": MAX_BATCH, "max_delay_ms": MAX_DELAY_MS, "queue_size": QUEUE},
        "raw": {str(b): v for b, v in raw.items()},
        "service_levels": levels,
        "decision": decision,
        **verdict,
        "rounds": rounds,
    }
    args.out.write_text(json.dumps(doc, indent=2))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
