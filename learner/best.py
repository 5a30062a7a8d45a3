"""Keep the weights of the best training window: `runs/<run>/best.safetensors`.

A run's returns wander after they peak (docs/HISTORY.md: Double and Dueling fell back),
so the newest checkpoint need not be the best policy. After each episode summary the
learner offers the episode to the keeper, which scores the last `window` episodes: by
their success rate (`by="success"`, oda/UavNav-v0), or by their mean return
(`by="return"`: envs without a success flag, e.g. CartPole-v1, where every success rate
is 0 and the window of update 0 would be kept for ever). When the window beats every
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
SUCCESS, RETURN = "success", "return"  # what a window is scored by
META_KEY = {SUCCESS: "window_success", RETURN: "window_return"}  # in the file's metadata
NO_BAR = {SUCCESS: -1.0, RETURN: float("-inf")}  # below any window's score


class BestKeeper:
    """Decides when a window of episodes is the best so far and writes the weights."""

    def __init__(self, run_dir: Path, window: int = 100, by: str = SUCCESS) -> None:
        if window < 1:
            raise ValueError(f"window must be ≥ 1 episode, got {window}")
        if by not in META_KEY:
            raise ValueError(f"by must be {SUCCESS!r} or {RETURN!r}, got {by!r}")
        self.path = Path(run_dir) / BEST_FILE
        self.window, self.by = window, by
        self.meta_key = META_KEY[by]
        self._recent: deque[float] = deque(maxlen=window)
        self.best = self._earlier_best()
        self.saved = 0
        self.last_error: str | None = None  # the learner's last failed save, for metrics

    def _earlier_best(self) -> float:
        """The bar an earlier best file of this run set (scored the same way), else none."""
        try:
            earlier = read_metadata(self.path.read_bytes()).get(self.meta_key)
            return NO_BAR[self.by] if earlier is None else float(earlier)
        except (OSError, ValueError):
            return NO_BAR[self.by]

    @property
    def has_best(self) -> bool:
        return self.best > NO_BAR[self.by]

    def offer(self, success: bool, ret: float = 0.0) -> float | None:
        """Note one episode; the window's score (success rate or mean return) when it is a
        new best, else None."""
        self._recent.append(float(ret) if self.by == RETURN else 1.0 if success else 0.0)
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


def best_by_env(env_id: str) -> str:
    """Success on oda's envs (their episodes say whether the goal was reached), mean
    return on any other Gymnasium env (the actors report no success there)."""
    return SUCCESS if env_id.startswith("oda/") else RETURN
