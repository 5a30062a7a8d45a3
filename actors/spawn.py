"""Run `oda actor`: one actor in this process, or N actor processes watched.

`run_actors(cfg, process, count)` is what the command calls. With `count` 1 the actor runs
here (`run_actor`). With more, each child is `python -m common.app.cli actor --count 1
--index i --of N --name a<i>-<hex> ...`, its options derived from the parent's config
(actors/argv.py; torch threads 1 by default, so N actors share a machine) and its seed
seed + 1000·i; the parent picks the names so that it can name a child in its messages (a
teacher's, with `--teacher`: t<i>-<hex>). SIGINT/SIGTERM to the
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
from dataclasses import replace

from actors.actor import ActorConfig
from actors.argv import ActorProcess, actor_command
from common import metric_names as M

GRACE_S = 10.0  # SIGTERM → SIGKILL; a stopped actor drains its backlog for ≤ 2 s first
POLL_S = 0.1


def run_actors(cfg: ActorConfig, process: ActorProcess, count: int = 1) -> int:
    """`oda actor --count <count>`: actors cfg.index.. of cfg.count; returns the exit code."""
    if count == 1:
        return run_actor(cfg, process)
    return spawn_children(cfg, process, count)


def run_actor(cfg: ActorConfig, process: ActorProcess) -> int:
    """One actor in this process until it is stopped (SIGINT/SIGTERM) or its budget is
    spent: 0; 2 if it cannot start; 1 if the depth service stayed away too long."""
    import threading

    import torch

    from actors.actor import Actor, ActorSetupError
    from common.depth_client import DepthUnavailable
    from common.zenoh_setup import ZenohSetupError, open_session

    torch.set_num_threads(process.torch_threads)
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    try:
        with open_session(process.zenoh) as session:
            actor = Actor(cfg, session, stop)
            _say(f"actor {actor.name}: {cfg.env_id} ({actor.source.name}) on run {cfg.run!r}")
            final = actor.run()
    except (ZenohSetupError, ActorSetupError) as exc:
        _say(f"error: {exc}")
        return 2
    except DepthUnavailable as exc:  # the outage limit passed: a runtime failure, not bad input
        _say(f"error: actor {actor.name}: {exc}")
        return 1
    _say(
        f"actor {actor.name}: {final.get(M.ENV_STEPS)} steps, {final.get(M.EPISODES)} episodes, "
        f"chunks acked {final.get(M.CHUNKS_ACKED)}/{final.get(M.CHUNKS_SUBMITTED)}"
    )
    return 0


def child_name(prefix: str, index: int) -> str:
    """A child's name: <prefix><index>-<4 hex>, the form of ActorConfig.actor_name."""
    return f"{prefix}{index}-{secrets.token_hex(2)}"


def child_config(cfg: ActorConfig, i: int) -> ActorConfig:
    """The i-th child of `cfg`: index cfg.index + i, seed + 1000·i, a name of its own."""
    index = cfg.index + i
    prefix = "a" if cfg.teacher == "none" else "t"  # a teacher's: t<index>-<hex>
    return replace(
        cfg,
        name=child_name(prefix, index),
        index=index,
        seed=None if cfg.seed is None else cfg.seed + 1000 * i,
        exploration=replace(cfg.exploration, index=index),
    )


def spawn_children(
    cfg: ActorConfig, process: ActorProcess, count: int, grace_s: float = GRACE_S
) -> int:
    """Run `count` actors (indices cfg.index..cfg.index+count-1) until they all exit, a
    stop is asked (0 unless a child failed), or one fails (its code; signals as 128 + signum)."""
    return _watch([child_config(cfg, i) for i in range(count)], process, grace_s)


def _watch(children: list[ActorConfig], process: ActorProcess, grace_s: float) -> int:
    procs: dict[str, subprocess.Popen] = {}
    stopping = False

    def forward(signum: int, _frame: object) -> None:
        nonlocal stopping
        stopping = True
        _terminate(procs.values())

    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, forward)
    for child in children:
        if stopping:
            break
        procs[child.name] = subprocess.Popen(actor_command(child, process))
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


def _say(line: str) -> None:
    print(line, file=sys.stderr, flush=True)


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
