"""The `svc` depth source: the full monocular pipeline through the depth service.

RGB observation → (JPEG, `jpeg_quality`; 0: raw) → depth service (common/depth_client.py,
no torch) → the depth as the uint8 code of `common.depth_codec` (quantised by the service:
19.2 KB a reply instead of 76.8 KB of float32 metres, the same bytes the actor made itself
before) → the actor's 4-frame stack → Q-network. The env runs in
`obs_mode="rgb"`; the simulator's depth is never read. The validation flights use the same
source (actors/eval/depth.py).

While no replica answers (a restart, say) the source keeps asking, so the actor pauses
and resumes on its own; past `outage_s` of continuous silence it raises
`DepthUnavailable`, a clear error rather than a hang. The actor's stop event ends the
wait at once (`SourceStopped`): a stopped actor loses only the step it was asking for.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from typing import Any

import numpy as np
import zenoh

from actors.depth_source import SourceStopped
from common import metric_names as M
from common.depth_client import DepthClient, DepthClientConfig, DepthUnavailable
from common.image_codec import DEFAULT_JPEG_QUALITY

RETRY_PAUSE_S = 0.05  # between rounds when every replica refused (overloaded)
RTT_WINDOW = 256
STOP_POLL_S = 0.1  # the longest a round waits for a replica to appear: how soon a stop is seen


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
        stop: threading.Event | None = None,
        jpeg_quality: int = DEFAULT_JPEG_QUALITY,
        **_: Any,
    ) -> None:
        # Rounds wait for discovery in short slices: the outage limit bounds the total wait,
        # and the stop event is looked at between rounds.
        discovery_s = min(discovery_timeout_s, STOP_POLL_S)
        config = DepthClientConfig(
            run, timeout_s, discovery_s, jpeg_quality=jpeg_quality or None, reply_dtype="uint8"
        )
        self.client = DepthClient(session, actor, config)
        self.outage_s = outage_s
        self.stop = stop or threading.Event()
        self.requests = 0
        self.failed_rounds = 0  # rounds in which no replica answered
        self.outages = 0
        self.model_version = ""
        self.round_trip_ms: deque[float] = deque(maxlen=RTT_WINDOW)  # the latest requests

    def frame(self, obs: Any, info: dict) -> tuple[np.ndarray, np.ndarray]:
        """(uint8 inverse-depth frame [120, 160], goal [4]) for this step's RGB observation."""
        return self.frames([(obs, info)])[0]

    def frames(self, steps: list[tuple[Any, dict]]) -> list[tuple[np.ndarray, np.ndarray]]:
        """`frame` for each env of a vectorised actor: one round of concurrent queries."""
        rgbs = [np.asarray(obs["rgb"], dtype=np.uint8) for obs, _ in steps]
        out = []
        for (obs, _), result in zip(steps, self._ask(rgbs), strict=True):
            self.round_trip_ms.append(result.round_trip_ms)
            self.model_version = result.model_version
            out.append((result.code, np.asarray(obs["goal"], dtype=np.float32)))
        return out

    def _ask(self, rgbs: list[np.ndarray]) -> list:
        self.requests += len(rgbs)
        first_failure: float | None = None
        while True:
            try:
                if len(rgbs) == 1:
                    return [self.client.depth(rgbs[0])]
                return self.client.depth_many(rgbs)
            except DepthUnavailable as exc:
                now = time.monotonic()
                if first_failure is None:
                    first_failure = now
                    self.outages += 1
                self.failed_rounds += 1
                if now - first_failure > self.outage_s:
                    raise DepthUnavailable(f"{exc}; gave up after {self.outage_s:g} s") from None
                if self.stop.wait(RETRY_PAUSE_S):  # a back-off that a stop cuts short
                    raise SourceStopped(f"stopped during a depth outage ({exc})") from None

    def snapshot(self) -> dict:
        rtt = np.fromiter(self.round_trip_ms, dtype=np.float64)
        return {
            M.DEPTH_REQUESTS: self.requests,
            M.DEPTH_FAILED_ROUNDS: self.failed_rounds,
            M.DEPTH_OUTAGES: self.outages,
            M.DEPTH_MODEL_VERSION: self.model_version,
            M.DEPTH_RTT_MS_P50: float(np.percentile(rtt, 50)) if rtt.size else None,
            M.DEPTH_RTT_MS_P99: float(np.percentile(rtt, 99)) if rtt.size else None,
        }

    def close(self) -> None:
        self.client.close()
