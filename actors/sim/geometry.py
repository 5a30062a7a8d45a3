"""2-D flight geometry: the UAV's arc within a control period and its clearances.

Collision is decided here, analytically, not with PyBullet contact queries: the UAV flies
at a fixed altitude, so the world is circles (columns) and thick segments (walls) in the
plane (thesis sec. 4.1 G). The path inside a step is sampled every ≤ 5 cm; a straight pass
whose closest approach undercuts the 0.5 m clearance by δ stays inside it for a chord of
2·√(2Rδ) (R = r + 0.5 m), so it is caught whenever δ > s²/(8R) ≈ 0.5 mm: nothing tunnels.
"""

from __future__ import annotations

import functools
import math

import numpy as np


def arc_samples(
    x: float, y: float, yaw: float, v: float, omega: float, dt: float, n: int
) -> np.ndarray:
    """n+1 poses along the exact unicycle arc from t = 0 to dt (constant v, ω). [n+1, 3]"""
    t = _fractions(n) * dt
    out = np.empty((n + 1, 3))
    heading = out[:, 2]
    np.multiply(t, omega, out=heading)
    heading += yaw
    if abs(omega) < 1e-9:
        out[:, 0] = x + v * math.cos(yaw) * t
        out[:, 1] = y + v * math.sin(yaw) * t
    else:
        rho = v / omega  # signed turning radius
        out[:, 0] = x + rho * (np.sin(heading) - math.sin(yaw))
        out[:, 1] = y - rho * (np.cos(heading) - math.cos(yaw))
    return out


@functools.cache
def _fractions(n: int) -> np.ndarray:
    """0, 1/n, …, 1 (cached: every step uses the same)."""
    t = np.linspace(0.0, 1.0, n + 1)
    t.flags.writeable = False
    return t


def column_clearance(points: np.ndarray, centres: np.ndarray, radii: np.ndarray) -> np.ndarray:
    """Distance from each point to the nearest column surface. points [K,2], centres [K,N,2]
    or [N,2], radii [N] → [K] (inf when there are no columns)."""
    if radii.size == 0:
        return np.full(len(points), np.inf)
    diff = points[:, None, :] - centres  # [K, N, 2]
    d = np.sqrt(diff[..., 0] ** 2 + diff[..., 1] ** 2) - radii  # [K, N]
    return d.min(axis=1)


def wall_clearance(points: np.ndarray, walls: np.ndarray) -> np.ndarray:
    """Distance from each point to the nearest wall surface. points [K,2], walls [M,5] as
    (x0, y0, x1, y1, thickness) → [K]."""
    if len(walls) == 0:
        return np.full(len(points), np.inf)
    a, b = walls[:, 0:2], walls[:, 2:4]  # [M, 2]
    ab = b - a
    ap = points[:, None, :] - a  # [K, M, 2]
    t = np.clip((ap * ab).sum(-1) / np.maximum((ab * ab).sum(-1), 1e-12), 0.0, 1.0)  # [K, M]
    ex = ap[..., 0] - t * ab[:, 0]  # point minus its closest point on the segment [K, M]
    ey = ap[..., 1] - t * ab[:, 1]
    d = np.sqrt(ex * ex + ey * ey) - walls[:, 4] / 2
    return d.min(axis=1)


def wrap_angle(a: float) -> float:
    """Angle wrapped to [−π, π)."""
    return (a + np.pi) % (2 * np.pi) - np.pi
