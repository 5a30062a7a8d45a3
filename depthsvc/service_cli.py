"""`oda depthsvc`: the batched depth-inference service.

Only typer at module level (so `oda --help` stays fast); torch and Zenoh load inside the
command.
"""

from __future__ import annotations

import os
import socket
from pathlib import Path
from typing import Annotated

import typer

from common import metric_names as M
from common.options import ConnectOpt, ListenOpt, ModeOpt, RunOpt, ThreadsOpt, ZenohConfigOpt
from depthsvc.depth_cli import BackendOpt

depthsvc_app = typer.Typer()

# The batching defaults (the benchmark imports them, so it measures what users get). A
# lone request waits at most 1 ms for company: one actor's decision loop stays ≥ 100 Hz,
# and under load the batch fills from the backlog anyway (bench/bench_depthsvc.py).
DEFAULT_MAX_BATCH = 16
DEFAULT_MAX_DELAY_MS = 1.0
DEFAULT_QUEUE_SIZE = 64


def default_replica() -> str:
    """host-pid: unique per process, readable in `oda top`."""
    host = "".join(c if c.isalnum() or c in "-_." else "-" for c in socket.gethostname())
    return f"{host or 'host'}-{os.getpid()}"


@depthsvc_app.callback(invoke_without_command=True)
def depthsvc(
    run: RunOpt = "default",
    replica: Annotated[
        str | None,
        typer.Option(help="Replica id: serves oda/<run>/depth/<replica> (default: <host>-<pid>)."),
    ] = None,
    checkpoint: Annotated[
        Path | None,
        typer.Option(
            help="Depth checkpoint (.safetensors); default: the shipped model.",
            exists=True,
            dir_okay=False,
        ),
    ] = None,
    max_batch: Annotated[
        int, typer.Option(min=1, max=256, help="Most frames in one forward pass.")
    ] = DEFAULT_MAX_BATCH,
    max_delay_ms: Annotated[
        float,
        typer.Option(min=0.0, max=1000.0, help="Longest the oldest request waits for company."),
    ] = DEFAULT_MAX_DELAY_MS,
    queue_size: Annotated[
        int,
        typer.Option(min=1, max=100_000, help="Requests that may wait; past it: 'overloaded'."),
    ] = DEFAULT_QUEUE_SIZE,
    backend: BackendOpt = "onnx",
    torch_threads: ThreadsOpt = 1,
    zenoh_config: ZenohConfigOpt = None,
    connect: ConnectOpt = None,
    listen: ListenOpt = None,
    mode: ModeOpt = None,
) -> None:
    """Serve depth maps for RGB frames, batching concurrent requests (Ctrl-C stops)."""
    from common import keys
    from common.zenoh_setup import ZenohOptions, ZenohSetupError

    replica = replica or default_replica()
    try:
        keys.check_name(run, "run")
        keys.check_name(replica, "replica")
    except ValueError as exc:
        raise typer.BadParameter(str(exc)) from None
    zopts = ZenohOptions(zenoh_config, tuple(connect or ()), tuple(listen or ()), mode)
    try:
        serve(
            run, replica, checkpoint, max_batch, max_delay_ms, queue_size, torch_threads, zopts,
            backend,
        )  # fmt: skip
    except ZenohSetupError as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(2) from None


def serve(
    run: str,
    replica: str,
    checkpoint: Path | None,
    max_batch: int,
    max_delay_ms: float,
    queue_size: int,
    torch_threads: int,
    zopts: object,
    backend: str = "onnx",
) -> None:
    """Load the model, open Zenoh, serve until SIGINT/SIGTERM."""
    import signal
    import threading

    from rich.console import Console

    from common.zenoh_setup import open_session
    from depthsvc.batcher import BatcherConfig
    from depthsvc.checkpoint import CheckpointError
    from depthsvc.predictor import DepthPredictor
    from depthsvc.service import DepthService, ServiceConfig

    console = Console(stderr=True)
    try:
        predictor = DepthPredictor.load(checkpoint, torch_threads=torch_threads, backend=backend)
    except (CheckpointError, OSError, ValueError) as exc:
        console.print(f"error: cannot load depth checkpoint: {exc}")
        raise SystemExit(2) from None
    batching = BatcherConfig(max_batch, max_delay_ms / 1000.0, queue_size)
    config = ServiceConfig(run=run, replica=replica, batching=batching)
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    with open_session(zopts) as session, DepthService(session, predictor, config) as service:
        console.print(
            f"depthsvc {replica}: serving {service.key} with model {predictor.version} "
            f"({backend}) "
            f"(max batch {max_batch}, max delay {max_delay_ms:g} ms, queue {queue_size})"
        )
        try:
            while not stop.wait(10.0):
                m = service.metrics()
                console.print(
                    f"{m[M.SVC_REQUESTS_PER_S]:.1f} req/s, mean batch {m[M.SVC_BATCH_SIZE_MEAN]:.1f}, "
                    f"p99 queue {m[M.SVC_QUEUE_MS_P99]:.1f} ms, infer {m[M.SVC_INFER_MS_P99]:.1f} ms, "
                    f"overloaded {m[M.SVC_ERRORS + '/overloaded']}"
                )
        except KeyboardInterrupt:
            pass
    console.print(f"depthsvc {replica}: stopped")
