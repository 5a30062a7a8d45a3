"""Validation results as the thesis's tables 4.4–4.6, plus the failure rates it leaves out.

A `FlightResult` is one flight; `summarize` turns the flights of one (scene, policy) into a
`Summary` row; `markdown_tables` prints one table per scene with the thesis's own rows
beside ours; `results_json` is the machine-readable twin.

Definitions (thesis sec. 4.2):
- success % — flights that reach the goal (within 1 m) without collision, of all flights;
- decision Hz — action commands generated per second: decisions / time spent deciding
  (observation in → action out: depth estimation when it comes from the depth service,
  the escape logic and the policy's forward pass; the simulator's own step excluded,
  since a real UAV does not wait for a simulator);
- mean steps — the "average number of steps required to complete the flight": over the
  successful flights (over all flights is in the JSON as `mean_steps_all`).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass, field

import numpy as np

EVENTS = ("goal", "collision", "out_of_bounds", "timeout")

# Thesis tables 4.4–4.6: scene → algorithm → (success %, Hz, mean steps).
THESIS_TABLES: dict[str, dict[str, tuple[float, float, float]]] = {
    "random": {"DQN": (77, 33, 69), "Double DQN": (79, 33, 67), "Dueling DQN": (82, 31, 64)},
    "crowded": {"DQN": (72, 33, 77), "Double DQN": (73, 33, 76), "Dueling DQN": (77, 31, 74)},
    "horizontal": {"DQN": (79, 33, 87), "Double DQN": (80, 33, 86), "Dueling DQN": (84, 31, 83)},
}


@dataclass(frozen=True)
class FlightResult:
    """One validation flight."""

    seed: int
    event: str  # one of EVENTS
    steps: int
    ret: float  # episode return under table 4.2's reward
    decide_s: float  # total time spent deciding (see module docstring)
    wall_s: float  # total wall time of the flight, simulator included
    escapes: int = 0  # temporary goals set (0 without --escape)
    overrides: int = 0  # actions the depth shield changed (0 without --shield)
    columns: int = -1  # columns in the flight's layout (-1: unknown)
    xy: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)), compare=False)  # [T, 2]


@dataclass(frozen=True)
class Summary:
    """One row: one policy on one scene (and one density / escape setting)."""

    scene: str
    policy: str
    flights: int
    success_pct: float
    collision_pct: float
    out_of_bounds_pct: float
    timeout_pct: float
    decision_hz: float
    loop_hz: float  # decisions per second of wall time, simulator included
    mean_steps: float  # successful flights only (nan when none succeeded)
    mean_steps_all: float
    mean_return: float
    escapes_per_flight: float
    max_steps: int
    depth: str
    escape: bool = False
    escape_reading: str | None = None  # "goal-line" or "perpendicular" when escape is on
    density: int | None = None  # columns asked for, in the density sweep
    mean_columns: float = math.nan  # columns the layouts actually held (placement may fall short)
    overrides_per_flight: float = 0.0  # actions the depth shield changed (actors.avoid.shield)


def summarize(
    flights: Sequence[FlightResult],
    *,
    scene: str,
    policy: str,
    max_steps: int,
    depth: str,
    escape: bool = False,
    escape_reading: str | None = None,
    density: int | None = None,
) -> Summary:
    """Rates, frequency and mean steps of the flights of one (scene, policy)."""
    n = len(flights)
    if n == 0:
        raise ValueError("no flights to summarize")
    bad = [f.event for f in flights if f.event not in EVENTS]
    if bad:
        raise ValueError(f"unknown flight event {bad[0]!r}; expected one of {EVENTS}")

    def pct(event: str) -> float:
        return 100.0 * sum(f.event == event for f in flights) / n

    steps = sum(f.steps for f in flights)
    successes = [f.steps for f in flights if f.event == "goal"]
    decide_s = sum(f.decide_s for f in flights)
    wall_s = sum(f.wall_s for f in flights)
    columns = [f.columns for f in flights if f.columns >= 0]
    return Summary(
        scene=scene,
        policy=policy,
        flights=n,
        success_pct=pct("goal"),
        collision_pct=pct("collision"),
        out_of_bounds_pct=pct("out_of_bounds"),
        timeout_pct=pct("timeout"),
        decision_hz=steps / decide_s if decide_s > 0 else math.inf,
        loop_hz=steps / wall_s if wall_s > 0 else math.inf,
        mean_steps=float(np.mean(successes)) if successes else math.nan,
        mean_steps_all=steps / n,
        mean_return=float(np.mean([f.ret for f in flights])),
        escapes_per_flight=sum(f.escapes for f in flights) / n,
        max_steps=max_steps,
        depth=depth,
        escape=escape,
        escape_reading=escape_reading,
        density=density,
        mean_columns=float(np.mean(columns)) if columns else math.nan,
        overrides_per_flight=sum(f.overrides for f in flights) / n,
    )


def _fmt(x: float, digits: int = 0) -> str:
    return "–" if x is None or not math.isfinite(x) else f"{x:.{digits}f}"


_HEADER = (
    "| policy | success % | decision Hz | mean steps | collision % | out of bounds % "
    "| timeout % | mean return | loop Hz |\n|---|---|---|---|---|---|---|---|---|"
)


def policy_label(s: Summary) -> str:
    """The policy, and the escape when on: "apf", "apf + escape", "apf + escape (perpendicular)"."""
    if not s.escape:
        return s.policy
    reading = s.escape_reading or "goal-line"
    return f"{s.policy} + escape" + ("" if reading == "goal-line" else f" ({reading})")


def _row_label(s: Summary) -> str:
    label = policy_label(s)
    if s.density is None:
        return label
    placed = s.mean_columns
    if math.isfinite(placed) and abs(placed - s.density) >= 0.5:
        return f"{label} ({s.density} columns, {placed:.1f} placed)"
    return f"{label} ({s.density} columns)"


def summary_row(s: Summary) -> str:
    return (
        f"| {_row_label(s)} | {_fmt(s.success_pct)} | {_fmt(s.decision_hz)} "
        f"| {_fmt(s.mean_steps)} | {_fmt(s.collision_pct)} | {_fmt(s.out_of_bounds_pct)} "
        f"| {_fmt(s.timeout_pct)} | {_fmt(s.mean_return, 1)} | {_fmt(s.loop_hz)} |"
    )


def markdown_tables(summaries: Iterable[Summary], with_thesis: bool = True) -> str:
    """One table per scene (in first-seen order), the thesis's rows under ours."""
    by_scene: dict[str, list[Summary]] = {}
    for s in summaries:
        by_scene.setdefault(s.scene, []).append(s)
    parts = []
    for scene, rows in by_scene.items():
        first = rows[0]
        parts.append(
            f"**scene-{scene}** — {first.flights} flights per policy, identical seeds, "
            f"depth: {first.depth}, step limit {first.max_steps}\n\n{_HEADER}"
        )
        parts[-1] += "".join("\n" + summary_row(s) for s in rows)
        sweep = any(r.density is not None for r in rows)  # the thesis has no sweep
        if with_thesis and scene in THESIS_TABLES and not sweep:
            for algo, (succ, hz, steps) in THESIS_TABLES[scene].items():
                parts[-1] += f"\n| *thesis {algo}* | *{succ}* | *{hz}* | *{steps}* | | | | | |"
    return "\n\n".join(parts) + "\n"


def results_json(summaries: Iterable[Summary], meta: dict) -> dict:
    """JSON-able results: `meta` (command, seeds, limits) and one dict per Summary row."""
    rows = []
    for s in summaries:
        row = asdict(s)
        for k, v in row.items():  # JSON has no NaN/inf: write null
            if isinstance(v, float) and not math.isfinite(v):
                row[k] = None
        rows.append(row)
    return {"v": 1, "kind": "eval_results", "meta": meta, "rows": rows}


def summaries_from_json(doc: dict) -> list[Summary]:
    """The inverse of `results_json` (for `oda compare`)."""
    out = []
    for row in doc.get("rows", []):
        keep_none = ("density", "escape_reading")
        clean = {k: (math.nan if v is None and k not in keep_none else v) for k, v in row.items()}
        out.append(Summary(**clean))
    return out
