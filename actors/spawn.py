"""Start N actor processes from one `oda actor --count N` and wait for them.

Each child is `python -m common.cli actor --count 1 --index i --of N ...` with the parent's
options (torch threads 1 by default, so N actors share a machine). SIGINT/SIGTERM to the
parent is passed on to every child, which drains its backlog and exits.
"""

from __future__ import annotations

import signal
import subprocess
import sys


def actor_command(shared: list[str], index: int, of: int, seed: int | None) -> list[str]:
    """The command line of one actor process."""
    cmd = [sys.executable, "-m", "common.cli", "actor", "--count", "1", *shared]
    cmd += ["--index", str(index), "--of", str(of)]
    if seed is not None:
        cmd += ["--seed", str(seed)]
    return cmd


def spawn_actors(shared: list[str], count: int, index: int, of: int, seed: int | None) -> int:
    """Run `count` actors (indices index..index+count-1) until they all exit; the worst rc."""
    procs = [
        subprocess.Popen(
            actor_command(shared, index + i, of, None if seed is None else seed + 1000 * i)
        )
        for i in range(count)
    ]

    def forward(signum: int, _frame: object) -> None:
        for p in procs:
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)

    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, forward)
    codes = [p.wait() for p in procs]
    return max(codes, default=0)
