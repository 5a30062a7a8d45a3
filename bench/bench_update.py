"""One DQN update of the thesis network on CPU (batch 64, one thread), side by side:
the first conv as `FrameConv2d` (patch matmul when training) vs a plain `nn.Conv2d`; and
(issue 17, part 7) the small-input network (frames averaged 2×2 to 60×80, SMALL_CONV), the
small net in channels-last memory format, the small net under `torch.compile`, the thesis
net with the log frame scale (`--frame-scale log`: ln(1 + q) before the first conv), and the
cost of DrQ's random shift of s and s′ (learner/augment.py) per update; and the learner's
allocator setting (learner/allocator.py) against glibc's defaults: CPU ms and minor page
faults an update, each setting in fresh processes, alternated (`--allocator-rounds`).

    .venv/bin/python bench/bench_update.py            # writes docs/bench_update.json
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from common.net_config import uav_net_config  # noqa: E402
from common.wire import ExpChunk  # noqa: E402
from learner.augment import random_shift  # noqa: E402
from learner.dqn import DQNAgent, DQNConfig  # noqa: E402
from learner.replay import ReplayBuffer  # noqa: E402


class PlainFirstConv(torch.nn.Conv2d):
    """The reference: scale the input, then oneDNN's conv (forward and backward)."""

    def forward(self, x: torch.Tensor, scale: float = 1.0) -> torch.Tensor:
        return super().forward(x.float() * scale)


def with_plain_first_conv(agent: DQNAgent) -> DQNAgent:
    for net in (agent.online, agent.target):
        fast = net.trunk.body[0]
        plain = PlainFirstConv(fast.in_channels, fast.out_channels, fast.kernel_size, fast.stride)
        plain.load_state_dict(fast.state_dict())
        net.trunk.body[0] = plain
    agent.target.requires_grad_(False)
    agent.optimizer = torch.optim.Adam(agent.online.parameters(), lr=agent.config.lr)
    return agent


def filled_buffer() -> ReplayBuffer:
    buf = ReplayBuffer(capacity=2000)
    rng = np.random.default_rng(0)
    frames = rng.integers(0, 256, (100, 120, 160), dtype=np.uint8)
    first, z = np.zeros(100, bool), np.zeros(100, bool)
    first[0] = True
    for i in range(10):
        vecs, acts = np.zeros((100, 4), np.float32), np.full(100, 2)
        buf.add_chunk(ExpChunk("a", i, 0, frames, vecs, first, acts, z.astype(np.float32), z, z))
    return buf


def time_updates(agent: DQNAgent, buf: ReplayBuffer, n: int) -> tuple[float, float]:
    """(wall ms, CPU ms) per update; CPU time is what a shared machine does not distort."""
    for _ in range(3):
        agent.update(buf.sample(64))
    t0, c0 = time.perf_counter(), time.process_time()
    for _ in range(n):
        agent.update(buf.sample(64))
    return (time.perf_counter() - t0) / n * 1e3, (time.process_time() - c0) / n * 1e3


def small_agent(
    memory_format: torch.memory_format | None = None, compile: bool = False
) -> DQNAgent:
    agent = DQNAgent(DQNConfig(net_input="small", compile=compile), uav_net_config())
    if memory_format is not None:
        agent.online.to(memory_format=memory_format)
        agent.target.to(memory_format=memory_format)
    return agent


def cheaper_updates(buf: ReplayBuffer, n: int) -> dict:
    """dqn at batch 64: the thesis net (and with the log frame scale), the small-input
    net, + channels-last, + compile."""
    out: dict = {}
    for name, agent in (
        ("thesis", DQNAgent(DQNConfig(), uav_net_config())),
        ("thesis_log_scale", DQNAgent(DQNConfig(frame_scale="log"), uav_net_config())),
        ("small_input", small_agent()),
        ("small_input_channels_last", small_agent(torch.channels_last)),
    ):
        wall, cpu = time_updates(agent, buf, n)
        out[name] = {"ms": wall, "cpu_ms": cpu}
        print(f"dqn {name:28s} {wall:7.1f} ms  (CPU {cpu:7.1f} ms)")
    try:
        agent = small_agent(compile=True)  # the learner's own switch (`--compile`)
        t0 = time.perf_counter()
        agent.update(buf.sample(64))
        compile_s = time.perf_counter() - t0
        wall, cpu = time_updates(agent, buf, n)
        out["small_input_compiled"] = {"ms": wall, "cpu_ms": cpu, "compile_s": compile_s}
        print(f"dqn {'small_input_compiled':28s} {wall:7.1f} ms  (first call {compile_s:.0f} s)")
    except Exception as exc:  # a CPU build without a working inductor toolchain
        out["small_input_compiled"] = {"error": f"{type(exc).__name__}: {exc}"[:500]}
        print("torch.compile failed:", out["small_input_compiled"]["error"])
    out["thesis_over_small"] = out["thesis"]["ms"] / out["small_input"]["ms"]
    out["augment_cpu_ms_per_update"] = augment_cost(buf)
    return out


def augment_cost(buf: ReplayBuffer, n: int = 50) -> float:
    """CPU ms of DrQ's random shift (pad 4) of s and s′ of one batch of 64 (uint8)."""
    b = buf.sample(64)
    s, s2 = torch.from_numpy(b.obs), torch.from_numpy(b.next_obs)
    c0 = time.process_time()
    for _ in range(n):
        random_shift(s, 4)
        random_shift(s2, 4)
    return (time.process_time() - c0) / n * 1e3


def allocator_probe(setting: str, n: int) -> dict:
    """In this (fresh) process: CPU ms and minor faults an update, thesis and small nets."""
    if setting == "keep":
        from learner.allocator import keep_freed_memory

        assert keep_freed_memory(), "mallopt refused (not glibc?)"
    buf, out = filled_buffer(), {}
    for name, cfg in (("thesis", DQNConfig()), ("small_input", DQNConfig(net_input="small"))):
        agent = DQNAgent(cfg, uav_net_config())
        for _ in range(3):  # the heap's first growth is not what repeats
            agent.update(buf.sample(64))
        faults = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
        _, cpu = time_updates(agent, buf, n)  # 3 more untimed updates, then n timed
        faults = resource.getrusage(resource.RUSAGE_SELF).ru_minflt - faults
        out[name] = {"cpu_ms": cpu, "minor_faults_per_update": faults / (n + 3)}
    return out


def allocator_comparison(rounds: int, n: int) -> dict:
    """glibc's defaults against `keep_freed_memory`, alternated in fresh processes; medians."""
    runs: dict[str, list[dict]] = {"default": [], "keep": []}
    for _ in range(rounds):
        for setting in runs:
            cmd = [sys.executable, __file__, "--allocator-probe", setting, "--updates", str(n)]
            env = os.environ | {"OMP_NUM_THREADS": "1"}
            done = subprocess.run(cmd, capture_output=True, text=True, check=True, env=env)
            runs[setting].append(json.loads(done.stdout.strip().splitlines()[-1]))
    out: dict = {"rounds": rounds, "updates_each": n}
    for setting, probes in runs.items():
        for net in probes[0]:
            out[f"{setting}_{net}"] = {
                k: statistics.median(p[net][k] for p in probes) for k in probes[0][net]
            }
            print(f"allocator {setting:8s} {net:12s} {out[f'{setting}_{net}']}")
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--updates", type=int, default=20)
    ap.add_argument("--allocator-rounds", type=int, default=3)
    ap.add_argument("--allocator-probe", choices=("default", "keep"), help=argparse.SUPPRESS)
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "bench_update.json")
    args = ap.parse_args()
    torch.set_num_threads(1)
    if args.allocator_probe:  # a child of allocator_comparison: one JSON line
        print(json.dumps(allocator_probe(args.allocator_probe, args.updates)))
        return
    buf = filled_buffer()
    result: dict = {"threads": 1, "batch": 64, "load_average_1min": os.getloadavg()[0]}
    for algo in ("dqn", "double-dueling"):
        fast, fast_cpu = time_updates(
            DQNAgent(DQNConfig(algo=algo), uav_net_config()), buf, args.updates
        )
        plain, _ = time_updates(
            with_plain_first_conv(DQNAgent(DQNConfig(algo=algo), uav_net_config())),
            buf,
            args.updates,
        )
        result[algo] = {
            "frame_conv_ms": fast,
            "frame_conv_cpu_ms": fast_cpu,
            "plain_conv_ms": plain,
            "speedup": plain / fast,
        }
        print(
            f"{algo:15s} FrameConv2d {fast:7.1f} ms   nn.Conv2d {plain:7.1f} ms   × {plain / fast:.2f}"
        )
    result["cheaper"] = cheaper_updates(buf, args.updates)
    result["allocator"] = allocator_comparison(args.allocator_rounds, args.updates)
    # What docs/SCALING.md (bench/scaling.py) reads: DQN updates per CPU-second on CPU.
    result["updates_per_cpu_s"] = 1e3 / result["dqn"]["frame_conv_cpu_ms"]
    result["device"] = "cpu"
    result["command"] = "python bench/bench_update.py"
    args.out.write_text(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
