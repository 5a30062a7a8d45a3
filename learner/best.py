"""Keep the weights of the best training window: `runs/<run>/best.safetensors`.

A run's returns wander after they peak (docs/HISTORY.md: Double and Dueling fell back),
so the newest checkpoint need not be the best policy. After each episode summary the
learner offers the success rate of the last `window` episodes; when it beats every
earlier full window of this run, the online weights are written (atomically, with the
window's figures in the metadata) so that `oda eval runs/<run>/best.safetensors` flies
them. The choice uses training episodes only (ε-greedy, training scene), never the
validation seeds. A resumed run keeps the bar of its earlier best file.
"""

from __future__ import annotations

import os
from collections import deque
from pathlib import Path

from common.weights import read_metadata

BEST_FILE = "best.safetensors"


class BestKeeper:
    """Decides when a window of episodes is the best so far and writes the weights."""

    def __init__(self, run_dir: Path, window: int = 100) -> None:
        if window < 1:
            raise ValueError(f"window must be ≥ 1 episode, got {window}")
        self.path = Path(run_dir) / BEST_FILE
        self.window = window
        self._recent: deque[float] = deque(maxlen=window)
        self.best = self._earlier_best()
        self.saved = 0
        self.last_error: str | None = None  # the learner's last failed save, for metrics

    def _earlier_best(self) -> float:
        try:
            return float(read_metadata(self.path.read_bytes()).get("window_success", "-1"))
        except (OSError, ValueError):
            return -1.0

    def offer(self, success: bool) -> float | None:
        """Note one episode; the window's success rate when it is a new best, else None."""
        self._recent.append(1.0 if success else 0.0)
        if len(self._recent) < self.window:
            return None
        rate = sum(self._recent) / self.window
        if rate <= self.best:
            return None
        self.best = rate
        return rate

    def save(self, weights: bytes) -> Path:
        """Write safetensors bytes (metadata already in them) atomically over the file."""
        tmp = self.path.with_suffix(".tmp")
        tmp.write_bytes(weights)
        os.replace(tmp, self.path)
        self.saved += 1
        return self.path
