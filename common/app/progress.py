"""What people look at while a run goes: `oda up`'s live row and `oda metrics`' table.

Both read the components' metrics queryables (common/metrics.py). `summarize` folds them
(and the episode log's tally) into one row: episodes, success rate, env steps/s summed
over actors, updates/s, replay fill, policy version, ε, the supervisors' restarts, and, when a depth service runs
(`oda/<run>/metrics/depthsvc/*`), its requests/s, mean batch size and p99 latency. The
row is keyed by the metric names (common/metric_names.py) it shows. `metrics_table` shows
every component's metrics side by side: one column per component, one row per metric,
grouped by namespace (identity, `charts/`, `losses/`, `perf/`, ...).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Iterable
from dataclasses import dataclass, field

from rich import box
from rich.console import Group, RenderableType
from rich.table import Table

from common import metric_names as M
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


def summarize(components: Iterable[ComponentMetrics], tally: EpisodeTally) -> dict:
    """One row of progress from every component's metrics and the episode tally."""
    comps = list(components)
    actors = [c.values for c in comps if c.role == "actor"]
    learner = next((c.values for c in comps if c.role == "learner"), {})
    eps = [a[M.EPSILON] for a in actors if isinstance(a.get(M.EPSILON), (int, float))]
    return {
        M.EPISODES: tally.count,
        M.SUCCESS_RATE: tally.success_rate(),
        M.EPISODIC_RETURN: tally.mean_return(),
        M.ACTORS: len(actors),
        M.ENV_STEPS_PER_S: sum(float(a.get(M.ENV_STEPS_PER_S) or 0.0) for a in actors),
        M.ENV_STEPS: sum(int(a.get(M.ENV_STEPS) or 0) for a in actors),
        M.UPDATES_PER_S: learner.get(M.UPDATES_PER_S),
        M.UPDATES: learner.get(M.UPDATES),
        M.REPLAY_FILL: learner.get(M.REPLAY_FILL),
        M.POLICY_VERSION: learner.get(M.POLICY_VERSION),
        M.EPSILON: (sum(eps) / len(eps)) if eps else None,
        M.TD_LOSS: learner.get(M.TD_LOSS),
        M.RESTARTS: _restarts([c.values for c in comps if c.role == M.SUPERVISOR]),
    } | _depth_service([c.values for c in comps if c.role == "depthsvc"])


def _restarts(supervisors: list[dict]) -> int:
    """Restarts of every role by every supervisor (`oda up`, each `oda actor --count N`)."""
    prefix = M.RESTARTS + "/"
    return sum(int(v or 0) for s in supervisors for k, v in s.items() if k.startswith(prefix))


def _depth_service(replicas: list[dict]) -> dict:
    """The depth service's figures over its replicas (depthsvc/service_stats.py names).

    requests/s add up; the mean batch size weighs each replica by its batch count; the
    latency is the worst replica's queue p99 + forward p99 (a bound on a request's p99).
    """
    if not replicas:
        return {M.SVC_REPLICAS: 0}
    batches = [int(r.get(M.SVC_BATCHES) or 0) for r in replicas]
    means = [float(r.get(M.SVC_BATCH_SIZE_MEAN) or 0.0) for r in replicas]
    frames = sum(m * b for m, b in zip(means, batches, strict=True))
    return {
        M.SVC_REPLICAS: len(replicas),
        M.SVC_REQUESTS_PER_S: sum(float(r.get(M.SVC_REQUESTS_PER_S) or 0.0) for r in replicas),
        M.SVC_BATCH_SIZE_MEAN: frames / sum(batches) if sum(batches) else None,
        M.SVC_P99_MS: max(
            float(r.get(M.SVC_QUEUE_MS_P99) or 0.0) + float(r.get(M.SVC_INFER_MS_P99) or 0.0)
            for r in replicas
        ),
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
    (M.EPISODES, "episodes"),
    (M.SUCCESS_RATE, "success"),
    (M.EPISODIC_RETURN, "return"),
    (M.ACTORS, "actors"),
    (M.ENV_STEPS_PER_S, "steps/s"),
    (M.UPDATES_PER_S, "upd/s"),
    (M.REPLAY_FILL, "replay"),
    (M.POLICY_VERSION, "policy"),
    (M.EPSILON, "ε"),
    (M.TD_LOSS, "loss"),
    (M.RESTARTS, "restarts"),
)
DEPTH_COLUMNS = (
    (M.SVC_REPLICAS, "depth replicas"),
    (M.SVC_REQUESTS_PER_S, "requests/s"),
    (M.SVC_BATCH_SIZE_MEAN, "mean batch"),
    (M.SVC_P99_MS, "p99 ms (queue+forward)"),
)
PERCENT = (M.SUCCESS_RATE, M.REPLAY_FILL)


def _one_row_table(columns: tuple, row: dict, **kwargs) -> Table:
    table = Table(
        box=box.SIMPLE_HEAD, pad_edge=False, collapse_padding=True, show_edge=False, **kwargs
    )
    for _, label in columns:
        table.add_column(label, justify="right", no_wrap=True, min_width=len(label))
    cells = []
    for key, _ in columns:
        v = row.get(key)
        cells.append(f"{100 * v:.0f}%" if key in PERCENT and v is not None else fmt(v))
    table.add_row(*cells)
    return table


def progress_table(row: dict, title: str) -> RenderableType:
    """The live row of `oda up` (success and return over the last 100 episodes), and the
    depth service's row below it when one runs; each fits an 80-column terminal."""
    caption = "success, return: last 100 episodes"
    table = _one_row_table(PROGRESS_COLUMNS, row, title=title, title_justify="left")
    if not row.get(M.SVC_REPLICAS):
        table.caption = caption
        return table
    return Group(table, _one_row_table(DEPTH_COLUMNS, row, caption=caption))


def status_line(row: dict, elapsed_s: float) -> str:
    """One plain line of the live row, for `oda up` writing to a log or a pipe (no
    terminal, so no live table): `[12.3 min] episodes 340 · success 41% · …`."""
    cells = []
    for key, label in PROGRESS_COLUMNS:
        v = row.get(key)
        cells.append(f"{label} {f'{100 * v:.0f}%' if key in PERCENT and v is not None else fmt(v)}")
    if row.get(M.SVC_REPLICAS):
        cells += [f"{label} {fmt(row.get(key))}" for key, label in DEPTH_COLUMNS[1:3]]
    return f"[{elapsed_s / 60:.1f} min] " + " · ".join(cells)


def flatten(values: dict, prefix: str = "") -> dict:
    """{"a": {"b": 1}} → {"a/b": 1}: nested counters (rejected by reason) as flat rows."""
    out = {}
    for k, v in values.items():
        if isinstance(v, dict):
            out |= flatten(v, f"{prefix}{k}/")
        else:
            out[f"{prefix}{k}"] = v
    return out


def _group_rank(group: str) -> tuple[int, str]:
    return (M.GROUPS.index(group), "") if group in M.GROUPS else (len(M.GROUPS), group)


def metrics_table(components: Iterable[ComponentMetrics], title: str) -> Table:
    """Every component's metrics as one table: a column per component, a row per metric,
    the rows grouped by namespace (identity fields first, then `charts/`, `losses/`,
    `perf/`, ... in `metric_names.GROUPS` order), a rule between groups."""
    comps = list(components)
    skip = (M.ROLE, M.IDENT, M.TIME)  # already the column header; the reply time is noise
    flat = [flatten({k: v for k, v in c.values.items() if k not in skip}) for c in comps]
    names = sorted({k for f in flat for k in f}, key=lambda k: (_group_rank(M.group_of(k)), k))
    table = Table(title=title, title_justify="left")
    table.add_column("metric")
    for c in comps:
        table.add_column(f"{c.role}/{c.ident}", justify="right")
    for i, name in enumerate(names):
        last = i + 1 == len(names) or M.group_of(names[i + 1]) != M.group_of(name)
        table.add_row(name, *(fmt(f.get(name)) for f in flat), end_section=last)
    return table
