"""Cells of an evaluation: which to fly, flying them with a progress bar, writing results.

A *cell* is one policy on one scene under one setting (escape on/off, a column count). The
campaign flies every policy of a table on the same seeds (`actors.eval.flights.eval_seeds`),
so baselines and learned policies meet the same layouts, then writes to the output folder:

- `results.md` — one table per scene (tables 4.4–4.6, the thesis's rows beside ours);
- `results.json` — the same rows, every flight (per seed) and the settings (`meta`);
- `traj_<scene>.png` — the first seed's layout seen from above, every policy's flight on
  it overlaid (figs. 4.19–4.21);
- `density_sweep.png` — success rate against column count (with `--density-sweep`).
"""

from __future__ import annotations

import json
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, replace
from pathlib import Path

from actors.eval.flights import (
    EVAL_SEED_BASE,
    SWEEP_COLUMNS,
    CellResult,
    DepthHook,
    EvalConfig,
    evaluate_cell,
)
from actors.eval.report import markdown_tables, policy_label, results_json
from actors.eval.video import EvalVideos
from actors.policies import Policy
from common.plots import Flight, SceneMap, plot_density_sweep, plot_trajectories

HooksFactory = Callable[[EvalConfig], tuple[DepthHook | None, DepthHook | None]]


@dataclass(frozen=True)
class Job:
    scene: str
    policy: Policy
    cfg: EvalConfig


def plan_jobs(
    policies: Sequence[Policy],
    cfg: EvalConfig,
    escape_compare: bool = False,
    density_sweep: bool = False,
    sweep_columns: Sequence[int] = SWEEP_COLUMNS,
    escape_readings: Sequence[str] = ("goal-line",),
) -> list[Job]:
    """The cells of a campaign, scene by scene, every policy in each.

    escape_compare: each policy without the temporary-goal escape, then with it under
    each of `escape_readings`.
    density_sweep: scene-random at each column count instead of the validation scenes.
    """
    if density_sweep:
        variants = [("random", replace(cfg, density_columns=n)) for n in sweep_columns]
    else:
        variants = [(scene, cfg) for scene in cfg.scenes]
    jobs = []
    for scene, scene_cfg in variants:
        if escape_compare:
            settings = [replace(scene_cfg, escape=False)] + [
                replace(scene_cfg, escape=True, escape_reading=r) for r in escape_readings
            ]
        else:
            settings = [scene_cfg]
        for setting in settings:
            jobs.extend(Job(scene, p, setting) for p in policies)
    return jobs


def run_jobs(
    jobs: Sequence[Job],
    make_env: Callable[[str, EvalConfig], object],
    hooks_for: HooksFactory | None = None,
    show_progress: bool = True,
    videos: EvalVideos | None = None,
) -> list[CellResult]:
    """Fly every job's flights, one progress bar over all of them (`videos`: MP4s of each
    cell's first flights)."""
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    from common.logged_progress import LoggedProgress

    total = sum(j.cfg.flights for j in jobs)
    columns = (
        TextColumn("{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
    )
    cells: list[CellResult] = []
    with LoggedProgress(*columns, disable=not show_progress, transient=False) as progress:
        task = progress.add_task("validation flights", total=total)
        for job in jobs:
            label = _cell_label(job.scene, job.policy.name, job.cfg)
            progress.update(task, description=f"{label:<40}")
            hooks = hooks_for(job.cfg) if hooks_for else (None, None)
            cell = evaluate_cell(
                make_env,
                job.policy,
                job.scene,
                job.cfg,
                hooks,
                on_flight=lambda _r: progress.advance(task),
                recorder=videos.for_cell(label) if videos else None,
            )
            cells.append(cell)
            s = cell.summary  # one line per finished cell: readable in a log file too
            progress.console.print(
                f"{label}: success {s.success_pct:.0f}%, collision {s.collision_pct:.0f}%, "
                f"out of bounds {s.out_of_bounds_pct:.0f}%, timeout {s.timeout_pct:.0f}%"
                + (
                    f", shield overrides {s.overrides_per_flight:.1f}/flight"
                    if s.overrides_per_flight
                    else ""
                )
            )
    return cells


def _cell_label(scene: str, policy: str, cfg: EvalConfig) -> str:
    label = f"scene-{scene} {policy}" + (f" +escape ({cfg.escape_reading})" if cfg.escape else "")
    return label if cfg.density_columns is None else f"{label} ({cfg.density_columns} col.)"


def scene_map(layout, name: str) -> SceneMap:
    """A `actors.sim.scenes.Layout` as the plot's SceneMap (x along the flight, y across)."""
    from actors.sim.scenes import ARENA_LENGTH_M, HALF_WIDTH_M

    return SceneMap(
        name=name,
        bounds=(0.0, ARENA_LENGTH_M, -HALF_WIDTH_M, HALF_WIDTH_M),
        columns=tuple((c.x, c.y, c.r) for c in layout.columns),
        start=tuple(layout.start[:2]),
        goal=tuple(layout.goal),
        walls=tuple((w.x0, w.y0, w.x1, w.y1) for w in layout.walls),
    )


def write_outputs(cells: Sequence[CellResult], out_dir: Path, meta: dict) -> dict[str, Path]:
    """results.md, results.json and the figures; returns what was written, by name."""
    out_dir.mkdir(parents=True, exist_ok=True)
    summaries = [c.summary for c in cells]
    written = {"md": out_dir / "results.md", "json": out_dir / "results.json"}
    base = meta.get("seed_base", EVAL_SEED_BASE)  # any other base is a held-out round
    kind = (
        "Validation flights" if base == EVAL_SEED_BASE else f"Held-out flights (seeds {base} + i)"
    )
    header = f"{kind}: `{meta.get('command', 'oda eval')}`"
    code = meta.get("code") or {}
    if code.get("commit"):
        dirty = (
            " + uncommitted changes to " + ", ".join(code["modified"]) if code["modified"] else ""
        )
        header += f" at commit {code['commit'][:10]}{dirty}"
    header += "\n\n"
    written["md"].write_text(header + markdown_tables(summaries), encoding="utf-8")
    doc = results_json(summaries, meta)
    doc["flights"] = [flight_record(c.summary, f) for c in cells for f in c.flights]
    written["json"].write_text(json.dumps(doc, indent=1, allow_nan=False), encoding="utf-8")
    sweep = [c for c in cells if c.summary.density is not None]
    if sweep:
        written["sweep"] = plot_density_sweep(
            [asdict(c.summary) for c in sweep], out_dir / "density_sweep.png"
        )
    for scene in dict.fromkeys(c.summary.scene for c in cells if c.summary.density is None):
        scene_cells = [c for c in cells if c.summary.scene == scene and c.layout is not None]
        scene_cells = [c for c in scene_cells if c.summary.density is None]
        if not scene_cells:
            continue
        flights = [
            Flight(policy_label(c.summary), f.xy, f.event)
            for c in scene_cells
            for f in c.flights[:1]
        ]
        seed = scene_cells[0].flights[0].seed
        smap = replace(scene_map(scene_cells[0].layout, scene), name=f"{scene} (seed {seed})")
        written[f"traj_{scene}"] = plot_trajectories(smap, flights, out_dir / f"traj_{scene}.png")
    return written


def flight_record(s, f) -> dict:
    """One flight in results.json, for paired per-seed comparisons (escape on/off, runs)."""
    return {
        "scene": s.scene,
        "policy": s.policy,
        "escape": s.escape,
        "escape_reading": s.escape_reading,
        "density": s.density,
        "seed": f.seed,
        "event": f.event,
        "steps": f.steps,
        "return": round(f.ret, 3),
        "escapes": f.escapes,
        "overrides": f.overrides,
        "columns": f.columns,
    }
