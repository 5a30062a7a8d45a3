"""Replicas as real `oda depthsvc` processes: SIGKILL one under load, then restart the service.

Four client threads (actors) loop on depth requests throughout. Killing one of two
replicas must cost no client an error (they fail over within one timeout); killing the
last must give each a clear DepthUnavailable, never a hang; a restarted replica must be
found again by liveliness and serve everyone.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest
from waiting import wait_for

from common.depth_client import DepthClient, DepthClientConfig, DepthUnavailable
from depthsvc.checkpoint import DepthMeta, save_model
from depthsvc.networks import DepthNet, DepthNetConfig
from depthsvc.predictor import DepthPredictor
from tests.depthsvc_support import loopback_sessions

RUN = "t-failover"
REPO = Path(__file__).resolve().parent.parent
TIMEOUT_S = 1.0  # one attempt; a failover costs at most this
N_ACTORS = 4


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A tiny real depth checkpoint (random weights, fixed seed), as `oda depth train` writes."""
    import torch

    torch.manual_seed(0)
    config = DepthNetConfig(width=0.125)
    path = tmp_path_factory.mktemp("ckpt") / "tiny.safetensors"
    save_model(path, DepthNet(config).eval(), DepthMeta(net=config, version="tiny-ckpt"))
    return path


def start_replica(name: str, endpoint: str, checkpoint: Path, logs: Path) -> subprocess.Popen:
    argv = [sys.executable, "-m", "common.app.cli", "depthsvc", "--run", RUN, "--replica", name]
    argv += ["--checkpoint", str(checkpoint), "--connect", endpoint, "--max-delay-ms", "2"]
    log = (logs / f"{name}-{time.monotonic_ns()}.log").open("w")
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    return subprocess.Popen(argv, cwd=REPO, stdout=log, stderr=subprocess.STDOUT, env=env)


@dataclass
class Actor:
    """One looping client: what it got, and when."""

    client: DepthClient
    frame: np.ndarray
    expected: np.ndarray
    ok: list[tuple[float, str]] = field(default_factory=list)  # (time, replica)
    unavailable: list[float] = field(default_factory=list)
    wrong: int = 0
    longest_s: float = 0.0
    crashed: BaseException | None = None

    def fly(self, stop: threading.Event) -> None:
        while not stop.is_set():
            t0 = time.monotonic()
            try:
                result = self.client.depth(self.frame)
                self.ok.append((time.monotonic(), result.replica))
                if not np.allclose(result.depth, self.expected, rtol=1e-4):
                    self.wrong += 1
            except DepthUnavailable:
                self.unavailable.append(time.monotonic())
            except BaseException as exc:
                self.crashed = exc
                return
            self.longest_s = max(self.longest_s, time.monotonic() - t0)

    def successes_since(self, t: float) -> int:
        return sum(1 for when, _ in self.ok if when > t)


def test_kill_one_replica_under_load_then_restart_the_service(
    checkpoint: Path, tmp_path: Path
) -> None:
    local = DepthPredictor.load(checkpoint, torch_threads=1)
    rng = np.random.default_rng(0)
    frames = rng.integers(0, 256, (N_ACTORS, 120, 160, 3), dtype=np.uint8)
    expected = local.predict(frames)  # [A, 120, 160]
    procs: dict[str, subprocess.Popen] = {}
    stop = threading.Event()
    with loopback_sessions(2) as (endpoint, sessions):
        for name in ("a", "b"):
            procs[name] = start_replica(name, endpoint, checkpoint, tmp_path)
        config = DepthClientConfig(run=RUN, timeout_s=TIMEOUT_S, discovery_timeout_s=0.5)
        actors = [
            Actor(DepthClient(sessions[i % 2], f"actor-{i}", config), frames[i], expected[i])
            for i in range(N_ACTORS)
        ]
        threads = [threading.Thread(target=a.fly, args=(stop,)) for a in actors]
        try:
            wait_for(lambda: all(len(a.client.replicas()) == 2 for a in actors), 40, "2 replicas")
            for t in threads:
                t.start()
            wait_for(lambda: all(a.successes_since(0) >= 3 for a in actors), 20, "first replies")
            assert {r for a in actors for _, r in a.ok} == {"a", "b"}  # actors spread

            killed_at = time.monotonic()
            procs["a"].send_signal(signal.SIGKILL)
            settled = killed_at + 0.5  # a reply a sent just before its death may still land
            wait_for(lambda: all(a.successes_since(settled) >= 3 for a in actors), 20, "b")
            for a in actors:
                assert not [t for t in a.unavailable if t > killed_at]  # b answered throughout
                assert {r for t, r in a.ok if t > settled} == {"b"}

            down_at = time.monotonic()
            procs["b"].send_signal(signal.SIGKILL)
            wait_for(lambda: all(a.unavailable and a.unavailable[-1] > down_at for a in actors),
                       20, "clear errors with no replica")  # fmt: skip

            restarted_at = time.monotonic()
            procs["a2"] = start_replica("a", endpoint, checkpoint, tmp_path)
            wait_for(lambda: all(a.successes_since(restarted_at) >= 3 for a in actors), 40,
                       "the restarted replica")  # fmt: skip
        finally:
            stop.set()
            for t in threads:
                t.join(10)
            for p in procs.values():
                p.kill()
                p.wait(10)
            for a in actors:
                a.client.close()
    assert not any(t.is_alive() for t in threads), "a client hung"
    for a in actors:
        assert a.crashed is None, a.crashed
        assert a.wrong == 0  # every depth map was this actor's own frame's
        # one failed attempt plus one answered: never stuck beyond the timeouts
        assert a.longest_s < 2 * TIMEOUT_S + config.discovery_timeout_s + 1.0
