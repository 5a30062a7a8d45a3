"""The learner's metrics: counters, rates and recent-episode windows.

The learner thread updates these; `publish()` (also on the learner thread, a few times a
second) freezes a flat dict that the metrics queryable returns from Zenoh's thread, so a
query never reads half-updated state and never waits for the learner.
"""

from __future__ import annotations

import time
from collections import deque
from dataclasses import dataclass, field

from common import metric_names as M


@dataclass
class Rate:
    """Events per second over a sliding window of about `window_s`."""

    window_s: float = 5.0
    _marks: deque = field(default_factory=lambda: deque(maxlen=64))

    def per_s(self, count: int, now: float) -> float:
        self._marks.append((now, count))
        while len(self._marks) > 2 and now - self._marks[0][0] > self.window_s:
            self._marks.popleft()
        t0, c0 = self._marks[0]
        return (count - c0) / (now - t0) if now > t0 else 0.0


@dataclass
class LearnerStats:
    """Everything `oda metrics` shows for the learner (keys documented in docs/LEARNER.md)."""

    updates: int = 0
    inserted: int = 0  # transitions ever inserted (the global step; drives ε)
    chunks: int = 0
    duplicates: int = 0
    episodes: int = 0
    teacher_episodes: int = 0  # flown by a teacher (demonstrations): not in the charts
    rejected: dict[str, int] = field(default_factory=dict)
    losses: deque = field(default_factory=lambda: deque(maxlen=100))
    mean_qs: deque = field(default_factory=lambda: deque(maxlen=100))
    lags: deque = field(default_factory=lambda: deque(maxlen=200))
    returns: deque = field(default_factory=lambda: deque(maxlen=100))
    successes: deque = field(default_factory=lambda: deque(maxlen=100))
    events: dict[str, int] = field(default_factory=dict)
    ingest_s: float = 0.0  # learner-thread seconds draining the inbox (decode, stage, ack)
    train_s: float = 0.0  # learner-thread seconds in train slices
    deferred: int = 0  # updates that did not fit their slice and waited for the next
    update_s_mean: float = 0.0  # running mean of one update's wall time
    _update_rate: Rate = field(default_factory=Rate)
    _insert_rate: Rate = field(default_factory=Rate)
    frozen: dict = field(default_factory=dict)

    def note_update_s(self, seconds: float, alpha: float = 0.2) -> None:
        """Exponential running mean of an update's cost (the first sample sets it)."""
        m = self.update_s_mean
        self.update_s_mean = seconds if m == 0.0 else (1 - alpha) * m + alpha * seconds

    def reject(self, reason: str) -> None:
        self.rejected[reason] = self.rejected.get(reason, 0) + 1

    def episode(self, ret: float, success: bool, event: str) -> None:
        self.episodes += 1
        self.returns.append(ret)
        self.successes.append(1.0 if success else 0.0)
        self.events[event] = self.events.get(event, 0) + 1

    def publish(self, extra: dict) -> dict:
        """Freeze a flat metrics dict (learner thread) with `extra` (keyed by
        common/metric_names.py, as all of it is); `frozen` is what queries return."""
        now = time.monotonic()

        def mean(xs: deque) -> float | None:
            return sum(xs) / len(xs) if xs else None

        snap = {
            M.UPDATES: self.updates,
            M.UPDATES_PER_S: self._update_rate.per_s(self.updates, now),
            M.INSERTS: self.inserted,
            M.INSERTS_PER_S: self._insert_rate.per_s(self.inserted, now),
            M.TD_LOSS: mean(self.losses),
            M.Q_VALUES: mean(self.mean_qs),
            M.CHUNKS_RECEIVED: self.chunks,
            M.DUPLICATES: self.duplicates,
            M.INGEST_S: round(self.ingest_s, 3),
            M.TRAIN_S: round(self.train_s, 3),
            M.UPDATES_DEFERRED: self.deferred,
            M.UPDATE_MS: round(1000 * self.update_s_mean, 3),
            M.POLICY_LAG: mean(self.lags),
            M.EPISODES: self.episodes,
            M.TEACHER_EPISODES: self.teacher_episodes,
            M.EPISODIC_RETURN: mean(self.returns),
            M.SUCCESS_RATE: mean(self.successes),
            **M.by(M.REJECTED, self.rejected),
            **M.by(M.EVENTS, self.events),
        }
        snap.update(extra)
        self.frozen = snap
        return snap
