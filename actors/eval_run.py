"""An evaluation campaign: which cells to fly, flying them with a progress bar, writing results.

A *cell* is one policy on one scene under one setting (escape on/off, a column count). The
campaign flies every policy of a table on the same seeds (`actors.evaluate.eval_seeds`),
so baselines and learned policies meet the same layouts, then writes to the output folder:

- `results.md` — one table per scene (tables 4.4–4.6, the thesis's rows beside ours);
- `results.json` — the same rows and the campaign's settings (`meta`);
- `traj_<scene>.png` — the first seed's layout seen from above, every policy's flight on
  it overlaid (figs. 4.19–4.21);
- `density_sweep.png` — success rate against column count (with `--density-sweep`).
"""

from __future__ import annotations

import json
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, replace
from pathlib import Path

from actors.eval_report import markdown_tables, policy_label, results_json
from actors.evaluate import (
    SWEEP_COLUMNS,
    CellResult,
    DepthHook,
    EvalConfig,
    eval_seeds,
    evaluate_cell,
)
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
) -> list[CellResult]:
    """Fly every job's flights, one progress bar over all of them."""
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    total = sum(j.cfg.flights for j in jobs)
    columns = (
        TextColumn("{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
    )
    cells: list[CellResult] = []
    with Progress(*columns, disable=not show_progress, transient=False) as progress:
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
            )
            cells.append(cell)
            s = cell.summary  # one line per finished cell: readable in a log file too
            progress.console.print(
                f"{label}: success {s.success_pct:.0f}%, collision {s.collision_pct:.0f}%, "
                f"out of bounds {s.out_of_bounds_pct:.0f}%, timeout {s.timeout_pct:.0f}%"
            )
    return cells


def _cell_label(scene: str, policy: str, cfg: EvalConfig) -> str:
    label = f"scene-{scene} {policy}" + (f" +escape ({cfg.escape_reading})" if cfg.escape else "")
    return label if cfg.density_columns is None else f"{label} ({cfg.density_columns} col.)"


def scene_map(layout, name: str) -> SceneMap:
    """A `actors.scenes.Layout` as the plot's SceneMap (x along the flight, y across)."""
    from actors.scenes import ARENA_LENGTH_M, HALF_WIDTH_M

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
    header = f"Validation flights: `{meta.get('command', 'oda eval')}`"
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
        seed = eval_seeds(1)[0]
        smap = replace(scene_map(scene_cells[0].layout, scene), name=f"{scene} (seed {seed})")
        written[f"traj_{scene}"] = plot_trajectories(smap, flights, out_dir / f"traj_{scene}.png")
    return written


@dataclass(frozen=True)
class CampaignRequest:
    """What `oda eval` was asked (the CLI's options, parsed)."""

    targets: tuple[str, ...]
    baselines: bool
    flights: int
    scenes: tuple[str, ...]
    max_steps: int
    depth: str  # "gt" or "svc"
    escape: bool  # fly with and without the escape
    density_sweep: bool
    out: Path
    run: str = "default"
    zenoh_config: Path | None = None
    connect: tuple[str, ...] = ()
    mode: str | None = None
    escape_readings: tuple[str, ...] = ("goal-line",)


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
        "columns": f.columns,
    }


def code_version() -> dict:
    """The commit evaluated and the simulator/policy files that differ from it (if any):
    results only compare when flown on the same env code."""
    import subprocess

    root = Path(__file__).resolve().parent.parent
    try:
        commit = subprocess.run(
            ["git", "rev-parse", "HEAD"],
            cwd=root,
            capture_output=True,
            text=True,
            timeout=10,
            check=True,
        ).stdout.strip()
        status = subprocess.run(
            ["git", "status", "--porcelain", "--", "actors", "common"],
            cwd=root,
            capture_output=True,
            text=True,
            timeout=10,
        ).stdout
    except (OSError, subprocess.SubprocessError):
        return {"commit": None, "modified": []}
    modified = [line[3:] for line in status.splitlines() if line[:2] not in ("??", "  ")]
    return {"commit": commit, "modified": modified}


def _meta(req: CampaignRequest, policies: Sequence[Policy]) -> dict:
    from actors.evaluate import EVAL_SEED_BASE

    return {
        "code": code_version(),
        "command": " ".join(["oda eval", *req.targets]) + _flags(req),
        "policies": [p.name for p in policies],
        "flights": req.flights,
        "seeds": f"{EVAL_SEED_BASE} + i for flight i = 0..{req.flights - 1}",
        "max_steps": req.max_steps,
        "depth": req.depth,
    }


def _flags(req: CampaignRequest) -> str:
    flags = f" --flights {req.flights} --max-steps {req.max_steps} --depth {req.depth}"
    if not req.density_sweep:
        flags += " --scenes " + ",".join(req.scenes)
    flags += " --escape" * req.escape + " --density-sweep" * req.density_sweep
    if req.escape and req.escape_readings != ("goal-line",):
        flags += " --escape-reading " + ",".join(req.escape_readings)
    return flags + " --no-baselines" * (not req.baselines)


def run_campaign(req: CampaignRequest, show_progress: bool = True) -> list[CellResult]:
    """Resolve the policies, fly every cell, print the tables and write the outputs."""
    from rich.console import Console

    from actors.eval_targets import resolve_targets
    from actors.evaluate import make_eval_env

    policies = resolve_targets(list(req.targets), req.baselines)
    cfg = EvalConfig(
        scenes=req.scenes, flights=req.flights, max_steps=req.max_steps, depth=req.depth
    )
    jobs = plan_jobs(
        policies,
        cfg,
        escape_compare=req.escape,
        density_sweep=req.density_sweep,
        escape_readings=req.escape_readings,
    )
    console = Console()
    console.print(
        f"[bold]oda eval[/]: {len(policies)} policies × {len(jobs) // len(policies)} cells × "
        f"{req.flights} flights, step limit {req.max_steps}, depth {req.depth}, "
        f"seeds {eval_seeds(1)[0]}+i"
    )
    if req.depth == "svc":
        cells = _run_with_service(req, jobs, make_eval_env, show_progress)
    else:
        cells = run_jobs(jobs, make_eval_env, None, show_progress)
    written = write_outputs(cells, req.out, _meta(req, policies))
    print(written["md"].read_text(), flush=True)  # the markdown itself: pasteable as is
    for path in written.values():
        console.print(f"wrote {path}")
    return cells


def _run_with_service(req: CampaignRequest, jobs, make_env, show_progress) -> list[CellResult]:
    """Fly with depth from the depth service over one Zenoh session (closed at the end)."""
    from actors.eval_depth import ServiceDepth
    from common.depth_client import DepthClient, DepthClientConfig
    from common.zenoh_setup import ZenohOptions, open_session

    opts = ZenohOptions.from_cli(req.zenoh_config, list(req.connect), None, req.mode)
    with (
        open_session(opts) as session,
        DepthClient(session, "eval", DepthClientConfig(run=req.run)) as client,
    ):

        def hooks_for(_cfg: EvalConfig):
            source = ServiceDepth(client)
            return source.reset, source.step

        return run_jobs(jobs, make_env, hooks_for, show_progress)
