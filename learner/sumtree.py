"""A sum tree for proportional prioritized replay (Schaul et al. 2016, sec. 3.3, app. B.2.1).

Leaves hold the priorities p_i^α of `capacity` slots; every inner node holds the sum of
its two children, so the root is Σ_k p_k^α. Sampling slot i with probability
P(i) = p_i^α / Σ_k p_k^α is one descent from the root per query, O(log N); so is an
update. Both are vectorised over a batch of queries or slots with numpy: one array
operation per tree level, never a Python loop over items.

Layout: an array of 2·L nodes (L = capacity rounded up to a power of two); node 1 is the
root, node j has children 2j and 2j+1, leaf of slot i is node L + i; node 0 is unused.
Inner sums are recomputed from the children on every update (never adjusted by deltas),
so no floating-point drift accumulates however many updates are made.
"""

from __future__ import annotations

import numpy as np


class SumTree:
    """Priorities of `capacity` slots with O(log N) vectorised update and prefix-sum find."""

    def __init__(self, capacity: int) -> None:
        if capacity < 1:
            raise ValueError("a sum tree needs at least one slot")
        self.capacity = capacity
        self.leaves = 1 << max(0, (capacity - 1).bit_length())  # L, a power of two ≥ capacity
        self.depth = self.leaves.bit_length() - 1  # levels below the root
        self.nodes = np.zeros(2 * self.leaves, dtype=np.float64)  # [2L]

    @property
    def total(self) -> float:
        """Σ_k p_k^α: the root."""
        return float(self.nodes[1])

    def get(self, slots: np.ndarray) -> np.ndarray:
        """The stored values of `slots` [n] → [n]."""
        return self.nodes[self.leaves + np.asarray(slots, dtype=np.int64)]

    def update(self, slots: np.ndarray, values: np.ndarray) -> None:
        """Set leaf `slots[j]` to `values[j]` (the last wins for a repeated slot) and
        recompute the sums above them, level by level."""
        slots = np.asarray(slots, dtype=np.int64)
        if len(slots) == 0:
            return
        values = np.asarray(values, dtype=np.float64)
        if (values < 0).any() or not np.isfinite(values).all():
            raise ValueError("priorities must be finite and ≥ 0")
        node = self.leaves + slots
        self.nodes[node] = values
        for _ in range(self.depth):  # a parent met twice is written twice with the same sum
            node = node >> 1
            self.nodes[node] = self.nodes[2 * node] + self.nodes[2 * node + 1]

    def update_range(self, start: int, values: np.ndarray) -> None:
        """Set slots start … start + len(values) − 1 (contiguous, as one chunk's records
        are): the same as `update`, with slices instead of index arrays (≈3× faster)."""
        values = np.asarray(values, dtype=np.float64)
        if len(values) == 0:
            return
        if (values < 0).any() or not np.isfinite(values).all():
            raise ValueError("priorities must be finite and ≥ 0")
        lo = self.leaves + start
        hi = lo + len(values)  # exclusive
        self.nodes[lo:hi] = values
        for _ in range(self.depth):
            lo, hi = lo >> 1, ((hi - 1) >> 1) + 1
            self.nodes[lo:hi] = (
                self.nodes[2 * lo : 2 * hi : 2] + self.nodes[2 * lo + 1 : 2 * hi : 2]
            )

    def find(self, prefix: np.ndarray) -> np.ndarray:
        """For each prefix sum u in [0, total), the slot i with Σ_{k<i} v_k ≤ u < Σ_{k≤i} v_k
        ([n] → [n] int64). A u at or past the total is clamped into the last non-empty slot."""
        u = np.minimum(np.asarray(prefix, dtype=np.float64), np.nextafter(self.total, 0.0))
        node = np.ones(len(u), dtype=np.int64)
        for _ in range(self.depth):
            left = 2 * node
            left_sum = self.nodes[left]
            right = u >= left_sum
            u = np.where(right, u - left_sum, u)
            node = left + right
        return node - self.leaves

    def stratified(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """n slots drawn ∝ value, one uniform draw in each of n equal segments of the total
        (the paper's stratified sampling, app. B.2.1)."""
        seg = self.total / n
        return self.find((np.arange(n) + rng.random(n)) * seg)
