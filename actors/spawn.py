"""Run `oda actor`: one actor in this process, or N actor processes watched.

`run_actors(cfg, process, count)` is what the command calls. With `count` 1 the actor runs
here (`run_actor`). With more, each child is `python -m common.app.cli actor --count 1
--index i --of N --name a<i>-<hex> ...`, its options derived from the parent's config
(actors/argv.py; torch threads 1 by default, so N actors share a machine) and its seed
seed + 1000·i; the parent picks the names so that it can name a child in its messages (a
teacher's, with `--teacher`: t<i>-<hex>). SIGINT/SIGTERM to the
parent is passed on to every child, which drains its backlog and exits (exit 0); a child
that exits 0 by itself has spent its budget and stays down. A child that exits non-zero on
its own (a crash, a SIGKILL) is named in one line and restarted, under the same name and
config, after the restart policy's backoff (common/restarts.py); the learner sees a new
stream (a new incarnation). When the actors crash more than `--max-restarts` times within
`--restart-window`, the others are stopped (SIGTERM, SIGKILL after `grace_s`) and the
parent exits non-zero, so that whoever watches it (`oda up`) learns of it at once. The
restarts are counted on the parent's own metrics queryable (`restarts/actor`, role
`supervisor`).
"""

from __future__ import annotations

import secrets
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import replace

from actors.actor import ActorConfig
from actors.argv import ActorProcess, actor_command
from common import metric_names as M
from common.restarts import CrashLog, RestartPolicy

GRACE_S = 10.0  # SIGTERM → SIGKILL; a stopped actor drains its backlog for ≤ 2 s first
POLL_S = 0.1


def run_actors(
    cfg: ActorConfig, process: ActorProcess, count: int = 1, policy: RestartPolicy | None = None
) -> int:
    """`oda actor --count <count>`: actors cfg.index.. of cfg.count; returns the exit code."""
    if count == 1:
        return run_actor(cfg, process)
    return spawn_children(cfg, process, count, policy=policy)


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
    cfg: ActorConfig,
    process: ActorProcess,
    count: int,
    grace_s: float = GRACE_S,
    policy: RestartPolicy | None = None,
) -> int:
    """Run `count` actors (indices cfg.index..cfg.index+count-1), restarting any that crash,
    until they all exit cleanly, a stop is asked (0), or the role crashes more than the
    policy allows (the last crash's code; signals as 128 + signum)."""
    children = [child_config(cfg, i) for i in range(count)]
    role = "actor" if cfg.teacher == "none" else "teacher"
    watch = Watch(children, process, grace_s, policy or RestartPolicy(), role)
    with _serve_restarts(process, cfg, watch):
        return watch.run()


class Watch:
    """The children of one `oda actor --count N`: started, restarted, stopped."""

    def __init__(
        self,
        children: list[ActorConfig],
        process: ActorProcess,
        grace_s: float,
        policy: RestartPolicy,
        role: str,
    ) -> None:
        self.configs = {c.name: c for c in children}
        self.process, self.grace_s, self.role = process, grace_s, role
        self.crashes = CrashLog(policy)
        self.procs: dict[str, subprocess.Popen] = {}
        self.due: dict[str, float] = {}  # name → when its restart is due (backoff)
        self.started: dict[str, float] = {}  # name → when it last started (monotonic)
        self.stopping = False

    def snapshot(self) -> dict:
        return {f"{M.RESTARTS}/{self.role}": self.crashes.restarts}

    def run(self) -> int:
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, self._forward)
        for name in self.configs:
            if self.stopping:
                break
            self._start(name)
        while not self.stopping:
            if (gave_up := self._tend()) is not None:
                return gave_up
            if not self.due and all(p.poll() is not None for p in self.procs.values()):
                break  # every actor finished its budget
            time.sleep(POLL_S)
        for p in self.procs.values():
            p.wait()
        # all done, or a stop asked: a child that our SIGTERM caught before it set its own
        # handler (code < 0) stopped as asked; one waiting for its restart crashed earlier
        codes = [p.returncode for n, p in self.procs.items() if n not in self.due]
        return max((c for c in codes if c > 0), default=0)

    def _forward(self, signum: int, _frame: object) -> None:
        self.stopping = True
        _terminate(self.procs.values())

    def _start(self, name: str) -> None:
        self.procs[name] = subprocess.Popen(actor_command(self.configs[name], self.process))
        self.started[name] = time.monotonic()

    def _tend(self) -> int | None:
        """Restart what is due; note new crashes. The exit code when giving up."""
        now = time.monotonic()
        for name, at in list(self.due.items()):
            if now >= at and not self.stopping:
                del self.due[name]
                self._start(name)
                self.crashes.restarts += 1
        for name, p in self.procs.items():
            code = p.poll()
            if code in (None, 0) or name in self.due:
                continue
            delay = self.crashes.crashed(now, name, now - self.started[name])
            how = f" ({signal.Signals(-code).name})" if -code in signal.valid_signals() else ""
            if delay is None:
                others = sum(q.poll() is None for q in self.procs.values())
                _say(
                    f"oda actor: actor {name} exited with code {code}{how}: "
                    f"{self.crashes.describe()}; stopping the other {others} actor(s)"
                )
                _stop_all(self.procs.values(), self.grace_s)
                return code if code > 0 else 128 - code
            _say(
                f"oda actor: actor {name} exited with code {code}{how}; restarting it in "
                f"{delay:.1f} s (crash {self.crashes.recent()} of at most "
                f"{self.crashes.policy.max_crashes} in {self.crashes.policy.window_s / 60:g} min)"
            )
            self.due[name] = now + delay
        return None


@contextmanager
def _serve_restarts(process: ActorProcess, cfg: ActorConfig, watch: Watch) -> Iterator[None]:
    """The restart count on `oda/<run>/metrics/supervisor/<role>s-<index>`, over a session
    that does not wait for a peer (the learner may come up later); none if it cannot open."""
    from common.metrics import serve_metrics
    from common.zenoh_setup import ZenohSetupError, open_session

    try:
        with open_session(replace(process.zenoh, connect_timeout_s=0)) as session:
            ident = f"{watch.role}s-{cfg.index}"
            with serve_metrics(session, cfg.run, M.SUPERVISOR, ident, watch.snapshot):
                yield
    except ZenohSetupError as exc:
        _say(f"oda actor: restarts are not served as metrics: {exc}")
        yield


def _say(line: str) -> None:
    # one write of the whole line: siblings share the parent's stderr, and print()'s
    # separate write of the newline let two children's lines run together
    sys.stderr.write(line + "\n")
    sys.stderr.flush()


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
