"""2-D flight geometry: the UAV's arc within a control period and its clearances.

Collision is decided here, analytically, not with PyBullet contact queries: the UAV flies
at a fixed altitude, so the world is circles (columns) and thick segments (walls) in the
plane (thesis sec. 4.1 G). The path inside a step is sampled every ≤ 5 cm; a straight pass
whose closest approach undercuts the 0.5 m clearance by δ stays inside it for a chord of
2·√(2Rδ) (R = r + 0.5 m), so it is caught whenever δ > s²/(8R) ≈ 0.5 mm: nothing tunnels.
"""

from __future__ import annotations

import numpy as np


def arc_samples(
    x: float, y: float, yaw: float, v: float, omega: float, dt: float, n: int
) -> np.ndarray:
    """n+1 poses along the exact unicycle arc from t = 0 to dt (constant v, ω). [n+1, 3]"""
    t = np.linspace(0.0, dt, n + 1)
    heading = yaw + omega * t
    if abs(omega) < 1e-9:
        xs, ys = x + v * t * np.cos(yaw), y + v * t * np.sin(yaw)
    else:
        rho = v / omega  # signed turning radius
        xs = x + rho * (np.sin(heading) - np.sin(yaw))
        ys = y - rho * (np.cos(heading) - np.cos(yaw))
    return np.stack([xs, ys, heading], axis=1)


def column_clearance(points: np.ndarray, centres: np.ndarray, radii: np.ndarray) -> np.ndarray:
    """Distance from each point to the nearest column surface. points [K,2], centres [K,N,2]
    or [N,2], radii [N] → [K] (inf when there are no columns)."""
    if radii.size == 0:
        return np.full(len(points), np.inf)
    d = np.linalg.norm(points[:, None, :] - centres, axis=-1) - radii  # [K, N]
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
    closest = a + t[..., None] * ab
    d = np.linalg.norm(points[:, None, :] - closest, axis=-1) - walls[:, 4] / 2
    return d.min(axis=1)


def wrap_angle(a: float) -> float:
    """Angle wrapped to [−π, π)."""
    return (a + np.pi) % (2 * np.pi) - np.pi
