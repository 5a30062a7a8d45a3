"""`oda demos`: record the planner teacher's flights to a file, add the map memory to
one, and read one back.

Imports only typer at module level (`oda --help` stays fast); the work is in
actors/demos.py and common/demos.py.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from common.options import ThreadsOpt

demos_app = typer.Typer(no_args_is_help=True)


@demos_app.command("record")
def record_command(
    out: Annotated[Path, typer.Argument(help="The demonstration file to write (.safetensors).")],
    flights: Annotated[
        int, typer.Option("--flights", min=1, help="Planner flights to record, one seed each.")
    ] = 500,
    seed_base: Annotated[
        int,
        typer.Option(
            "--seed-base",
            min=0,
            help="Flight i flies seed seed_base + i; training seeds only (below 10⁹): "
            "the planner reads the true layout.",
        ),
    ] = 0,
    scene: Annotated[
        str, typer.Option("--scene", help="UavNav scene to fly (train: the training mix).")
    ] = "train",
    reward: Annotated[
        str,
        typer.Option(
            "--reward",
            help="The rewards stored: thesis (table 4.2) or route (the route-progress "
            "reward); record with the reward of the run that will load the file.",
        ),
    ] = "thesis",
    depth: Annotated[
        str,
        typer.Option(
            "--depth",
            help="Frames recorded: gt (the simulator's depth) or svc (the depth service's, "
            "what --depth svc runs learn from: the one at --connect, or one started for "
            "the recording, its log beside OUT).",
        ),
    ] = "gt",
    memory: Annotated[
        int,
        typer.Option(
            "--memory",
            min=0,
            help="Map-memory sectors appended to each goal vector (actors/map_memory.py), "
            "for a student trained with the same --memory; 0: none.",
        ),
    ] = 0,
    flown_by: Annotated[
        Path | None,
        typer.Option(
            "--flown-by",
            help="DAgger: this policy's weights fly (e.g. a clone's) and the planner labels "
            "every state they visit; the records keep the flown actions and the planner's "
            "labels (expert). Default: the planner flies.",
            dir_okay=False,
            exists=True,
        ),
    ] = None,
    beta: Annotated[
        float,
        typer.Option(
            "--beta", min=0.0, max=1.0, help="--flown-by: the share of steps the planner flies."
        ),
    ] = 0.0,
    run: Annotated[
        str, typer.Option("--run", help="svc: the run whose depth service answers.")
    ] = "default",
    connect: Annotated[
        list[str] | None,
        typer.Option(
            "--connect",
            help="svc: the depth service's endpoint, e.g. tcp/127.0.0.1:7447; none: one "
            "is started on a free loopback port for the recording.",
        ),
    ] = None,
    torch_threads: ThreadsOpt = 1,
) -> None:
    """Fly the privileged planner teacher and write its flights as demonstrations for
    `oda learner --demos FILE --pretrain-updates K` (DQfD's pre-training, or cloning);
    with --flown-by, a policy flies and the planner labels its states (DAgger)."""
    if depth not in ("gt", "svc"):
        raise typer.BadParameter(f"{depth!r} is not gt or svc", param_hint="--depth")
    if out.suffix != ".safetensors":
        raise typer.BadParameter(f"{str(out)!r}: name the file *.safetensors", param_hint="OUT")
    from rich.progress import BarColumn, MofNCompleteColumn, TimeRemainingColumn

    from actors.demos import check_seed_range, record_demos
    from actors.route_reward import REWARDS
    from actors.sim.scenes import SCENES
    from actors.teacher import PrivilegedError
    from common.logged_progress import LoggedProgress

    if reward not in REWARDS:
        raise typer.BadParameter(f"{reward!r} is not one of {', '.join(REWARDS)}", param_hint="--reward")  # fmt: skip
    if scene not in SCENES:
        raise typer.BadParameter(f"{scene!r} is not one of {', '.join(SCENES)}", param_hint="--scene")  # fmt: skip
    try:
        check_seed_range(seed_base, flights)
    except PrivilegedError as exc:
        raise typer.BadParameter(str(exc), param_hint="--seed-base") from None
    student = _student(flown_by, memory, torch_threads) if flown_by is not None else None
    who = "student flights" if student is not None else "planner flights"
    columns = ("{task.description}", BarColumn(), MofNCompleteColumn(), TimeRemainingColumn())
    goals = 0
    with LoggedProgress(*columns) as progress:
        task = progress.add_task(who, total=flights)

        def on_flight(event: str, records: int) -> None:
            nonlocal goals
            goals += event == "goal"
            progress.update(task, advance=1, description=f"{who} ({goals} goal, {records:,} records)")  # fmt: skip

        if depth == "gt":
            meta = record_demos(out, flights, seed_base, scene, reward, on_flight,
                                memory=memory, student=student, beta=beta)  # fmt: skip
        else:
            meta = _record_with_service(out, flights, seed_base, scene, reward, on_flight, memory, student, beta, run, connect)  # fmt: skip
    typer.echo(
        f"{out}: {meta['records']} records of {meta['flights']} flights "
        f"({meta['events']}), {meta['cpu_s']} CPU-s"
    )


def _student(weights: Path, memory: int, torch_threads: int):
    """The DAgger student: a Q-network policy whose map memory matches --memory."""
    import torch

    from actors.policies import PolicyError, load_qnet_policy

    torch.set_num_threads(torch_threads)
    try:
        student = load_qnet_policy(weights)
    except PolicyError as exc:
        raise typer.BadParameter(str(exc), param_hint="--flown-by") from None
    if student.memory_sectors != memory:
        raise typer.BadParameter(
            f"{weights} has {student.memory_sectors} map-memory sectors: give --memory {student.memory_sectors}",
            param_hint="--memory",
        )  # fmt: skip
    return student


def _record_with_service(out, flights, seed_base, scene, reward, on_flight, memory, student, beta, run, connect):  # fmt: skip
    """record_demos with the depth service's frames: the service at --connect, or one
    started for the recording (its log beside OUT)."""
    from actors.demos import record_demos
    from actors.eval.own_depth import OwnDepthError, service_depth_source
    from common.zenoh_setup import ZenohSetupError

    log = out.with_suffix(".depthsvc.log")
    if not connect:
        typer.echo(f"starting a depth service for the recording (log {log})")
    try:
        with service_depth_source(run, list(connect or ()), log, "recorder") as source:
            return record_demos(out, flights, seed_base, scene, reward, on_flight,
                                source=source, memory=memory, student=student, beta=beta)  # fmt: skip
    except (ZenohSetupError, OwnDepthError) as exc:
        raise typer.BadParameter(str(exc), param_hint="--connect") from None


@demos_app.command("remember")
def remember_command(
    source: Annotated[
        Path, typer.Argument(help="A demonstration file recorded without --memory.", dir_okay=False)
    ],
    out: Annotated[Path, typer.Option("--out", help="The file to write (.safetensors).")],
    memory: Annotated[
        int,
        typer.Option("--memory", min=1, help="Map-memory sectors to append to each goal vector."),
    ] = 16,
) -> None:
    """Add the map memory to a file recorded without it: every vector gets the memory a
    `--memory` recording of the same flights would have stored (built from the file's own
    frames and goals), so a memory student learns from flights already flown."""
    if out.suffix != ".safetensors":
        raise typer.BadParameter(f"{str(out)!r}: name the file *.safetensors", param_hint="--out")
    if out.resolve() == source.resolve():
        raise typer.BadParameter("write to another file: the source is kept", param_hint="--out")
    from actors.demos import remember_demos
    from common.demos import DemoFileError, read_demos, write_demos

    try:
        demos = read_demos(source)
        arrays, meta = remember_demos(demos, memory)
    except (DemoFileError, ValueError) as exc:
        raise typer.BadParameter(str(exc), param_hint="SOURCE") from None
    write_demos(out, arrays, meta)
    typer.echo(
        f"{out}: {len(demos):,} records of {meta.get('flights', '?')} flights, memory {memory}"
    )


@demos_app.command("info")
def info_command(
    path: Annotated[Path, typer.Argument(help="A demonstration file (oda demos record).")],
) -> None:
    """What a demonstration file holds: its metadata, records and actions."""
    import numpy as np

    from common.demos import DemoFileError, read_demos

    try:
        demos = read_demos(path)
    except DemoFileError as exc:
        raise typer.BadParameter(str(exc), param_hint="PATH") from None
    for key, value in sorted(demos.meta.items()):
        typer.echo(f"{key:<10} {value}")
    a = demos.arrays
    taken = a["actions"][~a["first"]]
    counts = np.bincount(taken, minlength=int(taken.max(initial=0)) + 1)
    typer.echo(f"{'frames':<10} {a['frames'].dtype}{list(a['frames'].shape)}")
    typer.echo(f"{'episodes':<10} {int(a['first'].sum())}, transitions {demos.transitions}")
    typer.echo(f"{'actions':<10} " + " ".join(f"{i}:{n}" for i, n in enumerate(counts.tolist())))
