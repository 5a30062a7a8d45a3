"""`oda eval` and `oda compare`: validation flights and the thesis's tables 4.4–4.6.

Imports only typer at module level (so `oda --help` stays fast); the evaluation code,
torch and pybullet load inside the commands.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from common.options import ConnectOpt, ModeOpt, RunOpt, ThreadsOpt, ZenohConfigOpt

TargetsArg = Annotated[
    list[str] | None,
    typer.Argument(
        help="What to fly: a run folder (runs/<run>/, its newest weights), a .safetensors "
        "weights file, or a baseline name (random, apf). Several make one table.",
        show_default=False,
    ),
]
FlightsOpt = Annotated[
    int, typer.Option("--flights", min=1, help="Validation flights per scene and policy.")
]
ScenesOpt = Annotated[
    str,
    typer.Option(
        "--scenes", help="Comma-separated validation scenes (random, crowded, horizontal, dynamic)."
    ),
]
MaxStepsOpt = Annotated[
    int,
    typer.Option(
        "--max-steps",
        min=1,
        help="Step limit of a validation flight (default 200: training's 80 is too short; "
        "the thesis's scene-horizontal means exceed 80).",
    ),
]
DepthOpt = Annotated[
    str,
    typer.Option(
        "--depth", help="Depth source: gt (the simulator's depth) or svc (the depth service)."
    ),
]
OutOpt = Annotated[
    Path | None,
    typer.Option(
        "--out",
        help="Output folder (default: <run>/eval[-escape|-density] for one run folder, "
        "else runs/eval[...]).",
    ),
]


def _parse_scenes(scenes: str) -> tuple[str, ...]:
    from actors.sim.scenes import SCENES

    names = tuple(s.strip() for s in scenes.split(",") if s.strip())
    bad = [s for s in names if s not in SCENES]
    if bad or not names:
        raise typer.BadParameter(
            f"unknown scene {bad[0] if bad else scenes!r}; choose from {', '.join(SCENES)}",
            param_hint="--scenes",
        )
    return names


def _default_out(targets: list[str], suffix: str) -> Path:
    run_dirs = [Path(t) for t in targets if Path(t).is_dir()]
    if len(run_dirs) == 1:
        return run_dirs[0] / f"eval{suffix}"
    return Path("runs") / f"eval{suffix}"


EscapeOpt = Annotated[
    bool,
    typer.Option(
        "--escape",
        help="Fly every policy with and without the temporary-goal escape (thesis "
        "sec. 4.2); use with --scenes horizontal for the thesis's case.",
    ),
]
EscapeReadingOpt = Annotated[
    str,
    typer.Option(
        "--escape-reading",
        help="With --escape: how the thesis's '60–90° from the perpendicular' is read: "
        "goal-line (60–90° off the goal bearing, sideways), perpendicular (within 30° of "
        "straight at or straight away from the goal), or both, comma-separated.",
    ),
]
ShieldOpt = Annotated[
    bool,
    typer.Option(
        "--shield",
        help="Fly every policy twice, bare and inside the depth shield (actors/avoid/shield.py: "
        "vetoes actions whose next 3 steps reach a surface the depth frames show, takes "
        "a safe path onto the goal when one is in reach). Not part of the thesis.",
    ),
]
GuideOpt = Annotated[
    bool,
    typer.Option(
        "--guide",
        help="Also fly every policy guided by a map, inside the shield (actors/avoid/guide.py: "
        "a map of the surfaces seen so far, and a planned route whose next leg replaces "
        "the goal vector while the way round what lies on the line to the goal is long). "
        "Not part of the thesis; cannot be combined with --escape.",
    ),
]
SeedBaseOpt = Annotated[
    int,
    typer.Option(
        "--seed-base",
        min=1_000_000_000,
        max=4_000_000_000,
        help="Flight i flies seed SEED_BASE + i. The default is the validation seeds every "
        "table here uses; another base (≥ 10⁹, so never a training seed) gives fresh "
        "layouts for a held-out check of anything tuned on the usual ones.",
    ),
]
VideoOpt = Annotated[
    int,
    typer.Option(
        "--video",
        min=0,
        help="Write an MP4 of the first N flights of each cell to OUT/videos/ (camera | "
        "depth the policy saw | top view with the path so far, the action under them; one "
        "frame per step). 0: none.",
    ),
]
DensitySweepOpt = Annotated[
    bool,
    typer.Option(
        "--density-sweep",
        help="Instead of the validation scenes: scene-random with 10, 20, 30, 40 columns.",
    ),
]
BaselinesOpt = Annotated[
    bool,
    typer.Option(
        "--baselines/--no-baselines",
        help="Add the random and APF baselines to the table (same seeds).",
    ),
]


def eval_command(
    targets: TargetsArg = None,
    flights: FlightsOpt = 100,
    scenes: ScenesOpt = "random,crowded,horizontal",
    max_steps: MaxStepsOpt = 200,
    depth: DepthOpt = "gt",
    escape: EscapeOpt = False,
    escape_reading: EscapeReadingOpt = "goal-line",
    shield: ShieldOpt = False,
    guide: GuideOpt = False,
    seed_base: SeedBaseOpt = 1_000_000_000,  # EVAL_SEED_BASE (not imported: --help stays light)
    density_sweep: DensitySweepOpt = False,
    video: VideoOpt = 0,
    baselines: BaselinesOpt = True,
    out: OutOpt = None,
    run: RunOpt = "default",
    zenoh_config: ZenohConfigOpt = None,
    connect: ConnectOpt = None,
    mode: ModeOpt = None,
    torch_threads: ThreadsOpt = 1,
) -> None:
    """Validation flights on fixed seeds (disjoint from training): the tables 4.4–4.6."""
    import torch

    from actors.eval.campaign import CampaignRequest, RequestError, run_campaign
    from actors.policies import PolicyError
    from common.depth_client import DepthRejected, DepthUnavailable
    from common.zenoh_setup import ZenohSetupError

    targets = list(targets or [])
    suffix = "-density" if density_sweep else "-escape" if escape else ""
    suffix += "-shield" * shield + "-guide" * guide
    try:
        request = CampaignRequest(
            targets=tuple(targets),
            baselines=baselines,
            flights=flights,
            scenes=_parse_scenes(scenes),
            max_steps=max_steps,
            depth=depth,
            escape=escape,
            density_sweep=density_sweep,
            out=out or _default_out(targets, suffix),
            run=run,
            zenoh_config=zenoh_config,
            connect=tuple(connect or ()),
            mode=mode,
            escape_readings=tuple(r.strip() for r in escape_reading.split(",") if r.strip()),
            shield=shield,
            guide=guide,
            seed_base=seed_base,
            video=video,
        )
    except RequestError as exc:
        raise typer.BadParameter(str(exc), param_hint=exc.option) from None
    torch.set_num_threads(torch_threads)
    try:
        run_campaign(request)
    except (PolicyError, DepthUnavailable, DepthRejected, ZenohSetupError) as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(2) from None


def compare_command(
    runs: Annotated[
        list[str],
        typer.Argument(help="Run folders (runs/<run>/) or eval results.json files to compare."),
    ],
    out: Annotated[
        Path, typer.Option("--out", help="Folder for compare.md and compare.png.")
    ] = Path("runs/compare"),
    window: Annotated[
        int, typer.Option("--window", min=1, help="Episodes in the reward-curve window.")
    ] = 100,
) -> None:
    """One table and one figure across runs: their eval results and reward curves."""
    from actors.eval.compare import CompareError, compare_runs

    try:
        compare_runs([Path(r) for r in runs], out, window)
    except CompareError as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(2) from None
