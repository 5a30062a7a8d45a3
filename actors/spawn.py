"""Start N actor processes from one `oda actor --count N` and watch them.

Each child is `python -m common.app.cli actor --count 1 --index i --of N --name a<i>-<hex> ...`
with the parent's options (torch threads 1 by default, so N actors share a machine); the
parent picks the names so that it can name a child in its messages (a teacher's, with
`--teacher`: t<i>-<hex>). SIGINT/SIGTERM to the
parent is passed on to every child, which drains its backlog and exits (exit 0). A child
that exits non-zero on its own (a crash, a SIGKILL) is named in one line, the others are
stopped (SIGTERM, SIGKILL after `grace_s`), and the parent exits non-zero, so that
whoever watches the parent (`oda up`, a supervisor) learns of it at once.
"""

from __future__ import annotations

import secrets
import signal
import subprocess
import sys
import time

GRACE_S = 10.0  # SIGTERM → SIGKILL; a stopped actor drains its backlog for ≤ 2 s first
POLL_S = 0.1


def actor_command(
    shared: list[str], index: int, of: int, seed: int | None, name: str | None = None
) -> list[str]:
    """The command line of one actor process."""
    cmd = [sys.executable, "-m", "common.app.cli", "actor", "--count", "1", *shared]
    cmd += ["--index", str(index), "--of", str(of)]
    if name is not None:
        cmd += ["--name", name]
    if seed is not None:
        cmd += ["--seed", str(seed)]
    return cmd


def child_name(prefix: str, index: int) -> str:
    """A child's name: <prefix><index>-<4 hex>, the form of ActorConfig.actor_name."""
    return f"{prefix}{index}-{secrets.token_hex(2)}"


def spawn_actors(
    shared: list[str],
    count: int,
    index: int,
    of: int,
    seed: int | None,
    grace_s: float = GRACE_S,
    prefix: str = "a",
) -> int:
    """Run `count` actors (indices index..index+count-1) until they all exit, a stop is
    asked (0 unless a child failed), or one fails (its code; signals as 128 + signum).
    `prefix`: the names' first letter (a: students, t: teachers)."""
    procs: dict[str, subprocess.Popen] = {}
    stopping = False

    def forward(signum: int, _frame: object) -> None:
        nonlocal stopping
        stopping = True
        _terminate(procs.values())

    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, forward)
    for i in range(count):
        if stopping:
            break
        name = child_name(prefix, index + i)
        child_seed = None if seed is None else seed + 1000 * i
        procs[name] = subprocess.Popen(actor_command(shared, index + i, of, child_seed, name))
    while True:
        if not stopping and (failed := _first_failure(procs)) is not None:
            _stop_failed(procs, *failed, grace_s)
            return failed[1] if failed[1] > 0 else 128 - failed[1]
        if all(p.poll() is not None for p in procs.values()):
            break
        time.sleep(POLL_S)
    # all done, or a stop asked: a child that our SIGTERM caught before it set its own
    # handler (code < 0) stopped as asked
    return max((p.returncode for p in procs.values() if p.returncode > 0), default=0)


def _first_failure(procs: dict[str, subprocess.Popen]) -> tuple[str, int] | None:
    """(name, exit code) of a child that exited non-zero, if any."""
    for name, p in procs.items():
        if p.poll() not in (None, 0):
            return name, p.returncode
    return None


def _stop_failed(procs: dict[str, subprocess.Popen], name: str, code: int, grace_s: float) -> None:
    others = sum(p.poll() is None for p in procs.values())
    how = f" ({signal.Signals(-code).name})" if -code in signal.valid_signals() else ""
    print(
        f"oda actor: actor {name} exited with code {code}{how}; "
        f"stopping the other {others} actor(s)",
        file=sys.stderr,
        flush=True,
    )
    _stop_all(procs.values(), grace_s)


def _terminate(procs) -> None:
    for p in procs:
        if p.poll() is None:
            p.send_signal(signal.SIGTERM)


def _stop_all(procs, grace_s: float) -> None:
    """SIGTERM every running child, SIGKILL whatever still runs after `grace_s`."""
    procs = list(procs)
    _terminate(procs)
    deadline = time.monotonic() + grace_s
    for p in procs:
        try:
            p.wait(max(0.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()
