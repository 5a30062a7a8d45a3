"""What people look at while a run goes: `oda up`'s live row and `oda metrics`' table.

Both read the components' metrics queryables (common/metrics.py). `summarize` folds them
(and the episode log's tally) into one row: episodes, success rate, env steps/s summed
over actors, updates/s, replay fill, policy version, ε. `metrics_table` shows every
component's metrics side by side: one column per component, one row per metric.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Iterable
from dataclasses import dataclass, field

from rich import box
from rich.table import Table

from common.metrics import ComponentMetrics


@dataclass
class EpisodeTally:
    """The episode summaries seen so far (from the episodes subscriber)."""

    count: int = 0
    recent: deque = field(default_factory=lambda: deque(maxlen=100))  # (return, success)

    def add(self, ret: float, success: bool) -> None:
        self.count += 1
        self.recent.append((ret, success))

    def success_rate(self) -> float | None:
        return sum(s for _, s in self.recent) / len(self.recent) if self.recent else None

    def mean_return(self) -> float | None:
        return sum(r for r, _ in self.recent) / len(self.recent) if self.recent else None


def _first(values: dict, *names: str):
    for n in names:
        if values.get(n) is not None:
            return values[n]
    return None


def summarize(components: Iterable[ComponentMetrics], tally: EpisodeTally) -> dict:
    """One row of progress from every component's metrics and the episode tally."""
    comps = list(components)
    actors = [c.values for c in comps if c.role == "actor"]
    learner = next((c.values for c in comps if c.role == "learner"), {})
    eps = [a["epsilon"] for a in actors if isinstance(a.get("epsilon"), (int, float))]
    return {
        "episodes": tally.count,
        "success_rate": tally.success_rate(),
        "mean_return": tally.mean_return(),
        "actors": len(actors),
        "env_steps_per_s": sum(float(a.get("env_steps_per_s") or 0.0) for a in actors),
        "env_steps": sum(int(a.get("env_steps") or 0) for a in actors),
        "updates_per_s": _first(learner, "updates_per_s"),
        "updates": _first(learner, "updates"),
        "replay_fill": _first(learner, "replay_fill", "replay_size"),
        "policy_version": _first(learner, "policy_version", "weights_version", "version"),
        "epsilon": (sum(eps) / len(eps)) if eps else None,
        "loss": _first(learner, "loss"),
    }


def fmt(value: object) -> str:
    """A metric for a table cell: floats to 3 significant digits, None as '–'."""
    if value is None:
        return "–"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        return f"{value:,.0f}" if abs(value) >= 100 else f"{value:.3g}"
    if isinstance(value, int):
        return f"{value:,}"
    return str(value)


# (key, short label): short enough that the row fits an 80-column terminal.
PROGRESS_COLUMNS = (
    ("episodes", "episodes"),
    ("success_rate", "success"),
    ("mean_return", "return"),
    ("actors", "actors"),
    ("env_steps_per_s", "steps/s"),
    ("updates_per_s", "upd/s"),
    ("replay_fill", "replay"),
    ("policy_version", "version"),
    ("epsilon", "ε"),
    ("loss", "loss"),
)
PERCENT = ("success_rate", "replay_fill")


def progress_table(row: dict, title: str) -> Table:
    """The live row of `oda up`; success and return are over the last 100 episodes."""
    table = Table(
        title=title,
        title_justify="left",
        caption="success, return: last 100 episodes",
        box=box.SIMPLE_HEAD,
        pad_edge=False,
        collapse_padding=True,
    )
    for _, label in PROGRESS_COLUMNS:
        table.add_column(label, justify="right", no_wrap=True, min_width=len(label))
    cells = []
    for key, _ in PROGRESS_COLUMNS:
        v = row.get(key)
        cells.append(f"{100 * v:.0f}%" if key in PERCENT and v is not None else fmt(v))
    table.add_row(*cells)
    return table


def flatten(values: dict, prefix: str = "") -> dict:
    """{"a": {"b": 1}} → {"a/b": 1}: nested counters (rejected by reason) as flat rows."""
    out = {}
    for k, v in values.items():
        if isinstance(v, dict):
            out |= flatten(v, f"{prefix}{k}/")
        else:
            out[f"{prefix}{k}"] = v
    return out


def metrics_table(components: Iterable[ComponentMetrics], title: str) -> Table:
    """Every component's metrics as one table: a column per component, a row per metric."""
    comps = list(components)
    skip = ("role", "id", "time")  # already the column header; the reply time is noise
    flat = [flatten({k: v for k, v in c.values.items() if k not in skip}) for c in comps]
    names = sorted({k for f in flat for k in f})
    table = Table(title=title, title_justify="left")
    table.add_column("metric")
    for c in comps:
        table.add_column(f"{c.role}/{c.ident}", justify="right")
    for name in names:
        table.add_row(name, *(fmt(f.get(name)) for f in flat))
    return table
