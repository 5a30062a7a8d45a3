"""The `svc` depth source: the full monocular pipeline through the depth service.

RGB observation → depth service (common/depth_client.py, no torch) → metric depth →
`common.depth_codec.quantize` → the actor's 4-frame stack → Q-network. The env runs in
`obs_mode="rgb"`; the simulator's depth is never read. Importing this module registers
"svc" with actors/depth_source.py.

While no replica answers (a restart, say) the source keeps asking, so the actor pauses
and resumes on its own; past `outage_s` of continuous silence it raises
`DepthUnavailable`, a clear error rather than a hang.
"""

from __future__ import annotations

import time
from collections import deque
from typing import Any

import numpy as np
import zenoh

from actors.depth_source import register_source
from common.depth_client import DepthClient, DepthClientConfig, DepthUnavailable
from common.depth_codec import quantize

RETRY_PAUSE_S = 0.05  # between rounds when every replica refused (overloaded)
RTT_WINDOW = 256


class ServiceDepth:
    """Depth frames from the depth service for one actor."""

    name = "svc"
    obs_mode = "rgb"

    def __init__(
        self,
        session: zenoh.Session,
        run: str,
        actor: str,
        timeout_s: float = 2.0,
        outage_s: float = 60.0,
        discovery_timeout_s: float = 2.0,
        **_: Any,
    ) -> None:
        config = DepthClientConfig(run, timeout_s, discovery_timeout_s)
        self.client = DepthClient(session, actor, config)
        self.outage_s = outage_s
        self.requests = 0
        self.failed_rounds = 0  # rounds in which no replica answered
        self.outages = 0
        self.model_version = ""
        self._rtt_ms: deque[float] = deque(maxlen=RTT_WINDOW)

    def frame(self, obs: Any, info: dict) -> tuple[np.ndarray, np.ndarray]:
        """(uint8 inverse-depth frame [120, 160], goal [4]) for this step's RGB observation."""
        goal = np.asarray(obs["goal"], dtype=np.float32)
        result = self._ask(np.asarray(obs["rgb"], dtype=np.uint8))
        self._rtt_ms.append(result.round_trip_ms)
        self.model_version = result.model_version
        return quantize(result.depth), goal

    def _ask(self, rgb: np.ndarray):
        self.requests += 1
        first_failure: float | None = None
        while True:
            try:
                return self.client.depth(rgb)
            except DepthUnavailable:
                now = time.monotonic()
                if first_failure is None:
                    first_failure = now
                    self.outages += 1
                self.failed_rounds += 1
                if now - first_failure > self.outage_s:
                    raise
                time.sleep(RETRY_PAUSE_S)  # a back-off, not a synchronisation

    def snapshot(self) -> dict:
        rtt = np.fromiter(self._rtt_ms, dtype=np.float64)
        return {
            "depth_requests": self.requests,
            "depth_failed_rounds": self.failed_rounds,
            "depth_outages": self.outages,
            "depth_model_version": self.model_version,
            "depth_rtt_ms_p50": float(np.percentile(rtt, 50)) if rtt.size else None,
            "depth_rtt_ms_p99": float(np.percentile(rtt, 99)) if rtt.size else None,
        }

    def close(self) -> None:
        self.client.close()


register_source("svc", lambda **kwargs: ServiceDepth(**kwargs))
