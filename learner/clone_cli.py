"""`oda demos clone`: behaviour cloning of demonstration files into a Q-network
(learner/clone.py). Only typer at module level, so `oda --help` stays fast."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from common.options import ThreadsOpt


def clone_command(
    demos: Annotated[
        list[Path],
        typer.Argument(help="Demonstration files (oda demos record), DAgger files among them."),
    ],
    out: Annotated[
        Path, typer.Option("--out", help="The policy's weights to write (.safetensors).")
    ],
    epochs: Annotated[int, typer.Option("--epochs", min=1, help="Passes over the records.")] = 12,
    lr: Annotated[float, typer.Option("--lr", min=0.0, help="Adam's learning rate.")] = 3e-4,
    algo: Annotated[
        str, typer.Option("--algo", help="The network head: dqn (the thesis's) or dueling.")
    ] = "dqn",
    val_flights: Annotated[
        int,
        typer.Option(
            "--val-flights", min=0, help="The last file's last N flights, held out for accuracy."
        ),
    ] = 50,
    seed: Annotated[int, typer.Option("--seed", help="Seed of the init and the order.")] = 0,
    torch_threads: ThreadsOpt = 1,
) -> None:
    """Train a Q-network to pick the demonstrator's action (cross-entropy on its outputs);
    a DAgger file teaches the planner's labels. Fly the result with `oda eval OUT`, or
    label its flights with `oda demos record --flown-by OUT` for the next DAgger round."""
    if out.suffix != ".safetensors":
        raise typer.BadParameter(f"{str(out)!r}: name the file *.safetensors", param_hint="--out")
    import torch
    from rich.progress import BarColumn, MofNCompleteColumn, TimeElapsedColumn

    from common.demos import DemoFileError
    from common.logged_progress import LoggedProgress
    from learner.clone import CloneConfig, CloneError, clone

    torch.set_num_threads(torch_threads)
    cfg = CloneConfig(epochs=epochs, lr=lr, algo=algo, val_flights=val_flights, seed=seed)
    columns = ("{task.description}", BarColumn(), MofNCompleteColumn(), TimeElapsedColumn())
    try:
        with LoggedProgress(*columns) as progress:
            task = progress.add_task("cloning", total=epochs)

            def on_epoch(row: dict) -> None:  # a line each epoch: logs see it too
                acc = row["val_accuracy"]
                held = f", held-out accuracy {acc:.3f}" if acc is not None else ""
                progress.update(task, advance=1)
                progress.console.print(f"epoch {row['epoch']}: loss {row['loss']:.3f}{held}")

            result = clone(demos, cfg, on_epoch)
    except DemoFileError as exc:
        raise typer.BadParameter(str(exc), param_hint="DEMOS") from None
    except CloneError as exc:
        raise typer.BadParameter(str(exc)) from None
    result.save(out, algo, [str(p) for p in demos])
    typer.echo(
        f"{out}: cloned {result.transitions:,} transitions of {len(demos)} files, "
        f"{result.cpu_s:.0f} CPU-s; fly it: oda eval {out}"
    )
