"""The shield's look-ahead distances, fast and exact: from every path node, full-turn
circle and straight on of the fixed look-ahead tree to the nearest of a set of points.

Measured one by one (`shield._nearest_distance`, `shield.way_out_clearances`) that is
every query against every point: 1,550 path samples and 375 ways out against about a
thousand points, most of a decision's time. But the queries never change (the tree is
the same from every pose, in the UAV's frame), so their distances are tabled once, at
the centres of a `grid_m` grid over the points' reach. Each distance is 1-Lipschitz in
the point, so a point's table row gives each distance to within the half-diagonal of a
cell: only the points whose tabled distance lies within two of those of the smallest
can be the nearest, and only they are measured, with the same arithmetic as the one-by-one
functions — so the results are the same numbers to the last bit (tests/test_shield.py
checks it against them on wall-like point sets, `bench/bench_guide.py --check` on whole
flights: the same actions). Points outside the grid are measured against every query.
About 6.5× faster than one by one on two real flights' point sets (1.9 against 12.8 ms
a decision, side by side on this shared 2-vCPU machine); the table takes 16 MB and a
third of a second to build, once a process.
"""

from __future__ import annotations

import functools
import math

import numpy as np

GRID_M = 0.1


def circle_centres(leaves: np.ndarray, radius_m: float) -> list[tuple[np.ndarray, np.ndarray]]:
    """Per side (left, right): the centres (x, y) of the full-turn circles from each leaf."""
    x, y, yaw = leaves[:, 0], leaves[:, 1], leaves[:, 2]
    c, s = np.cos(yaw), np.sin(yaw)
    return [(x - side * radius_m * s, y + side * radius_m * c) for side in (1.0, -1.0)]


def straight_distance(px, py, x, y, c, s, length_m: float):
    """Distance from points (px, py) to the segments from (x, y) along (c, s), `length_m`."""
    along = np.clip((px - x) * c + (py - y) * s, 0.0, length_m)  # nearest point on it
    return np.hypot(px - (x + along * c), py - (y + along * s))


class LookaheadDistances:
    """The look-ahead's distances to a set of points (`__call__`), from a table built once."""

    def __init__(
        self,
        nodes: np.ndarray,
        leaves: np.ndarray,
        radius_m: float,
        straight_m: float,
        extent_m: float,
        grid_m: float = GRID_M,
    ) -> None:
        self.x, self.y = nodes[:, :, 0].copy(), nodes[:, :, 1].copy()  # [nodes, samples]
        self.radius_m, self.straight_m = radius_m, straight_m
        self.circles = circle_centres(leaves, radius_m)
        x, y, yaw = leaves[:, 0], leaves[:, 1], leaves[:, 2]
        self.leaf = (x, y, np.cos(yaw), np.sin(yaw))
        self.n_nodes, self.n_leaves = len(nodes), len(leaves)
        self.extent_m, self.grid_m = extent_m, grid_m
        self.cells = math.ceil(2 * extent_m / grid_m)
        centres = -extent_m + (np.arange(self.cells) + 0.5) * grid_m
        gx, gy = (a.reshape(-1) for a in np.meshgrid(centres, centres, indexing="ij"))
        self.table = self._exact_all(gx, gy).astype(np.float32)  # [cells², queries]
        # a cell's distance is within its half-diagonal of its points' (plus float32's error)
        self.slack_m = grid_m * math.sqrt(0.5) + 1e-5

    def _exact_all(self, px: np.ndarray, py: np.ndarray, block: int = 512) -> np.ndarray:
        """[P, queries]: every query's distance to every point (the table's build)."""
        rows = []
        for k in range(0, len(px), block):
            bx, by = px[k : k + block, None], py[k : k + block, None]
            d2 = (self.x[None] - bx[:, :, None]) ** 2 + (self.y[None] - by[:, :, None]) ** 2
            cols = [np.sqrt(d2.min(axis=2))]
            cols += [np.abs(np.hypot(bx - cx, by - cy) - self.radius_m) for cx, cy in self.circles]
            cols.append(straight_distance(bx, by, *self.leaf, self.straight_m))
            rows.append(np.concatenate(cols, axis=1))
        return np.concatenate(rows)

    def _candidates(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(query, point) pairs that may hold a query's nearest point, sorted by query."""
        ij = np.floor((points + self.extent_m) / self.grid_m).astype(np.int64)
        inside = np.all((ij >= 0) & (ij < self.cells), axis=1)
        rows = np.flatnonzero(inside)
        q, p = np.zeros(0, np.int64), np.zeros(0, np.int64)
        queries = self.table.shape[1]
        if len(rows):
            approx = self.table[ij[rows, 0] * self.cells + ij[rows, 1]]  # [P, queries]
            near = approx <= approx.min(axis=0) + 2 * self.slack_m
            k, q = np.divmod(np.flatnonzero(near), queries)  # 1-D: far faster than 2-D
            p = rows[k]
        outside = np.flatnonzero(~inside)
        if len(outside):  # not tabled: measured against every query
            q = np.concatenate([q, np.repeat(np.arange(queries), len(outside))])
            p = np.concatenate([p, np.tile(outside, queries)])
        small = np.int16 if queries < 2**15 else np.int32  # int16: numpy sorts by radix
        order = np.argsort(q.astype(small), kind="stable")
        return q[order], p[order]

    def _exact(self, points: np.ndarray, q: np.ndarray, p: np.ndarray) -> np.ndarray:
        """[queries] each query's smallest distance over its (query, point) pairs, sorted by
        query, every query among them: the one-by-one functions' arithmetic."""
        first = np.flatnonzero(np.r_[True, q[1:] != q[:-1]])
        bounds = np.r_[first, len(q)]
        px, py = points[p, 0], points[p, 1]

        def group(lo: int, hi: int) -> tuple[slice, np.ndarray, np.ndarray]:
            """Queries lo..hi-1: their pairs, each pair's query - lo, each query's first pair."""
            pairs = slice(bounds[lo], bounds[hi])
            return pairs, q[pairs] - lo, first[lo:hi] - bounds[lo]

        n, m = self.n_nodes, self.n_leaves
        pairs, node, starts = group(0, n)
        d2 = (self.x[node] - px[pairs, None]) ** 2 + (self.y[node] - py[pairs, None]) ** 2
        out = [np.sqrt(np.minimum.reduceat(d2.min(axis=1), starts))]
        for side, (cx, cy) in enumerate(self.circles):
            pairs, leaf, starts = group(n + side * m, n + (side + 1) * m)
            d = np.abs(np.hypot(px[pairs] - cx[leaf], py[pairs] - cy[leaf]) - self.radius_m)
            out.append(np.minimum.reduceat(d, starts))
        pairs, leaf, starts = group(n + 2 * m, n + 3 * m)
        x, y, c, s = (v[leaf] for v in self.leaf)
        d = straight_distance(px[pairs], py[pairs], x, y, c, s, self.straight_m)
        out.append(np.minimum.reduceat(d, starts))
        return np.concatenate(out)

    def __call__(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """For N ≥ 1 points [N, 2]: ([nodes] each node's smallest sample–point distance,
        [leaves] the better full-turn circle's clearance, [leaves] the straight on's)."""
        values = self._exact(points, *self._candidates(points))
        n, m = self.n_nodes, self.n_leaves
        return (
            values[:n],
            np.maximum(values[n : n + m], values[n + m : n + 2 * m]),
            values[n + 2 * m :],
        )


@functools.lru_cache(maxsize=8)
def lookahead_distances(
    horizon_steps: int, radius_m: float, straight_m: float, extent_m: float
) -> LookaheadDistances:
    """The table for one look-ahead (built once a process: about a third of a second)."""
    from actors.avoid.shield import action_tree, leaf_poses  # shield imports this module

    nodes = np.concatenate(action_tree(horizon_steps))
    return LookaheadDistances(nodes, leaf_poses(horizon_steps), radius_m, straight_m, extent_m)
