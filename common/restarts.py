"""When a crashed child comes back, and when to give up: the restart policy that
`oda actor --count N` (actors/spawn.py) and `oda up` (common/app/supervisor.py) share.

A role (actor, depthsvc, learner, ...) may crash `max_crashes` times within a sliding
window of `window_s` seconds; one crash more and the watcher gives up (the run stops with
that role named). Ray's `max_restarts` and systemd's `StartLimitBurst` in
`StartLimitIntervalSec` are the same idea. Each restart waits an exponential backoff,
base · 2^(n-1) capped at `max_delay_s`, where n counts the child's crashes in a row that
each came less than `healthy_s` after its start: a child that crash-loops backs off, one
that ran a while before it was killed comes back after the base delay (the soak in
docs/RELIABILITY.md measured what a role-wide backoff costs). Pure bookkeeping on the
caller's clock: no processes here.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

MAX_CRASHES = 5  # default K: crashes of one role tolerated ...
WINDOW_S = 600.0  # ... within M = 10 minutes
BASE_DELAY_S = 0.5
MAX_DELAY_S = 30.0
HEALTHY_S = 30.0  # a child that ran this long before it crashed was not crash-looping


@dataclass(frozen=True)
class RestartPolicy:
    max_crashes: int = MAX_CRASHES
    window_s: float = WINDOW_S
    base_delay_s: float = BASE_DELAY_S
    max_delay_s: float = MAX_DELAY_S
    healthy_s: float = HEALTHY_S

    def __post_init__(self) -> None:
        if self.max_crashes < 0 or self.window_s <= 0 or self.base_delay_s < 0:
            raise ValueError(
                f"restart policy needs max_crashes ≥ 0, window_s > 0, base_delay_s ≥ 0: {self}"
            )


@dataclass
class CrashLog:
    """One role's crashes: how many restarts so far, whether to give up, how long to wait."""

    policy: RestartPolicy = field(default_factory=RestartPolicy)
    restarts: int = 0
    _crashes: deque[float] = field(default_factory=deque)
    _streaks: dict[str, int] = field(default_factory=dict)  # child → quick crashes in a row

    def crashed(self, now: float, child: str = "", ran_s: float = math.inf) -> float | None:
        """Record that `child` crashed at `now` after running `ran_s`: the backoff (s)
        before its restart, or None when the role crashed more than max_crashes times
        within the window (give up)."""
        p = self.policy
        self._crashes.append(now)
        while self._crashes and self._crashes[0] <= now - p.window_s:
            self._crashes.popleft()
        if len(self._crashes) > p.max_crashes:
            return None
        streak = 1 if ran_s >= p.healthy_s else self._streaks.get(child, 0) + 1
        self._streaks[child] = streak
        return min(p.base_delay_s * 2 ** (streak - 1), p.max_delay_s)

    def recent(self) -> int:
        """Crashes inside the window at the last `crashed` call."""
        return len(self._crashes)

    def describe(self) -> str:
        p = self.policy
        return f"more than {p.max_crashes} crashes in {p.window_s / 60:g} min"
