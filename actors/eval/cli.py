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
    str | None,
    typer.Option(
        "--depth",
        help="Depth source: gt (the simulator's depth) or svc (the depth service). Default: "
        "the one the run trained on (its up.json), else gt. With svc and no --connect / "
        "--zenoh-config, a depth service is started for the evaluation (the run's backend "
        "and checkpoint) and stopped at the end.",
        show_default=False,
    ),
]
SceneFileOpt = Annotated[
    list[Path] | None,
    typer.Option(
        "--scene-file",
        help="A scene JSON file of your own (format in docs/SIMULATOR.md), or a folder of "
        "them, flown like a named scene (same seeds, tables, figure, baselines). "
        "Repeatable. Without --scenes, only the files are flown.",
        show_default=False,
    ),
]
EnvOpt = Annotated[
    str | None,
    typer.Option(
        "--env",
        help="Gymnasium env id to fly on. Default: the env the targets' run trained on "
        "(learner_config.json / up.json), else oda/UavNav-v0. On any other env (e.g. "
        "CartPole-v1) each target flies greedily for --flights episodes and the table "
        "gives mean ± s.d. return beside a random policy.",
        show_default=False,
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
    ctx: typer.Context,
    targets: TargetsArg = None,
    flights: FlightsOpt = 100,
    scenes: ScenesOpt = "random,crowded,horizontal",
    max_steps: MaxStepsOpt = 200,
    depth: DepthOpt = None,
    scene_file: SceneFileOpt = None,
    env: EnvOpt = None,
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
    """Validation flights on fixed seeds (disjoint from training): the tables 4.4–4.6
    (oda/UavNav-v0), or mean ± s.d. greedy return on any other Gymnasium env."""
    import torch

    from actors.eval.campaign import CampaignRequest, RequestError, run_campaign
    from actors.eval.own_depth import OwnDepthError, own_depth
    from actors.policies import PolicyError
    from common.depth_client import DepthRejected, DepthUnavailable
    from common.zenoh_setup import ZenohSetupError

    def given(param: str) -> bool:
        source = ctx.get_parameter_source(param)  # None or DEFAULT: left alone
        return source is not None and source.name != "DEFAULT"

    targets = list(targets or [])
    torch.set_num_threads(torch_threads)
    env_id = _env_of(targets, env)
    if not env_id.startswith("oda/"):  # CartPole-v1 and the like
        uav_only = ("scenes", "scene_file", "depth", "escape", "shield", "guide", "density_sweep")
        if asked := [f"--{p.replace('_', '-')}" for p in uav_only if given(p)]:
            raise typer.BadParameter(
                f"{', '.join(asked)}: only for oda/UavNav-v0; {env_id} flies greedily for "
                "--flights episodes",
                param_hint=asked[0],
            )
        _eval_any_env(targets, env_id, flights, seed_base, out, baselines,
                      max_steps if given("max_steps") else None)  # fmt: skip
        return
    files = _scene_files(scene_file)
    named = _parse_scenes(scenes) if given("scenes") or not files else ()
    why, run_doc = "--depth", None
    if depth is None:
        try:
            depth, why, run_doc = own_depth(targets)
        except OwnDepthError as exc:
            raise typer.BadParameter(str(exc), param_hint="--depth") from None
    suffix = "-density" if density_sweep else "-escape" if escape else ""
    suffix += "-shield" * shield + "-guide" * guide
    try:
        request = CampaignRequest(
            targets=tuple(targets),
            baselines=baselines,
            flights=flights,
            scenes=named,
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
            scene_files=tuple(files.items()),
            depth_why=why,
        )
    except RequestError as exc:
        raise typer.BadParameter(str(exc), param_hint=exc.option) from None
    try:
        if depth == "svc" and not connect and zenoh_config is None:  # nothing to reach
            _run_with_own_service(request, run_doc)
        else:
            run_campaign(request)
    except (PolicyError, DepthUnavailable, DepthRejected, ZenohSetupError, OwnDepthError) as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(2) from None


def _env_of(targets: list[str], env: str | None) -> str:
    from actors.eval.gym_eval import targets_env
    from actors.policies import PolicyError

    try:
        return targets_env(targets, env)
    except PolicyError as exc:
        raise typer.BadParameter(str(exc), param_hint="--env") from None


def _eval_any_env(targets, env_id, episodes, seed_base, out, baselines, max_steps) -> None:
    from actors.eval.gym_eval import evaluate_any_env
    from actors.policies import PolicyError

    if not targets and not baselines:
        raise typer.BadParameter("nothing to fly: give a target or drop --no-baselines")
    try:
        evaluate_any_env(targets, env_id, episodes, seed_base,
                         out or _default_out(targets, ""), baselines, max_steps)  # fmt: skip
    except PolicyError as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(2) from None


def _scene_files(paths: list[Path] | None) -> dict[str, Path]:
    from actors.eval.scene_files import SceneFileError, load_scene_files

    try:
        return load_scene_files(list(paths or []))
    except SceneFileError as exc:
        raise typer.BadParameter(str(exc), param_hint="--scene-file") from None


def _run_with_own_service(request, run_doc: dict | None) -> None:
    """The campaign with a depth service of its own (the run's backend and checkpoint)."""
    from dataclasses import replace

    from actors.eval.campaign import run_campaign
    from actors.eval.own_depth import eval_run_name, local_depth_service, service_args

    name, extra = eval_run_name(), service_args(run_doc)
    log = request.out / "depthsvc.log"
    typer.echo(f"starting a depth service for the evaluation ({' '.join(extra) or 'defaults'}; "
               f"log {log})")  # fmt: skip
    with local_depth_service(name, log, extra) as endpoint:
        why = f"{request.depth_why}; a depth service started for it"
        run_campaign(replace(request, run=name, connect=(endpoint,), depth_why=why))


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


def validate_command(
    run_name: Annotated[
        str, typer.Argument(help="The run whose checkpoints to fly (runs/<run>/checkpoints).")
    ],
    runs_dir: Annotated[
        Path, typer.Option("--runs-dir", help="Where the run folders are.", file_okay=False)
    ] = Path("runs"),
    flights: Annotated[
        int,
        typer.Option(
            "--flights",
            min=1,
            help="Bare flights per scene and checkpoint, on the validation seeds 10⁹ + i "
            "(simulator depth).",
        ),
    ] = 10,
    scenes: ScenesOpt = "random,crowded,horizontal",
    watch: Annotated[
        bool,
        typer.Option(
            "--watch/--once",
            help="--watch: keep flying each new checkpoint until stopped (Ctrl-C); --once: "
            "fly those there now and exit.",
        ),
    ] = True,
    poll: Annotated[
        float, typer.Option("--poll", min=0.5, help="Seconds between looks at the checkpoints.")
    ] = 10.0,
    torch_threads: ThreadsOpt = 1,
) -> None:
    """Fly every checkpoint of a run on unseen layouts; keep the best as
    runs/<run>/best_validation.safetensors (log: runs/<run>/validation.jsonl)."""
    import signal
    import threading

    import torch

    from actors.eval.validate import BEST_NAME, LOG_NAME, ValidateConfig, Validator, mean_success

    run_dir = runs_dir / run_name
    if not (run_dir / "checkpoints").is_dir() and not watch:
        raise typer.BadParameter(f"no checkpoints under {run_dir}", param_hint="RUN_NAME")
    try:
        cfg = ValidateConfig(flights=flights, scenes=_parse_scenes(scenes), poll_s=poll)
    except ValueError as exc:
        raise typer.BadParameter(str(exc), param_hint="--scenes") from None
    torch.set_num_threads(torch_threads)
    validator = Validator(run_dir, cfg)

    def show(record: dict) -> None:
        best = validator.best
        cells = " · ".join(f"{s} {v:.0f}%" for s, v in record["success"].items())
        typer.echo(
            f"{record['checkpoint']} (updates {record['updates']}): {cells} · mean "
            f"{mean_success(record):.1f}% · best {best['checkpoint']} {mean_success(best):.1f}%",
        )

    if not watch:
        for record in validator.step():
            show(record)
    else:
        stop = threading.Event()
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, lambda *_: stop.set())
        typer.echo(f"watching {run_dir / 'checkpoints'} · {flights} flights a scene · Ctrl-C stops")
        validator.watch(stop, show)
    if validator.best is not None:
        typer.echo(
            f"best: {validator.best['checkpoint']} → {run_dir / BEST_NAME} (log {run_dir / LOG_NAME})"
        )
