"""`oda imitate`: planner flights, a clone, DAgger rounds (common/app/imitate.py).
Only typer at module level, so `oda --help` stays fast."""

from __future__ import annotations

from contextlib import nullcontext
from pathlib import Path
from typing import Annotated

import typer

from common.options import ConnectOpt, RunOpt, ThreadsOpt


def imitate_command(
    out: Annotated[
        Path, typer.Argument(help="Folder for the pipeline's files; a second run resumes it.")
    ],
    flights: Annotated[
        int, typer.Option("--flights", min=1, help="Planner flights the first clone learns from.")
    ] = 500,
    rounds: Annotated[
        int,
        typer.Option(
            "--rounds", min=0, help="DAgger rounds after the first clone (3: the shipped best)."
        ),
    ] = 3,
    round_flights: Annotated[
        int,
        typer.Option(
            "--round-flights", min=1, help="Flights a round's student flies, planner-labelled."
        ),
    ] = 500,
    seed_base: Annotated[
        int,
        typer.Option(
            "--seed-base",
            min=0,
            help="The first training seed; each step flies the next block (below 10⁹).",
        ),
    ] = 0,
    depth: Annotated[
        str,
        typer.Option(
            "--depth",
            help="Frames recorded and learnt from: gt (the simulator's depth) or svc (the "
            "depth service's; one is started unless --connect names one). Fly the result "
            "with the same --depth.",
        ),
    ] = "gt",
    memory: Annotated[
        int,
        typer.Option(
            "--memory",
            min=0,
            help="Map-memory sectors in every recording, so the clones have the memory "
            "(actors/map_memory.py; 16: 22.5° sectors); 0: none.",
        ),
    ] = 0,
    epochs: Annotated[int, typer.Option("--epochs", min=1, help="Cloning passes a round.")] = 12,
    td: Annotated[
        str,
        typer.Option(
            "--td",
            help="Comma-separated algorithms (dqn, double, dueling, double-dueling) each "
            "trained offline on every file at the end, by its own 3-step TD loss plus the "
            "cloning cross-entropy (td-ALGO.safetensors; docs/RESULTS.md); empty: none.",
        ),
    ] = "",
    td_updates: Annotated[
        int, typer.Option("--td-updates", min=1, help="Updates of each --td run.")
    ] = 17_000,
    td_weight: Annotated[
        float,
        typer.Option(
            "--td-weight", min=0.0, help="λ_E: weight of the cross-entropy beside the TD loss."
        ),
    ] = 64.0,
    val_flights: Annotated[
        int, typer.Option("--val-flights", min=0, help="Flights held out for the accuracy.")
    ] = 50,
    run: RunOpt = "imitate",
    connect: ConnectOpt = None,
    torch_threads: ThreadsOpt = 1,
) -> None:
    """The recipe that flies best bare (docs/RESULTS.md "Imitation first"): the privileged
    planner flies training layouts, the thesis network is cloned on its flights, then each
    DAgger round lets the latest clone fly new layouts while the planner labels every
    state it visits, and clones again on everything. With --td, each algorithm named is
    then trained offline on every file by its own TD loss beside the cloning loss. Steps
    already done are kept."""
    if depth not in ("gt", "svc"):
        raise typer.BadParameter(f"{depth!r}: gt or svc", param_hint="--depth")
    algos = _td_algos(td)
    import torch
    from rich.progress import BarColumn, MofNCompleteColumn, TimeElapsedColumn

    from actors.demos import check_seed_range
    from actors.eval.own_depth import OwnDepthError, service_depth_source
    from actors.teacher import PrivilegedError
    from common.app import imitate
    from common.logged_progress import LoggedProgress
    from learner.clone import CloneConfig, CloneError

    cfg = imitate.ImitateConfig(
        out, flights, rounds, round_flights, seed_base, depth, memory=memory,
        clone=CloneConfig(epochs=epochs, val_flights=min(val_flights, flights - 1)),
        td=algos, td_updates=td_updates, td_weight=td_weight,
    )  # fmt: skip
    try:
        check_seed_range(seed_base, flights + rounds * round_flights)
    except PrivilegedError as exc:
        raise typer.BadParameter(str(exc), param_hint="--seed-base") from None
    torch.set_num_threads(torch_threads)
    columns = ("{task.description}", BarColumn(), MofNCompleteColumn(), TimeElapsedColumn())
    with LoggedProgress(*columns) as progress:
        task = None

        def on_step(step: imitate.Step, done: bool) -> None:
            nonlocal task
            if task is not None:
                progress.update(task, visible=False)
            if done:
                progress.console.print(f"kept  {step.label}")
                return
            total = {"record": step.flights, "clone": cfg.clone.epochs, "td": cfg.td_updates}[
                step.kind
            ]
            task = progress.add_task(step.label, total=total)

        def on_flight(event: str, records: int) -> None:
            progress.update(task, advance=1)

        def on_update(i: int) -> None:
            progress.update(task, completed=i)

        def on_epoch(row: dict) -> None:
            acc = row["val_accuracy"]
            progress.update(task, advance=1)
            progress.console.print(f"      epoch {row['epoch']}: loss {row['loss']:.3f}" + (f", held-out accuracy {acc:.3f}" if acc is not None else ""))  # fmt: skip

        try:
            frames = (service_depth_source(run, list(connect or ()), out / "depthsvc.log", "imitate")
                      if depth == "svc" else nullcontext(None))  # fmt: skip
            with frames as source:
                summary = imitate.run(cfg, source, on_step, on_flight, on_epoch, on_update)
        except OwnDepthError as exc:
            raise typer.BadParameter(str(exc), param_hint="--connect") from None
        except CloneError as exc:
            raise typer.BadParameter(
                f"{exc}: give more --flights", param_hint="--flights"
            ) from None
    for row in summary["steps"]:
        if "successes" in row:
            extra = f", agreement {row['agreement']}" if "agreement" in row else ""
            typer.echo(f"{Path(row['file']).name}: {row['successes']}/{row['flights']} goals{extra}")  # fmt: skip
    final = imitate.final_policy(cfg)
    typer.echo(f"policy: {final}  (fly it: oda eval {final} --depth {depth})")
    for algo in algos:
        typer.echo(f"{algo}: {cfg.out / f'td-{algo}.safetensors'}")


def _td_algos(text: str) -> tuple[str, ...]:
    """--td's algorithms, each known and named once."""
    from learner.dqn import VARIANTS

    algos = tuple(a.strip() for a in text.split(",") if a.strip())
    unknown = [a for a in algos if a not in VARIANTS]
    if unknown or len(set(algos)) != len(algos):
        what = f"unknown {', '.join(unknown)}" if unknown else "an algorithm named twice"
        raise typer.BadParameter(f"{text!r}: {what}; give some of {', '.join(VARIANTS)}", param_hint="--td")  # fmt: skip
    return algos
