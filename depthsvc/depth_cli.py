"""`oda depth ...`: train and evaluate the self-supervised depth model.

(`oda depth dataset` renders the data set; it lives in actors/, registered by common/app/cli.py.)
Only typer is imported at module level; torch is imported inside the commands.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from common.options import ThreadsOpt

depth_app = typer.Typer(no_args_is_help=True)

DataOpt = Annotated[
    Path,
    typer.Option("--data", help="Data set root written by `oda depth dataset`.", file_okay=False),
]


def _fail(message: str) -> None:
    typer.echo(f"error: {message}", err=True)
    raise typer.Exit(2)


@depth_app.command("train")
def train_command(
    data: DataOpt = Path("data/depth"),
    out: Annotated[
        Path, typer.Option("--out", help="Run folder: depth.safetensors + state.safetensors.")
    ] = Path("runs/depth/weighted"),
    weights: Annotated[
        str, typer.Option("--weights", help="Scale weights of eq. 3.20: weighted or equal.")
    ] = "weighted",
    pose: Annotated[
        str,
        typer.Option(
            "--pose",
            help="T_t→r from: odometry (the flight's poses), straight (no turn, |t| straight "
            "ahead from the known speed: a first stage for --init), net (fig. 3.7: the pose "
            "network, |t| from the known speed) or net-planar (the same, restricted to level "
            "flight: yaw and the horizontal direction).",
        ),
    ] = "odometry",
    steps: Annotated[int, typer.Option("--steps", min=1, help="Optimiser steps.")] = 2000,
    batch: Annotated[int, typer.Option("--batch", min=1, help="Triplets per step.")] = 8,
    width: Annotated[
        float, typer.Option("--width", min=0.05, max=1.0, help="Channel multiplier (1 = thesis).")
    ] = 0.25,
    pose_width: Annotated[
        float | None,
        typer.Option(
            "--pose-width",
            min=0.05,
            max=1.0,
            help="--pose net*: the pose network's own channel multiplier (default: --width). "
            "1 is the thesis's 16→512; at 0.25 it does not learn the turn (docs/DEPTH.md).",
        ),
    ] = None,
    full_res: Annotated[
        bool,
        typer.Option(
            "--full-res/--half-res",
            help="A fifth decoder stage predicting at the frame's own size (the four of "
            "table 3.2 stop at half size); with --init from a four-stage model it starts "
            "as that model's upsampled output. Give it again on --resume.",
        ),
    ] = False,
    strides: Annotated[
        str,
        typer.Option(
            "--strides",
            help="Time baselines, in frames, of each target's references: 1 is the thesis's "
            "t±1; 1,2 adds t±2 to the per-pixel minimum (a near surface matches at the "
            "short baseline, a far one at the long one). With --pose net* see --long-poses.",
        ),
    ] = "1",
    long_poses: Annotated[
        str,
        typer.Option(
            "--long-poses",
            help="--pose net* with --strides: the longer baselines' poses composed from the "
            "one-frame pose at constant motion, (T_t→t±1)^k (compose); read by the pose "
            "net from their own pair (pairs; it did not learn the turn: docs/DEPTH.md); or "
            "the rotation composed, (R_t→t±1)^k, and the translation direction read from "
            "the baseline's own pair (compose-turn).",
        ),
    ] = "compose",
    loss_res: Annotated[
        str,
        typer.Option(
            "--loss-res",
            help="Where the decoder scales' photometric error is computed: each at its own "
            "resolution, the frames resized to it (scale: thesis fig. 3.6 b); each with its "
            "disparity upsampled to the frame's size first (frame: Monodepth2's "
            "full-resolution multi-scale; 8x the step time); or only the finest so "
            "(finest-frame: scores the upsampled depth the service serves; 2.3x).",
        ),
    ] = "scale",
    target_crop: Annotated[
        int,
        typer.Option(
            "--target-crop",
            min=0,
            help="The depth network sees each target through a window this many columns "
            "narrower, at a random offset, while the references it is warped from stay "
            "whole: an obstacle the window's edge cuts is still in them, so the loss says "
            "how near it is (obstacles entering the frame at its edge are 40 % of the "
            "near-band error: docs/DEPTH.md). 0: the whole frame (the thesis).",
        ),
    ] = 0,
    pose_search: Annotated[
        str,
        typer.Option(
            "--pose-search",
            help="--pose net*: after the net, search each reference's yaw (turn) or yaw and "
            "translation direction (turn-direction) on the photometric error with the "
            "step's own depth, coarse to fine; one-frame references are only turned. The "
            "net cannot read the sideways drift, a long baseline's warp can (docs/DEPTH.md). "
            "none: the net's pose alone.",
        ),
    ] = "none",
    search_teach: Annotated[
        float,
        typer.Option(
            "--search-teach",
            min=0.0,
            help="--pose-search: weight of a loss pulling the pose net's one-frame rotation "
            "towards the searched one (the photometric gradient vanishes there); 0: none.",
        ),
    ] = 0.0,
    seed: Annotated[int, typer.Option("--seed", help="Seed of init, sampling, augmentation.")] = 0,
    resume: Annotated[
        bool, typer.Option("--resume/--restart", help="Continue from OUT/state.safetensors.")
    ] = True,
    init: Annotated[
        Path | None,
        typer.Option(
            "--init",
            help="Fine-tune: a fresh run (no OUT/state.safetensors yet) starts its depth "
            "network from this model, e.g. depthsvc/weights/depth.safetensors.",
            dir_okay=False,
            exists=True,
        ),
    ] = None,
    gyro_weight: Annotated[
        float,
        typer.Option(
            "--gyro-weight",
            min=0.0,
            help="--pose net*: weight of a warm-up loss pulling the pose net's rotation "
            "towards the gyro's (the flight's own rotation), annealed to 0 over "
            "--gyro-steps; 0: none.",
        ),
    ] = 0.0,
    gyro_steps: Annotated[
        int,
        typer.Option("--gyro-steps", min=0, help="Steps over which --gyro-weight anneals to 0."),
    ] = 0,
    torch_threads: ThreadsOpt = 1,
) -> None:
    """Train the depth and pose networks without ground truth (thesis sec. 3.2 B)."""
    from rich.progress import (
        BarColumn,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    from common.logged_progress import LoggedProgress
    from depthsvc.checkpoint import CheckpointError
    from depthsvc.data import DatasetError, check_strides
    from depthsvc.losses import SCALE_WEIGHTINGS
    from depthsvc.train import LONG_POSES, LOSS_RESOLUTIONS, POSE_SOURCES, TrainConfig, train

    if weights not in SCALE_WEIGHTINGS:
        raise typer.BadParameter(f"{weights!r}: choose one of {', '.join(SCALE_WEIGHTINGS)}")
    if pose not in POSE_SOURCES:
        raise typer.BadParameter(f"{pose!r}: choose one of {', '.join(POSE_SOURCES)}")
    if pose_width is not None and not pose.startswith("net"):
        raise typer.BadParameter(f"--pose-width needs --pose net or net-planar ({pose} has no pose net)")  # fmt: skip
    if gyro_weight > 0 and (not pose.startswith("net") or gyro_steps == 0):
        raise typer.BadParameter(
            "--gyro-weight needs --pose net or net-planar and --gyro-steps N > 0"
        )
    if long_poses not in LONG_POSES:
        raise typer.BadParameter(f"{long_poses!r}: {', '.join(LONG_POSES)}", param_hint="--long-poses")  # fmt: skip
    if loss_res not in LOSS_RESOLUTIONS:
        raise typer.BadParameter(f"{loss_res!r}: {', '.join(LOSS_RESOLUTIONS)}", param_hint="--loss-res")  # fmt: skip
    try:
        stride_set = tuple(int(k) for k in strides.split(","))
    except ValueError:
        raise typer.BadParameter(f"{strides!r}: frame counts separated by commas, e.g. 1,2", param_hint="--strides") from None  # fmt: skip
    try:
        check_strides(stride_set)
    except ValueError as exc:
        raise typer.BadParameter(str(exc), param_hint="--strides") from None
    cfg = TrainConfig(str(data), str(out), weights, pose, width, steps, batch, seed=seed,
                      torch_threads=torch_threads, init=str(init) if init else None,
                      gyro_weight=gyro_weight, gyro_steps=gyro_steps, pose_width=pose_width,
                      full_res=full_res, strides=stride_set, long_poses=long_poses,
                      loss_res=loss_res, target_crop=target_crop, pose_search=pose_search,
                      search_teach=search_teach)  # fmt: skip
    columns = (TextColumn("{task.description}"), BarColumn(), TextColumn("{task.completed}/{task.total}"),
               TextColumn("loss {task.fields[loss]:.4f}"), TimeElapsedColumn(), TimeRemainingColumn())  # fmt: skip
    try:
        with LoggedProgress(*columns) as bar:
            task = bar.add_task(f"train {weights}", total=steps, loss=float("nan"))

            def on_step(step: int, stats: dict) -> None:
                bar.update(task, completed=step, loss=stats["loss"])

            model = train(cfg, on_step, resume=resume)
    except (DatasetError, CheckpointError, ValueError) as exc:  # ValueError: a bad setting
        _fail(str(exc))
    typer.echo(f"model: {model}  (resume: the same command; ship: copy to depthsvc/weights/)")


BackendOpt = Annotated[
    str,
    typer.Option(
        "--backend",
        help="Forward pass: eager (the training module), folded (batch norm folded into the "
        "convolutions), compile (torch.compile), onnx (ONNX Runtime fp32), onnx-int8. Same "
        "depth up to rounding (int8: close); speeds in docs/DEPTHSVC.md.",
    ),
]


@depth_app.command("eval")
def eval_command(
    checkpoints: Annotated[
        list[str],
        typer.Argument(help="NAME=PATH of each checkpoint to compare (PATH alone: named by file)."),
    ],
    data: DataOpt = Path("data/depth"),
    split: Annotated[str, typer.Option("--split", help="Split to score: test or val.")] = "test",
    out: Annotated[
        Path,
        typer.Option(
            "--out",
            help="Folder for depth_eval.json/.md and sample PNGs (give docs/depth/... to "
            "replace a committed table).",
        ),
    ] = Path("runs/depth/eval"),
    backend: BackendOpt = "onnx",
    torch_threads: ThreadsOpt = 1,
) -> None:
    """Score checkpoints (eq. 3.21–3.25, by distance band) and write tables and samples."""
    import torch
    from rich.progress import track

    from depthsvc.checkpoint import CheckpointError
    from depthsvc.data import DatasetError
    from depthsvc.evaluate import evaluate_checkpoint, markdown_report, write_report

    torch.set_num_threads(torch_threads)
    named = [c.split("=", 1) if "=" in c else (Path(c).parent.name or c, c) for c in checkpoints]
    results = {}
    try:
        for name, path in track(named, description="evaluating"):
            results[name] = evaluate_checkpoint(
                Path(path), data, split, samples=out / f"samples_{name}.png", backend=backend
            )
    except (DatasetError, CheckpointError, ValueError) as exc:
        _fail(str(exc))
    json_path, md_path = write_report(results, out)
    typer.echo(markdown_report(results))
    typer.echo(f"wrote {json_path}, {md_path} and {out}/samples_*.png")


@depth_app.command("pose-eval")
def pose_eval_command(
    poses: Annotated[
        list[str],
        typer.Argument(
            help="NAME=PATH of each pose network (OUT/pose.safetensors of `oda depth train "
            "--pose net`; PATH alone: named by its folder)."
        ),
    ],
    data: DataOpt = Path("data/depth"),
    split: Annotated[str, typer.Option("--split", help="Split to score: test or val.")] = "test",
    out: Annotated[
        Path,
        typer.Option(
            "--out",
            help="Folder for pose_eval.json and pose_eval.md (give docs/depth/... to replace "
            "a committed table).",
        ),
    ] = Path("runs/depth/pose-eval"),
    gap: Annotated[
        int,
        typer.Option(
            "--gap",
            min=1,
            help="Frames between the two of each scored pair: 1 scores consecutive frames "
            "(the one-frame pose); k the pose net's reading of a k-frame baseline "
            "(--strides with --long-poses pairs or compose-turn).",
        ),
    ] = 1,
    torch_threads: ThreadsOpt = 1,
) -> None:
    """Score learnt pose networks (fig. 3.7) on a split's frame pairs: rotation and
    translation-direction error in degrees, beside the straight-flight prior."""
    import json

    import torch

    from depthsvc.checkpoint import CheckpointError
    from depthsvc.data import DatasetError
    from depthsvc.evaluate import evaluate_pose, pose_markdown

    torch.set_num_threads(torch_threads)
    named = [p.split("=", 1) if "=" in p else (Path(p).parent.name or p, p) for p in poses]
    try:
        results = {name: evaluate_pose(Path(path), data, split, gap=gap) for name, path in named}
    except (DatasetError, CheckpointError, ValueError) as exc:
        _fail(str(exc))
    out.mkdir(parents=True, exist_ok=True)
    (out / "pose_eval.json").write_text(json.dumps(results, indent=2) + "\n")
    (out / "pose_eval.md").write_text(pose_markdown(results))
    typer.echo(pose_markdown(results))
    typer.echo(f"wrote {out}/pose_eval.json and pose_eval.md")
