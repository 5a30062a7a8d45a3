"""PNG figures a person would rather look at: reward curves and top-view trajectories.

- `plot_reward_curves`: thesis figs. 4.15–4.18 — per episode return, a solid line for the
  mean over a trailing window and a shaded band for the spread (± one standard deviation
  inside the same window) around it; several runs overlaid in one PNG to compare
  algorithms (fig. 4.18).
- `plot_trajectories`: thesis figs. 4.19–4.21 — the arena seen from above with its
  columns, start and goal, and one flown path per policy overlaid.

matplotlib is used through `Figure` + the Agg canvas (no pyplot, no global backend
state), so these functions are safe from any thread or headless process.
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

_LINESTYLES = ("-", "--", "-.", ":")
_COLOURS = (
    "tab:blue",
    "tab:orange",
    "tab:green",
    "tab:red",
    "tab:purple",
    "tab:brown",
    "tab:pink",
    "tab:gray",
    "tab:olive",
    "tab:cyan",
)


def read_episode_log(path: Path) -> list[dict]:
    """Episode summaries (DESIGN.md `kind: "episode"`) from a JSON-lines file.

    Blank lines and lines that are not JSON objects with a numeric `return` are skipped, so
    a log that a live run is still appending to (last line half written) still plots.
    """
    episodes: list[dict] = []
    with Path(path).open(encoding="utf-8") as f:
        for line in f:
            line = line.strip()
            if not line:
                continue
            try:
                record = json.loads(line)
            except json.JSONDecodeError:
                continue
            if isinstance(record, dict) and isinstance(record.get("return"), int | float):
                episodes.append(record)
    return episodes


def windowed_mean_std(values: Sequence[float], window: int) -> tuple[np.ndarray, np.ndarray]:
    """Trailing-window mean and standard deviation: element i covers values[max(0,i-w+1)..i].

    The first w-1 points use the shorter window they have, so the curve starts at episode 1
    (as the thesis's curves do) instead of w episodes in.
    """
    if window < 1:
        raise ValueError(f"window must be ≥ 1, got {window}")
    x = np.asarray(values, dtype=np.float64)  # [N]
    if x.size == 0:
        return np.zeros(0), np.zeros(0)
    csum = np.concatenate([[0.0], np.cumsum(x)])  # [N+1]
    csq = np.concatenate([[0.0], np.cumsum(x * x)])  # [N+1]
    hi = np.arange(1, x.size + 1)
    lo = np.maximum(0, hi - window)
    n = hi - lo
    mean = (csum[hi] - csum[lo]) / n
    var = np.maximum((csq[hi] - csq[lo]) / n - mean * mean, 0.0)  # population variance
    return mean, np.sqrt(var)


def _new_axes(figsize: tuple[float, float]):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize, dpi=110)
    FigureCanvasAgg(fig)
    return fig, fig.add_subplot(1, 1, 1)


def _save(fig, out: Path) -> Path:
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(out, format="png")
    return out


def plot_reward_curves(logs: Mapping[str, Path], out: Path, window: int = 100) -> Path:
    """One PNG of reward curves, one per labelled episode log (figs. 4.15–4.18).

    logs: label → JSON-lines episode log (e.g. {"DQN": runs/dqn/episodes.jsonl}). Episodes
    are plotted in file order. A log with no episodes yet is listed in the legend as
    "(no episodes)" rather than failing, so `oda up` can plot at any moment.
    """
    fig, ax = _new_axes((8.0, 4.5))
    _draw_reward_curves(ax, logs, window)
    ax.set_title("Reward curves")
    return _save(fig, out)


@dataclass(frozen=True)
class SceneMap:
    """What a top view needs of a scene: the arena, the columns, start and goal (metres)."""

    name: str
    bounds: tuple[float, float, float, float]  # x_min, x_max, y_min, y_max
    columns: tuple[tuple[float, float, float], ...]  # (x, y, radius)
    start: tuple[float, float]
    goal: tuple[float, float]
    goal_radius: float = 1.0  # table 4.2: within 1 m of the goal is success
    walls: tuple[tuple[float, float, float, float], ...] = field(default=())  # x0, y0, x1, y1


@dataclass(frozen=True)
class Flight:
    """One flown path: poses (x, y) in order and how it ended."""

    label: str
    xy: np.ndarray  # [T, 2]
    event: str | None


_EVENT_MARKERS = {"goal": "*", "collision": "x", "out_of_bounds": "s", "timeout": "o"}


def _draw_scene(ax, scene: SceneMap) -> None:
    from matplotlib.patches import Circle, Rectangle

    x0, x1, y0, y1 = scene.bounds
    ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, fill=False, edgecolor="black", lw=2))
    for wx0, wy0, wx1, wy1 in scene.walls:
        ax.plot([wx0, wx1], [wy0, wy1], color="black", linewidth=3)
    for cx, cy, r in scene.columns:
        ax.add_patch(Circle((cx, cy), r, color="dimgray"))
    ax.add_patch(Circle(scene.goal, scene.goal_radius, color="gold", alpha=0.5))
    ax.plot(*scene.start, marker="^", color="black", markersize=9, linestyle="none")
    ax.set_xlim(x0 - 0.5, x1 + 0.5)
    ax.set_ylim(y0 - 0.5, y1 + 0.5)
    ax.set_aspect("equal")


def plot_trajectories(scene: SceneMap, flights: Iterable[Flight], out: Path) -> Path:
    """Top view of one scene with the flights of several policies overlaid (figs. 4.19–4.21).

    Each label gets one colour and line style (solid, dashed, dash-dot, dotted in turn, so
    identical paths of two policies stay visible; the first flight of a label carries the
    legend entry); the end of a flight is marked by how it ended: ★ goal, × collision,
    ■ out of bounds, ○ timeout.
    """
    x0, x1, y0, y1 = scene.bounds
    long_axis_y = (y1 - y0) >= (x1 - x0)
    fig, ax = _new_axes((5.0, 8.0) if long_axis_y else (8.0, 5.0))
    _draw_scene(ax, scene)
    colours: dict[str, str] = {}
    for flight in flights:
        first = flight.label not in colours
        colour = colours.setdefault(flight.label, _COLOURS[len(colours) % len(_COLOURS)])
        style = _LINESTYLES[list(colours).index(flight.label) % len(_LINESTYLES)]
        xy = np.asarray(flight.xy, dtype=np.float64).reshape(-1, 2)
        if xy.size == 0:
            continue
        ax.plot(
            xy[:, 0],
            xy[:, 1],
            color=colour,
            linestyle=style,
            lw=1.6,
            alpha=0.85,
            label=flight.label if first else None,
        )
        marker = _EVENT_MARKERS.get(flight.event or "timeout", "o")
        ax.plot(
            xy[-1, 0],
            xy[-1, 1],
            marker=marker,
            color=colour,
            markersize=8,
            markerfacecolor="none" if marker == "o" else colour,
            linestyle="none",
        )
    ax.set_title(f"scene-{scene.name}: top view")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    if colours:
        ax.legend(loc="upper right", fontsize=8)
    return _save(fig, out)


def plot_density_sweep(rows: Sequence[Mapping], out: Path) -> Path:
    """Success % against column count, one line per policy (where each policy breaks).

    rows: dicts with `policy`, `density` (columns), `success_pct` and, optionally, `escape`.
    """
    fig, ax = _new_axes((6.5, 4.0))
    lines: dict[str, list[tuple[float, float]]] = {}
    for r in rows:
        label = str(r["policy"]) + (" + escape" if r.get("escape") else "")
        lines.setdefault(label, []).append((float(r["density"]), float(r["success_pct"])))
    for i, (label, points) in enumerate(lines.items()):
        points.sort()
        xs, ys = zip(*points, strict=True)
        ax.plot(xs, ys, marker="o", color=_COLOURS[i % len(_COLOURS)], label=label)
    ax.set_xlabel("columns in the 15 m × 30 m arena (scene-random)")
    ax.set_ylabel("success %")
    ax.set_ylim(-2, 102)
    ax.set_title("Density sweep")
    ax.grid(True, alpha=0.3)
    if lines:
        ax.legend(loc="upper right", fontsize=8)
    return _save(fig, out)


def _draw_reward_curves(ax, logs: Mapping[str, Path], window: int) -> None:
    for i, (label, path) in enumerate(logs.items()):
        # a teacher's flights (`demo`) are demonstrations, not the policy's training curve
        returns = [float(e["return"]) for e in read_episode_log(path) if not e.get("demo")]
        colour = _COLOURS[i % len(_COLOURS)]
        if not returns:
            ax.plot([], [], color=colour, label=f"{label} (no episodes)")
            continue
        mean, std = windowed_mean_std(returns, window)
        episode = np.arange(1, len(returns) + 1)
        ax.fill_between(episode, mean - std, mean + std, color=colour, alpha=0.2, linewidth=0)
        ax.plot(episode, mean, color=colour, linewidth=1.5, label=f"{label} ({len(returns)} ep.)")
    ax.set_xlabel("training episode")
    ax.set_ylabel(f"episode return (mean of last {window}, band ± 1 s.d.)")
    ax.grid(True, alpha=0.3)
    if logs:
        ax.legend(loc="lower right", fontsize=8)


def plot_compare(
    logs: Mapping[str, Path],
    success: Mapping[str, Mapping[str, float]],
    out: Path,
    window: int = 100,
) -> Path:
    """`oda compare`'s one figure: reward curves (left) and success % by scene (right).

    success: run label → scene → success %; runs without an episode log may be left out
    of `logs`.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(13.0, 4.5 + 0.15 * len(success)), dpi=110)
    FigureCanvasAgg(fig)
    curves, bars = fig.add_subplot(1, 2, 1), fig.add_subplot(1, 2, 2)
    _draw_reward_curves(curves, logs, window)
    curves.set_title("Reward curves")
    scenes = list(dict.fromkeys(s for per_run in success.values() for s in per_run))
    width = 0.8 / max(len(success), 1)
    for i, (label, per_scene) in enumerate(success.items()):
        xs = np.arange(len(scenes)) + (i - (len(success) - 1) / 2) * width
        ys = [per_scene.get(s, np.nan) for s in scenes]
        bars.bar(xs, ys, width=width, color=_COLOURS[i % len(_COLOURS)], label=label)
    bars.set_xticks(np.arange(len(scenes)), [f"scene-{s}" for s in scenes])
    bars.set_ylabel("success %")
    bars.set_ylim(0, 100)
    bars.set_title("Validation success")
    bars.grid(True, axis="y", alpha=0.3)
    if success:  # below the bars, so it never hides one
        bars.legend(loc="upper center", bbox_to_anchor=(0.5, -0.1), fontsize=7, ncol=2)
    return _save(fig, out)
