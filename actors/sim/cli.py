"""`oda sim ...`: the simulator's commands (fly a baseline, look at a scene), and `oda depth
dataset`, which renders the depth data set (registered under `depth` by common/app/cli.py:
depthsvc never imports actors).

Only typer is imported at module level; pybullet and matplotlib load inside the commands.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

sim_app = typer.Typer(no_args_is_help=True)

SCENE_HELP = (
    "Scene: train, random, crowded, horizontal, dynamic, or a path to a scene JSON file "
    "(format in docs/SIMULATOR.md, example actors/sim/scenes/slalom.json)."
)
SceneOpt = Annotated[str, typer.Option("--scene", help=SCENE_HELP)]
DensityOpt = Annotated[
    float | None,
    typer.Option("--density", help="Columns per 100 m², 0–12 (default 4: 18 in the arena)."),
]
SeedOpt = Annotated[int, typer.Option("--seed", help="Episode i uses reset(seed=SEED+i).")]


def _scene_args(scene: str, density: float | None) -> dict:
    """A scene name or a .json path (and a density) → env kwargs; bad ones are clear errors."""
    from actors.sim.scenes import SCENES, SceneError, check_density, load_scene_file

    try:
        check_density(density)
    except SceneError as e:
        raise typer.BadParameter(str(e), param_hint="--density") from None

    if scene in SCENES:
        return {"scene": scene}
    if scene.endswith(".json") or Path(scene).exists():
        try:
            load_scene_file(scene)
        except SceneError as e:
            raise typer.BadParameter(str(e), param_hint="--scene") from None
        return {"scene_file": scene}
    raise typer.BadParameter(
        f"unknown scene {scene!r}; choose one of {', '.join(SCENES)} or a .json file",
        param_hint="--scene",
    )


@sim_app.command("fly")
def fly_command(
    scene: SceneOpt = "random",
    policy: Annotated[str, typer.Option("--policy", help="Baseline: random or apf.")] = "apf",
    episodes: Annotated[int, typer.Option("--episodes", min=1, help="Flights to fly.")] = 20,
    seed: SeedOpt = 0,
    density: DensityOpt = None,
    max_steps: Annotated[
        int, typer.Option("--max-steps", min=1, help="Step limit per flight (thesis: 80).")
    ] = 80,
    out: Annotated[
        Path, typer.Option("--out", help="Where to save the top-view PNG of the trajectories.")
    ] = Path("runs/sim/fly.png"),
    video: Annotated[
        Path | None,
        typer.Option(
            "--video",
            help="Also write an MP4 of every flight (camera | depth the policy saw | top view "
            "with the path so far, the action under them; one frame per step, 4 per second).",
        ),
    ] = None,
) -> None:
    """Fly a baseline policy; print outcome rates and save a top view of the paths."""
    from rich.console import Console
    from rich.table import Table

    from actors.sim.baselines import POLICIES
    from actors.sim.fly import EVENTS, fly, plot_flights
    from common.logged_progress import LoggedProgress

    if policy not in POLICIES:
        raise typer.BadParameter(
            f"unknown policy {policy!r}; choose one of {', '.join(POLICIES)}", param_hint="--policy"
        )
    kwargs = _scene_args(scene, density)
    with LoggedProgress(transient=True) as progress:
        task = progress.add_task(f"{policy} in {scene}", total=episodes)
        report = fly(
            policy=policy, episodes=episodes, seed=seed, density=density, max_steps=max_steps,
            on_episode=lambda f: progress.advance(task), video=video, **kwargs,
        )  # fmt: skip
    table = Table(title=f"{policy} in scene {report.scene}: {episodes} flights")
    for col in ("outcome", "rate", "mean steps"):
        table.add_column(col, justify="right")
    for e in EVENTS:
        table.add_row(e, f"{report.rate(e):.0%}", f"{report.mean_steps(e):.1f}")
    console = Console()
    console.print(table)
    console.print(f"top view saved to {plot_flights(report, out)}")
    if video is not None:
        steps = sum(f.steps for f in report.flights)
        console.print(f"video saved to {video} ({steps} frames, one a step)")


@sim_app.command("show")
def show_command(
    scene: SceneOpt = "random",
    seed: SeedOpt = 0,
    density: DensityOpt = None,
    out: Annotated[
        Path, typer.Option("--out", help="Where to save the PNG (top view, camera, depth).")
    ] = Path("runs/sim/scene.png"),
) -> None:
    """Save a scene's top view beside the start camera frame and its depth."""
    from actors.sim.show import save_scene_figure

    kwargs = _scene_args(scene, density)
    path = save_scene_figure(out, seed=seed, density=density, **kwargs)
    typer.echo(f"scene figure saved to {path}")


def dataset_command(
    out: Annotated[
        Path, typer.Option("--out", help="Data set root (resumable: finished scenes are kept).")
    ] = Path("data/depth"),
    train_scenes: Annotated[
        int, typer.Option("--train-scenes", min=1, help="Training scenes.")
    ] = 60,
    val_scenes: Annotated[int, typer.Option("--val-scenes", min=1, help="Validation scenes.")] = 4,
    test_scenes: Annotated[
        int, typer.Option("--test-scenes", min=1, help="Test scenes (held-out textures).")
    ] = 10,
    frames: Annotated[
        int, typer.Option("--frames", min=3, max=2000, help="Frames per scene (one flight).")
    ] = 40,
    look_ahead: Annotated[
        float,
        typer.Option(
            "--look-ahead",
            min=0.0,
            help="Metres ahead of the camera whose clearance decides a turn away (smaller: "
            "flights come closer to surfaces).",
        ),
    ] = 1.5,
    turn_within: Annotated[
        float,
        typer.Option(
            "--turn-within", min=0.0, help="Turn away when the look-ahead point is this close."
        ),
    ] = 0.8,
    min_clearance: Annotated[
        float,
        typer.Option(
            "--min-clearance",
            min=0.05,
            help="No frame is taken closer than this to a surface, in metres (the env's "
            "collision distance is 0.5).",
        ),
    ] = 0.6,
    thin_train: Annotated[
        int,
        typer.Option(
            "--thin-train",
            min=0,
            help="scene-thin layouts added to the training split (poles of 0.05–0.2 m "
            "radius, oblique walls, boxes); the other scenes render as without them.",
        ),
    ] = 0,
    thin_val: Annotated[
        int, typer.Option("--thin-val", min=0, help="scene-thin layouts added to validation.")
    ] = 0,
    thin_test: Annotated[
        int, typer.Option("--thin-test", min=0, help="scene-thin layouts added to the test split.")
    ] = 0,
    dt: Annotated[
        float,
        typer.Option(
            "--dt",
            min=0.02,
            max=2.0,
            help="Seconds between frames. At 0.5 a turning flight yaws 22.5° from one frame "
            "to the next; smaller: smaller motions for a learnt pose (give more --frames).",
        ),
    ] = 0.5,
    texture_banks: Annotated[
        int,
        typer.Option(
            "--texture-banks",
            min=1,
            help="Texture banks (4 textures per surface class each) the training and val "
            "scenes wear in turn; the test split always wears its own held-out bank. "
            "4 renders as the first data sets did.",
        ),
    ] = 4,
) -> None:
    """Render depth training flights: frames, K, poses; GT depth and obstacle widths for
    val/test only.

    The defaults keep flights ≥ 0.6 m from surfaces and turn at ~2 m; `--look-ahead 0.6
    --turn-within 0.3 --min-clearance 0.4` renders close approaches (docs/DEPTH.md)."""
    from actors.sim.dataset import DatasetConfig, build_dataset, scene_plan
    from common.logged_progress import LoggedProgress

    try:
        cfg = DatasetConfig(
            str(out),
            train_scenes,
            val_scenes,
            test_scenes,
            frames,
            look_ahead_m=look_ahead,
            turn_within_m=turn_within,
            min_clearance_m=min_clearance,
            thin_train_scenes=thin_train,
            thin_val_scenes=thin_val,
            thin_test_scenes=thin_test,
            dt=dt,
            texture_banks=texture_banks,
        )
    except ValueError as exc:  # a setting the config refuses (it names which)
        raise typer.BadParameter(str(exc)) from None
    with LoggedProgress() as bar:
        task = bar.add_task("rendering scenes", total=len(scene_plan(cfg)))
        root = build_dataset(cfg, on_scene=lambda _: bar.advance(task))
    typer.echo(f"data set written to {root} (index {root / 'dataset.json'})")
