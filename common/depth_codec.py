"""Depth frames as uint8 inverse depth: the one quantisation every oda part shares.

A metric depth d (metres) is stored as q = round(255 · (1/d − 1/D_MAX) / (1/D_MIN − 1/D_MAX)).
Inverse depth keeps the near range, where collisions happen, finely resolved (≈4 mm per
step at 0.5 m) and the far range coarse (≈6 m per step at 20 m). 255 is D_MIN (or
closer), 0 is D_MAX (or farther). The env's observation, the experience messages, the
replay buffer and the Q-network input all use these bytes; the depth service returns
float32 metres, or (what actors ask for) these bytes, quantised by the service itself.
"""

from __future__ import annotations

import numpy as np

DEPTH_MIN_M = 0.2
DEPTH_MAX_M = 40.0
_INV_MIN = 1.0 / DEPTH_MAX_M
_INV_SPAN = 1.0 / DEPTH_MIN_M - 1.0 / DEPTH_MAX_M


def quantize(depth_m: np.ndarray) -> np.ndarray:
    """Metric depth (any shape, metres) → uint8 inverse depth. NaN or ≤0 counts as D_MIN."""
    d = np.nan_to_num(np.asarray(depth_m, dtype=np.float32), nan=DEPTH_MIN_M)
    d = np.clip(d, DEPTH_MIN_M, DEPTH_MAX_M)
    q = (1.0 / d - _INV_MIN) * (255.0 / _INV_SPAN)
    return np.rint(q).astype(np.uint8)


def dequantize(q: np.ndarray) -> np.ndarray:
    """uint8 inverse depth → metric depth in metres (float32), the inverse of `quantize`."""
    inv = np.asarray(q, dtype=np.float32) * (_INV_SPAN / 255.0) + _INV_MIN
    return (1.0 / inv).astype(np.float32)
