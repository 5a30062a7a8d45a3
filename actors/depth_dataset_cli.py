"""`oda depth dataset`: the command; the rendering lives in actors/depth_dataset.py.

Registered by common/cli.py under the `depth` group (depthsvc never imports actors).
Only typer at module level, so `oda --help` stays fast.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer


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
) -> None:
    """Render depth training flights: frames, K, poses; GT depth for val/test only.

    The defaults keep flights ≥ 0.6 m from surfaces and turn at ~2 m; `--look-ahead 0.6
    --turn-within 0.3 --min-clearance 0.4` renders close approaches (docs/DEPTH.md)."""
    from rich.progress import Progress

    from actors.depth_dataset import DatasetConfig, build_dataset, scene_plan

    cfg = DatasetConfig(
        str(out),
        train_scenes,
        val_scenes,
        test_scenes,
        frames,
        look_ahead_m=look_ahead,
        turn_within_m=turn_within,
        min_clearance_m=min_clearance,
    )
    with Progress() as bar:
        task = bar.add_task("rendering scenes", total=len(scene_plan(cfg)))
        root = build_dataset(cfg, on_scene=lambda _: bar.advance(task))
    typer.echo(f"data set written to {root} (index {root / 'dataset.json'})")
