"""A stack of the last k frames, oldest → newest (thesis sec. 4.1 F.i: t−3, t−2, t−1, t).

For actors whose depth comes from elsewhere than the env's own stack (the depth service):
`reset(frame)` fills the stack with the first frame repeated k times, exactly like the
env's own observation at reset; `push(frame)` drops the oldest and appends the newest.
"""

from __future__ import annotations

import numpy as np


class FrameStack:
    def __init__(self, k: int = 4) -> None:
        if k < 1:
            raise ValueError(f"frame stack depth must be ≥ 1, got {k}")
        self.k = k
        self._frames: np.ndarray | None = None  # [k, *frame_shape]

    def reset(self, frame: np.ndarray) -> np.ndarray:
        """Start a new episode: the first frame repeated k times. Returns the stack."""
        f = np.asarray(frame)
        self._frames = np.repeat(f[None], self.k, axis=0)
        return self.stack()

    def push(self, frame: np.ndarray) -> np.ndarray:
        """Append the newest frame, drop the oldest. Returns the stack."""
        if self._frames is None:
            raise RuntimeError("FrameStack.push before reset")
        f = np.asarray(frame, dtype=self._frames.dtype)
        if f.shape != self._frames.shape[1:]:
            raise ValueError(f"frame shape {f.shape} != {self._frames.shape[1:]}")
        self._frames = np.concatenate([self._frames[1:], f[None]], axis=0)
        return self.stack()

    def stack(self) -> np.ndarray:
        """The current stack [k, *frame_shape], oldest first (a copy: safe to keep)."""
        if self._frames is None:
            raise RuntimeError("FrameStack.stack before reset")
        return self._frames.copy()
