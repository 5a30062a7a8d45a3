"""Shared typer option aliases, so every command spells the same option the same way."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

RunOpt = Annotated[
    str,
    typer.Option(
        "--run",
        help="Run name: every key lives under oda/<run>/. Several runs can share one network.",
    ),
]
ZenohConfigOpt = Annotated[
    Path | None,
    typer.Option(
        "--zenoh-config",
        help="A Zenoh JSON5 config file; --connect/--listen/--mode override it.",
        exists=True,
        dir_okay=False,
    ),
]
ConnectOpt = Annotated[
    list[str] | None,
    typer.Option(
        "--connect", help="Zenoh endpoint to connect to, e.g. tcp/10.0.0.5:7447. Repeatable."
    ),
]
ListenOpt = Annotated[
    list[str] | None,
    typer.Option(
        "--listen", help="Zenoh endpoint to listen on, e.g. tcp/0.0.0.0:7447. Repeatable."
    ),
]
ModeOpt = Annotated[
    str | None,
    typer.Option(
        "--mode", help="Zenoh mode: peer, client or router (default: peer, or the config file's)."
    ),
]
ThreadsOpt = Annotated[
    int,
    typer.Option(
        "--torch-threads",
        min=1,
        help="torch intra-op threads for this process (1 where processes share a machine).",
    ),
]
ConnectTimeoutOpt = Annotated[
    float,
    typer.Option(
        "--connect-timeout",
        min=0.0,
        help="Seconds to wait at start for a peer at --connect to come up (0: do not wait).",
    ),
]

# The linear ε schedule of eq. 4.12 (table 4.3), spelled the same for learner, actors and up.
EpsStartOpt = Annotated[
    float, typer.Option("--eps-start", min=0.0, max=1.0, help="ε at step 0 (eq. 4.12).")
]
EpsEndOpt = Annotated[
    float, typer.Option("--eps-end", min=0.0, max=1.0, help="Final ε (table 4.3).")
]
EpsDecayStepsOpt = Annotated[
    int,
    typer.Option(
        "--eps-decay-steps",
        min=0,
        help="Learner steps (transitions inserted) over which ε decays linearly (eq. 4.12).",
    ),
]
MaxRestartsOpt = Annotated[
    int,
    typer.Option(
        "--max-restarts",
        min=0,
        help="A crashed child (an actor, the depth service; the learner with "
        "--restart-learner) is restarted with exponential backoff; one role crashing more "
        "than this many times within --restart-window stops the run (0: no restarts).",
    ),
]
RestartWindowOpt = Annotated[
    float,
    typer.Option(
        "--restart-window",
        min=0.01,
        help="Minutes over which --max-restarts counts a role's crashes (a sliding window).",
    ),
]
