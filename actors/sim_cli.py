"""`oda sim ...`: the simulator's commands (fly a baseline, look at a scene).

Only typer is imported at module level; pybullet and matplotlib load inside the commands.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

sim_app = typer.Typer(no_args_is_help=True)

SCENE_HELP = (
    "Scene: train, random, crowded, horizontal, dynamic, or a path to a scene JSON file "
    "(format in docs/SIMULATOR.md, example actors/scenes/slalom.json)."
)
SceneOpt = Annotated[str, typer.Option("--scene", help=SCENE_HELP)]
DensityOpt = Annotated[
    float | None,
    typer.Option("--density", help="Columns per 100 m², 0–12 (default 4: 18 in the arena)."),
]
SeedOpt = Annotated[int, typer.Option("--seed", help="Episode i uses reset(seed=SEED+i).")]


def _scene_args(scene: str, density: float | None) -> dict:
    """A scene name or a .json path (and a density) → env kwargs; bad ones are clear errors."""
    from actors.scenes import SCENES, SceneError, check_density, load_scene_file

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
) -> None:
    """Fly a baseline policy; print outcome rates and save a top view of the paths."""
    from rich.console import Console
    from rich.progress import Progress
    from rich.table import Table

    from actors.baselines import POLICIES
    from actors.fly import EVENTS, fly, plot_flights

    if policy not in POLICIES:
        raise typer.BadParameter(
            f"unknown policy {policy!r}; choose one of {', '.join(POLICIES)}", param_hint="--policy"
        )
    kwargs = _scene_args(scene, density)
    with Progress(transient=True) as progress:
        task = progress.add_task(f"{policy} in {scene}", total=episodes)
        report = fly(
            policy=policy, episodes=episodes, seed=seed, density=density, max_steps=max_steps,
            on_episode=lambda f: progress.advance(task), **kwargs,
        )  # fmt: skip
    table = Table(title=f"{policy} in scene {report.scene}: {episodes} flights")
    for col in ("outcome", "rate", "mean steps"):
        table.add_column(col, justify="right")
    for e in EVENTS:
        table.add_row(e, f"{report.rate(e):.0%}", f"{report.mean_steps(e):.1f}")
    console = Console()
    console.print(table)
    console.print(f"top view saved to {plot_flights(report, out)}")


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
    from actors.show import save_scene_figure

    kwargs = _scene_args(scene, density)
    path = save_scene_figure(out, seed=seed, density=density, **kwargs)
    typer.echo(f"scene figure saved to {path}")
