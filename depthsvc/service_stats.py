"""The depth service's counters and latency windows, flattened for its metrics queryable.

Thread-safe: the Zenoh callback thread counts arrivals and rejections, the batch worker
counts batches and latencies, the metrics queryable reads a snapshot.
"""

from __future__ import annotations

import threading
import time
from collections import Counter, deque

import numpy as np

from common import metric_names as M

ERROR_KINDS = ("overloaded", "bad_request", "internal")
LATENCY_WINDOW = 2048  # the most recent samples behind each p50/p99
RATE_WINDOW_S = 10.0  # requests/s is measured over this trailing window


def percentile_ms(samples: deque[float], q: float) -> float:
    """The q-th percentile (0–100) of a latency window in ms; 0.0 when empty."""
    if not samples:
        return 0.0
    return float(np.percentile(np.fromiter(samples, dtype=np.float64), q))


class ServiceStats:
    """What the depth service counts; `snapshot()` is the flat dict the metrics reply carries."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._started = time.monotonic()
        self.requests = 0
        self.replies = 0
        self.batches = 0
        self.batched_frames = 0
        self.errors: Counter[str] = Counter()
        self._arrivals: deque[float] = deque()  # monotonic arrival times, last RATE_WINDOW_S
        self._queue_ms: deque[float] = deque(maxlen=LATENCY_WINDOW)  # per request
        self._infer_ms: deque[float] = deque(maxlen=LATENCY_WINDOW)  # per batch

    def request_arrived(self) -> None:
        now = time.monotonic()
        with self._lock:
            self.requests += 1
            self._arrivals.append(now)
            self._trim(now)

    def error(self, kind: str) -> None:
        with self._lock:
            self.errors[kind] += 1

    def batch_done(self, queue_ms: list[float], infer_ms: float) -> None:
        """One forward pass over len(queue_ms) frames, each answered with a depth map."""
        with self._lock:
            self.batches += 1
            self.batched_frames += len(queue_ms)
            self.replies += len(queue_ms)
            self._queue_ms.extend(queue_ms)
            self._infer_ms.append(infer_ms)

    def snapshot(self, queue_depth: int) -> dict[str, float | int]:
        now = time.monotonic()
        with self._lock:
            self._trim(now)
            span = min(RATE_WINDOW_S, max(now - self._started, 1e-9))
            flat: dict[str, float | int] = {
                M.SVC_REQUESTS: self.requests,
                M.SVC_REQUESTS_PER_S: len(self._arrivals) / span,
                M.SVC_REPLIES: self.replies,
                M.SVC_BATCHES: self.batches,
                M.SVC_BATCH_SIZE_MEAN: self.batched_frames / self.batches if self.batches else 0.0,
                M.SVC_QUEUE_DEPTH: queue_depth,
                M.SVC_QUEUE_MS_P50: percentile_ms(self._queue_ms, 50),
                M.SVC_QUEUE_MS_P99: percentile_ms(self._queue_ms, 99),
                M.SVC_INFER_MS_P50: percentile_ms(self._infer_ms, 50),
                M.SVC_INFER_MS_P99: percentile_ms(self._infer_ms, 99),
            }
            for kind in ERROR_KINDS:
                flat[f"{M.SVC_ERRORS}/{kind}"] = self.errors[kind]
        return flat

    def _trim(self, now: float) -> None:
        while self._arrivals and self._arrivals[0] < now - RATE_WINDOW_S:
            self._arrivals.popleft()
