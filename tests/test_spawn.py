"""`oda actor --count 2` watches its real child processes (CartPole-v1, no learner): past
--max-restarts a child that dies is named, the other is stopped and the parent exits
non-zero at once; a SIGTERM to the parent still stops every child with exit 0. (A child
restarted under its name and counted: tests/test_supervision.py, inside `oda up`.)"""

from __future__ import annotations

import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import psutil
import pytest
from waiting import wait_for

from actors.spawn import GRACE_S, child_name
from common import zenoh_setup as zs

REPO = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.slow


class Parent:
    """`oda actor --count 2` against an endpoint where no learner listens."""

    def __init__(self, *extra: str, env: str = "CartPole-v1") -> None:
        cmd = [sys.executable, "-m", "common.app.cli", "actor", "--count", "2"]
        cmd += ["--env", env, "--run", "spawn-test", "--connect-timeout", "0"]
        cmd += ["--connect", zs.loopback(zs.free_port()), *extra]
        self.env = env
        self.proc = subprocess.Popen(cmd, cwd=REPO, stderr=subprocess.PIPE, text=True)
        self.lines: list[str] = []  # the parent's and the children's stderr
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        for line in self.proc.stderr:
            self.lines.append(line.rstrip())

    def children_acting(self) -> dict[str, psutil.Process]:
        """name → child process, once both children have started their actor loop."""
        started = [ln for ln in self.lines if ln[:7] in ("actor a", "actor t") and self.env in ln]
        if len(started) < 2:
            return {}
        kids = psutil.Process(self.proc.pid).children()
        return {k.cmdline()[k.cmdline().index("--name") + 1]: k for k in kids}

    def exited(self) -> int | None:
        return self.proc.poll()

    def close(self) -> None:
        for p in psutil.Process(self.proc.pid).children() if self.exited() is None else []:
            p.kill()
        self.proc.kill()
        self.proc.wait()
        self._reader.join(5)


@pytest.fixture
def parent():
    p = Parent("--max-restarts", "0")
    yield p
    p.close()


def test_past_max_restarts_a_killed_child_stops_the_others_and_the_parent_fails(parent):
    kids = wait_for(parent.children_acting, 60, "both actors acting")
    (victim, victim_proc), (other, other_proc) = sorted(kids.items())
    victim_proc.send_signal(signal.SIGKILL)
    t0 = time.monotonic()
    wait_for(lambda: parent.exited() is not None, 15, "the parent to exit")
    assert parent.exited() == 128 + signal.SIGKILL
    assert time.monotonic() - t0 < GRACE_S  # the other one stopped on SIGTERM, drained
    assert not other_proc.is_running() and not victim_proc.is_running()
    parent._reader.join(5)
    said = [ln for ln in parent.lines if ln.startswith("oda actor:")]
    assert said == [
        f"oda actor: actor {victim} exited with code -9 (SIGKILL): more than 0 crashes in "
        "10 min; stopping the other 1 actor(s)"
    ]
    assert any(ln.startswith(f"actor {other}: ") and "steps" in ln for ln in parent.lines)


def test_sigterm_to_the_parent_stops_all_children_cleanly(parent):
    kids = wait_for(parent.children_acting, 60, "both actors acting")
    parent.proc.send_signal(signal.SIGTERM)
    wait_for(lambda: parent.exited() is not None, 15, "the parent to exit")
    assert parent.exited() == 0
    assert not any(k.is_running() for k in kids.values())
    parent._reader.join(5)
    assert not any(ln.startswith("oda actor:") for ln in parent.lines)
    for name in kids:  # each drained and said goodbye (its final line)
        assert any(ln.startswith(f"actor {name}: ") and "steps" in ln for ln in parent.lines)


def test_child_names_say_student_or_teacher():
    assert re.fullmatch(r"a3-[0-9a-f]{4}", child_name("a", 3))
    assert re.fullmatch(r"t0-[0-9a-f]{4}", child_name("t", 0))


def test_teacher_children_get_the_teacher_and_a_teachers_name():
    parent = Parent("--teacher", "planner", "--index", "2", env="oda/UavNav-v0")
    try:
        kids = wait_for(parent.children_acting, 90, "both teachers acting")
        assert sorted(n[:3] for n in kids) == ["t2-", "t3-"]
        for kid in kids.values():
            cmd = kid.cmdline()
            assert cmd[cmd.index("--teacher") + 1] == "planner"
        parent.proc.send_signal(signal.SIGTERM)
        wait_for(lambda: parent.exited() is not None, 20, "the parent to exit")
        assert parent.exited() == 0
    finally:
        parent.close()
