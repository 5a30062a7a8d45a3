"""`oda compare RUN...`: one table and one figure across runs.

Each run folder contributes its validation results (`<run>/eval/results.json`, written by
`oda eval <run>`) and its training episode log (`<run>/episodes.jsonl`, written by
`oda up`); a results.json file can be named directly too — one that `oda eval` wrote for
several runs finds each run's episode log through the run folders it names. The table has
one row per (results, policy) with success %, mean steps and decision Hz on each scene; a
baseline that several results carry is listed once per depth source. When the results
mix depth sources, every row says its own. The figure puts the policies' reward curves
(figs. 4.15–4.18) beside their success rates.
"""

from __future__ import annotations

import json
import math
from collections import Counter
from collections.abc import Sequence
from pathlib import Path

from actors.eval.report import Summary, summaries_from_json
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


def _log_in(folders: Sequence[Path]) -> Path | None:
    for folder in folders:
        for name in EPISODE_LOG_NAMES:
            if (folder / name).is_file():
                return folder / name
    return None


def _episode_logs(path: Path, results: Path, doc: dict) -> dict[str, Path]:
    """Learned policy name → its run's episode log, where one can be found.

    A policy's run is the target `oda eval` was given (meta.sources), else a run folder of
    the policy's name beside the results' folder (`runs/eval-x/` → `runs/<run>/`); a
    results file inside a run (`<run>/eval/results.json`) falls back to that run's log.
    """
    meta = doc.get("meta") or {}
    sources = meta.get("sources") or {}
    learned = [p for p in meta.get("policies", []) if p not in BASELINES]
    logs = {}
    for policy in learned:
        source = sources.get(policy)
        guesses = [Path(source)] if isinstance(source, str) else []
        guesses.append(results.parent.parent / policy.split(" ")[0])
        if log := _log_in(guesses):
            logs[policy] = log
    own = _log_in([path] if path.is_dir() else [path.parent, path.parent.parent])
    if not logs and own is not None:
        logs = {learned[0] if len(learned) == 1 else _label(path, results): own}
    return logs


def _label(path: Path, results: Path) -> str:
    """A run folder's name; for a results file, the folder holding it (its run for
    `<run>/eval*/results.json`)."""
    if path.is_dir():
        return path.name
    folder = results.parent
    if folder.name.startswith("eval") and _log_in([folder.parent]):
        folder = folder.parent
    return folder.name or results.stem


def load_run(path: Path) -> tuple[str, list[Summary], dict[str, Path]]:
    """(label, result rows, learned policy → episode log) of a run folder or results file."""
    results = _results_file(path)
    try:
        doc = json.loads(results.read_text(encoding="utf-8"))
        rows = summaries_from_json(doc)
    except (json.JSONDecodeError, TypeError, KeyError, AttributeError) as exc:
        raise CompareError(f"{results}: not an oda eval results file ({exc})") from None
    return _label(path, results), rows, _episode_logs(path, results, doc)


def _fmt(x: float) -> str:
    return "–" if not math.isfinite(x) else f"{x:.0f}"


def compare_table(runs: Sequence[tuple[str, list[Summary]]]) -> tuple[str, dict]:
    """The markdown table and row label → scene → success % (for the figure).

    A row label is `label: policy`, a baseline's just its name; a policy found in several
    results on different scenes (an evaluation split by scene) is one row under its name;
    with several depth sources among the rows each label ends in its own, e.g.
    `apf (svc depth)`.
    """
    scenes: list[str] = []
    grid: dict[str, dict[str, Summary]] = {}
    depths = {s.depth for _, rows in runs for s in rows}
    tabled = [  # the sweep and the escape have their own tables
        (label, s) for label, rows in runs for s in rows if s.density is None and not s.escape
    ]
    split = _split_by_scene(tabled)
    for label, s in tabled:
        name = s.policy if s.policy in split else label
        key = row_label(name, s.policy, s.depth if len(depths) > 1 else None)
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


def row_label(label: str, policy: str, depth: str | None) -> str:
    key = policy if policy in BASELINES or label == policy else f"{label}: {policy}"
    return key if depth is None else f"{key} ({depth} depth)"


def _split_by_scene(tabled: list[tuple[str, Summary]]) -> set[str]:
    """Policies that several results carry, each on scenes the others do not."""
    files: dict[str, set[str]] = {}
    for label, s in tabled:
        files.setdefault(s.policy, set()).add(label)
    cells = Counter((s.policy, s.scene, s.depth) for _, s in tabled)
    clash = {policy for (policy, _, _), n in cells.items() if n > 1}
    return {p for p, labels in files.items() if len(labels) > 1 and p not in clash}


def compare_runs(paths: Sequence[Path], out: Path, window: int = 100) -> dict[str, Path]:
    """Write compare.md and compare.png under `out`; print the table."""
    loaded = [load_run(Path(p)) for p in paths]
    table, success = compare_table([(label, rows) for label, rows, _ in loaded])
    logs: dict[str, Path] = {}
    for _, _, policy_logs in loaded:
        for policy, log in policy_logs.items():
            # one curve a training run, however many results or rows (bare and shielded
            # rows of one run share its log; the first named, the bare one, draws it)
            if policy not in logs and log not in logs.values():
                logs[policy] = log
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
