"""`oda eval`'s campaign: the parsed request → policies, cells, flights, printed tables.

`run_campaign` resolves the targets (actors.eval.targets), plans the cells
(actors.eval.run.plan_jobs), flies them (with depth from the depth service over one
Zenoh session for `--depth svc`), writes the outputs (actors.eval.run.write_outputs) and
prints the markdown. The results record what flew them: the command, the seeds, and the
commit (with any uncommitted changes to actors/ or common/).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from actors.eval.flights import EVAL_SEED_BASE, CellResult, EvalConfig, eval_seeds
from actors.eval.run import plan_jobs, run_jobs, write_outputs
from actors.eval.video import EvalVideos
from actors.policies import Policy

DEPTH_SOURCES = ("gt", "svc")
ESCAPE_READINGS = ("goal-line", "perpendicular")


class RequestError(ValueError):
    """A request that cannot be flown; `option` names the flag that is wrong."""

    def __init__(self, message: str, option: str) -> None:
        super().__init__(message)
        self.option = option


@dataclass(frozen=True)
class CampaignRequest:
    """What `oda eval` was asked (the CLI's options, parsed and checked here)."""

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
    shield: bool = False  # fly every policy bare and inside the depth shield
    guide: bool = False  # and guided by a map, inside the shield (actors.avoid.guide)
    seed_base: int = EVAL_SEED_BASE  # flight i flies seed_base + i
    video: int = 0  # an MP4 of each cell's first `video` flights, in out/videos/
    scene_files: tuple[tuple[str, Path], ...] = ()  # (name, file): the user's own scenes
    depth_why: str = "asked for"  # why this depth source (--depth, or the run's own)

    @property
    def all_scenes(self) -> tuple[str, ...]:
        """The named scenes, then the scene files' (by their names)."""
        return (*self.scenes, *(name for name, _ in self.scene_files))

    def __post_init__(self) -> None:
        if self.depth not in DEPTH_SOURCES:
            raise RequestError(f"unknown depth source {self.depth!r}; gt or svc", "--depth")
        r = self.escape_readings
        if not r or any(x not in ESCAPE_READINGS for x in r):
            raise RequestError(
                f"unknown escape reading {','.join(r)!r}; goal-line, perpendicular or both",
                "--escape-reading",
            )
        if self.guide and self.escape:
            raise RequestError(
                "--guide and --escape both replace the goal vector (a planned route, a "
                "temporary goal); fly them in separate runs",
                "--guide",
            )
        if self.video < 0:
            raise RequestError(f"--video must be ≥ 0 flights, got {self.video}", "--video")
        if self.scene_files and self.density_sweep:
            raise RequestError(
                "--density-sweep draws scene-random at several densities; a scene file's "
                "layout is fixed: fly them in separate runs",
                "--scene-file",
            )
        if not self.all_scenes:
            raise RequestError("no scene to fly: give --scenes or --scene-file", "--scenes")
        if not self.targets and not self.baselines:
            raise RequestError(
                "nothing to fly: give a target or drop --no-baselines", "--baselines"
            )


def code_version() -> dict:
    """The commit evaluated and the simulator/policy files that differ from it (if any):
    results only compare when flown on the same env code."""
    import subprocess

    root = Path(__file__).resolve().parents[2]  # the repository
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


def _meta(req: CampaignRequest, flown: Sequence[Policy], sources: dict[str, str]) -> dict:
    return {
        "code": code_version(),
        "command": " ".join(["oda eval", *req.targets]) + _flags(req),
        "policies": [p.name for p in flown],
        # which target each policy came from, so `oda compare` finds a run's episode log
        "sources": sources,
        "flights": req.flights,
        "seeds": f"{req.seed_base} + i for flight i = 0..{req.flights - 1}",
        "seed_base": req.seed_base,
        "max_steps": req.max_steps,
        "depth": req.depth,
        "depth_why": req.depth_why,
        "scene_files": {name: str(path) for name, path in req.scene_files},
    }


def _flags(req: CampaignRequest) -> str:
    flags = f" --flights {req.flights} --max-steps {req.max_steps} --depth {req.depth}"
    if not req.density_sweep and req.scenes:
        flags += " --scenes " + ",".join(req.scenes)
    flags += "".join(f" --scene-file {path}" for _, path in req.scene_files)
    flags += " --escape" * req.escape + " --density-sweep" * req.density_sweep
    flags += " --shield" * req.shield + " --guide" * req.guide
    if req.seed_base != CampaignRequest.seed_base:
        flags += f" --seed-base {req.seed_base}"
    if req.escape and req.escape_readings != ("goal-line",):
        flags += " --escape-reading " + ",".join(req.escape_readings)
    return flags + " --no-baselines" * (not req.baselines)


def run_campaign(req: CampaignRequest, show_progress: bool = True) -> list[CellResult]:
    """Resolve the policies, fly every cell, print the tables and write the outputs."""
    from rich.console import Console

    from actors.eval.scene_files import env_maker
    from actors.eval.targets import resolve_targets

    policies = resolve_targets(list(req.targets), req.baselines)
    # the target each learned policy came from (baselines come after the targets)
    sources = {p.name: t for p, t in zip(policies, req.targets, strict=False)}
    flown = _variants(policies, req.shield, req.guide)
    for variant in flown:  # a shielded or guided policy comes from its bare one's target
        bare = variant
        while hasattr(bare, "policy"):
            bare = bare.policy
        if bare.name in sources:
            sources[variant.name] = sources[bare.name]
    make_env = env_maker(dict(req.scene_files))
    cfg = EvalConfig(
        scenes=req.all_scenes,
        flights=req.flights,
        max_steps=req.max_steps,
        depth=req.depth,
        seed_base=req.seed_base,
    )
    jobs = plan_jobs(
        flown,
        cfg,
        escape_compare=req.escape,
        density_sweep=req.density_sweep,
        escape_readings=req.escape_readings,
    )
    console = Console()
    console.print(
        f"[bold]oda eval[/]: {len(flown)} policies × {len(jobs) // len(flown)} cells × "
        f"{req.flights} flights, step limit {req.max_steps}, depth {req.depth} "
        f"({req.depth_why}), "
        f"seeds {eval_seeds(1, req.seed_base)[0]}+i"
    )
    videos = EvalVideos(req.out / "videos", req.video) if req.video else None
    if req.depth == "svc":
        cells = _run_with_service(req, jobs, make_env, show_progress, videos)
    else:
        cells = run_jobs(jobs, make_env, None, show_progress, videos)
    written = write_outputs(cells, req.out, _meta(req, flown, sources))
    print(written["md"].read_text(), flush=True)  # the markdown itself: pasteable as is
    for path in written.values():
        console.print(f"wrote {path}")
    if videos is not None:
        console.print(f"wrote {len(videos.written)} videos to {videos.out_dir}")
    return cells


def _variants(policies: Sequence[Policy], shield: bool, guide: bool) -> list[Policy]:
    """Each policy bare, then inside the shield (`shield`), then guided by the map inside
    the shield (`guide`): side by side in the tables, on the same seeds."""
    from actors.avoid.guide import GuidedPolicy
    from actors.avoid.shield import ShieldedPolicy

    flown: list[Policy] = []
    for p in policies:
        flown.append(p)
        if shield:
            flown.append(ShieldedPolicy(p))
        if guide:
            flown.append(ShieldedPolicy(GuidedPolicy(p)))
    return flown


def _run_with_service(
    req: CampaignRequest, jobs, make_env, show_progress, videos=None
) -> list[CellResult]:
    """Fly with depth from the depth service over one Zenoh session (closed at the end)."""
    from actors.eval.depth import StackedDepth
    from actors.svc_depth import ServiceDepth
    from common.zenoh_setup import ZenohOptions, open_session

    opts = ZenohOptions.from_cli(req.zenoh_config, list(req.connect), None, req.mode)
    with open_session(opts) as session:
        source = ServiceDepth(session, req.run, "eval")
        try:

            def hooks_for(_cfg: EvalConfig):
                hooks = StackedDepth(source)  # a fresh stack per cell, one client for all
                return hooks.reset, hooks.step

            return run_jobs(jobs, make_env, hooks_for, show_progress, videos)
        finally:
            source.close()
