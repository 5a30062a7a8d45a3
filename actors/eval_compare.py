"""`oda compare RUN...`: one table and one figure across runs.

Each run folder contributes its validation results (`<run>/eval/results.json`, written by
`oda eval <run>`) and its training episode log (`<run>/episodes.jsonl`, written by
`oda up`); a results.json file can be named directly too. The table has one row per
(run, policy) with success %, mean steps and decision Hz on each scene; a baseline that
several runs' results carry is listed once. The figure puts the runs' reward curves
(figs. 4.15–4.18) beside their success rates.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from pathlib import Path

from actors.eval_report import Summary, summaries_from_json
from actors.policies import BASELINES
from common.plots import plot_compare

EPISODE_LOG_NAMES = ("episodes.jsonl", "episode_log.jsonl")


class CompareError(ValueError):
    """A run folder or results file that cannot be compared; the message names it."""


def _results_file(path: Path) -> Path:
    if path.is_file():
        return path
    candidate = path / "eval" / "results.json"
    if candidate.is_file():
        return candidate
    raise CompareError(f"{path}: no eval/results.json — run `oda eval {path}` first")


def _episode_log(path: Path) -> Path | None:
    """The run's episode log: in the run folder, or beside/above a named results.json."""
    folders = [path] if path.is_dir() else [path.parent, path.parent.parent]
    for folder in folders:
        for name in EPISODE_LOG_NAMES:
            if (folder / name).is_file():
                return folder / name
    return None


def load_run(path: Path) -> tuple[str, list[Summary], Path | None]:
    """(run label, result rows, episode log or None) of a run folder or results file."""
    results = _results_file(path)
    try:
        rows = summaries_from_json(json.loads(results.read_text(encoding="utf-8")))
    except (json.JSONDecodeError, TypeError, KeyError) as exc:
        raise CompareError(f"{results}: not an oda eval results file ({exc})") from None
    label = path.name if path.is_dir() else results.parent.parent.name or results.stem
    return label, rows, _episode_log(path)


def _fmt(x: float) -> str:
    return "–" if not math.isfinite(x) else f"{x:.0f}"


def compare_table(runs: Sequence[tuple[str, list[Summary]]]) -> tuple[str, dict]:
    """The markdown table and run-policy label → scene → success % (for the figure)."""
    scenes: list[str] = []
    grid: dict[str, dict[str, Summary]] = {}
    for label, rows in runs:
        for s in rows:
            if s.density is not None or s.escape:
                continue  # the sweep and the escape have their own tables
            key = s.policy if s.policy in BASELINES else f"{label}: {s.policy}"
            if s.scene not in scenes:
                scenes.append(s.scene)
            grid.setdefault(key, {}).setdefault(s.scene, s)  # a baseline: the first run's
    head = "| run: policy | " + " | ".join(f"scene-{s}" for s in scenes) + " |"
    lines = [head, "|---|" + "---|" * len(scenes)]
    for key, per_scene in grid.items():
        cells = []
        for scene in scenes:
            s = per_scene.get(scene)
            cells.append(
                "–"
                if s is None
                else f"{_fmt(s.success_pct)} / {_fmt(s.mean_steps)} / {_fmt(s.decision_hz)}"
            )
        lines.append(f"| {key} | " + " | ".join(cells) + " |")
    success = {k: {sc: s.success_pct for sc, s in v.items()} for k, v in grid.items()}
    return "\n".join(lines) + "\n", success


def compare_runs(paths: Sequence[Path], out: Path, window: int = 100) -> dict[str, Path]:
    """Write compare.md and compare.png under `out`; print the table."""
    loaded = [load_run(Path(p)) for p in paths]
    table, success = compare_table([(label, rows) for label, rows, _ in loaded])
    logs = {label: log for label, _, log in loaded if log is not None}
    out.mkdir(parents=True, exist_ok=True)
    md = out / "compare.md"
    curves = ", ".join(f"{k}: {v}" for k, v in logs.items()) or "none found"
    md.write_text(
        f"Compared: {', '.join(str(p) for p in paths)}\n\nReward curves from: {curves}\n\n"
        f"Cells: success % / mean steps (successful flights) / decision Hz\n\n{table}",
        encoding="utf-8",
    )
    png = plot_compare(logs, success, out / "compare.png", window)
    print(table, f"wrote {md}", f"wrote {png}", sep="\n", flush=True)
    return {"md": md, "png": png}
