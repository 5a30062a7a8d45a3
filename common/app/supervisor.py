"""`oda up`'s children, kept running: started, restarted when they crash, stopped in order.

Each child logs to runs/<run>/logs/<name>.log and runs in a process group of its own (so
Ctrl-C reaches only `oda up`, and a crashed child's own children go down with it). On
every `tend()`:

- a child that exits 0 by itself (the learner's `--max-updates`, actors at their budget,
  a SIGTERM from outside) is not a crash: the run ends, not failed;
- a child that crashes (non-zero, or killed by a signal) comes back after the restart
  policy's backoff (common/restarts.py), its restarts counted per role (`restarts/<name>`
  on the supervisor's metrics) — unless it may not restart: the learner without
  `--restart-learner`; an actor tree (`oda actor --count N`, which restarts its own
  actors) that exits non-zero by itself, which means it gave up; or a role that crashed
  more than `--max-restarts` times within `--restart-window`. Then the run has failed,
  and the reason names the child and its log.

The learner's command is rebuilt at each start, so a restarted learner resumes from its
last checkpoint (`--resume` semantics) once one exists.
"""

from __future__ import annotations

import os
import signal
import subprocess
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from common import metric_names as M
from common.restarts import CrashLog, RestartPolicy

GROUP_GRACE_S = 5.0  # a crashed child's leftover processes: SIGTERM, then SIGKILL after this


@dataclass(frozen=True)
class Child:
    name: str
    command: Callable[[], list[str]]
    """The command line, built at each (re)start."""
    restartable: bool = True
    """Whether a crash is restarted (the learner: only with --restart-learner)."""
    supervises_itself: bool = False
    """An actor tree: a non-zero exit of its own (not a signal) means it gave up."""


class Supervisor:
    def __init__(self, log_dir: Path, policy: RestartPolicy) -> None:
        self.log_dir, self.policy = log_dir, policy
        self.children: dict[str, Child] = {}
        self.procs: dict[str, subprocess.Popen] = {}
        self.crashes: dict[str, CrashLog] = {}
        self.due: dict[str, float] = {}  # name → when its restart is due
        self.commands: dict[str, list[str]] = {}  # the last command line of each child
        self.started: dict[str, float] = {}  # name → when it last started (monotonic)
        log_dir.mkdir(parents=True, exist_ok=True)

    # ---- starting ----------------------------------------------------------------------
    def start(self, child: Child) -> None:
        self.children[child.name] = child
        self.crashes.setdefault(child.name, CrashLog(self.policy))
        cmd = self.commands[child.name] = child.command()
        with self.log_path(child.name).open("ab") as log:
            self.procs[child.name] = subprocess.Popen(
                cmd, stdout=log, stderr=subprocess.STDOUT, start_new_session=True
            )
        self.started[child.name] = time.monotonic()

    def log_path(self, name: str) -> Path:
        return self.log_dir / f"{name}.log"

    def restarts(self) -> dict[str, int]:
        return {name: log.restarts for name, log in self.crashes.items()}

    def snapshot(self) -> dict:
        """The supervisor's metrics: restarts by role (a Zenoh thread reads it)."""
        return M.by(M.RESTARTS, self.restarts())

    def restarting(self, name: str) -> bool:
        return name in self.due

    # ---- watching ----------------------------------------------------------------------
    def tend(self, now: float | None = None) -> tuple[str, bool] | None:
        """Restart what is due, look at who exited. (why the run ends, failed) or None."""
        now = time.monotonic() if now is None else now
        for name, at in list(self.due.items()):
            if now >= at:
                del self.due[name]
                self.start(self.children[name])
                self.crashes[name].restarts += 1
        for name, proc in self.procs.items():
            code = proc.poll()
            if code is None or name in self.due:
                continue
            if code == 0:
                return f"{name} exited by itself (code 0): the run is over", False
            if (why := self._crashed(name, code, now)) is not None:
                return why, True
        return None

    def _crashed(self, name: str, code: int, now: float) -> str | None:
        """Schedule the restart of a crashed child; why not, if it may not restart."""
        child, log = self.children[name], self.crashes[name]
        self._clear_group(name)
        gone = f"{name} exited unexpectedly (code {code})"
        where = f"see {self.log_path(name)}"
        if not child.restartable:
            return f"{gone}; {where}"
        if child.supervises_itself and code > 0:  # it restarts its own; it gave up
            return f"{gone}: its children crashed too often; {where}"
        delay = log.crashed(now, name, time.monotonic() - self.started[name])
        if delay is None:
            return f"{gone}: {log.describe()}; {where}"
        self.due[name] = now + delay
        return None

    def _clear_group(self, name: str) -> None:
        """A crashed child's own children (an actor tree's actors) stop with it."""
        pgid = self.procs[name].pid  # start_new_session: the group is the child's pid
        for sig, wait_s in ((signal.SIGTERM, GROUP_GRACE_S), (signal.SIGKILL, 1.0)):
            try:
                os.killpg(pgid, sig)
            except ProcessLookupError:
                return
            deadline = time.monotonic() + wait_s
            while time.monotonic() < deadline:
                try:
                    os.killpg(pgid, 0)
                except ProcessLookupError:
                    return
                time.sleep(0.05)

    # ---- stopping ----------------------------------------------------------------------
    def stop(self, name: str, timeout_s: float) -> int | None:
        """SIGTERM, wait up to timeout_s, then SIGKILL. The exit code (None: never ran)."""
        self.due.pop(name, None)  # a pending restart no longer happens
        p = self.procs.get(name)
        if p is None:
            return None
        if p.poll() is None:
            p.send_signal(signal.SIGTERM)
            try:
                return p.wait(timeout_s)
            except subprocess.TimeoutExpired:
                p.kill()
        return p.wait()
