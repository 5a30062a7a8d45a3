"""Supervision (issue 21, part 1): the restart policy on hand-computed numbers, and a real
`oda up` (CartPole, `--depth gt`, tiny chunks) whose actor, depth service and learner are
each SIGKILLed mid-run: each comes back, is counted, and the learner's updates keep
rising — the learner's from its last checkpoint."""

from __future__ import annotations

import signal
import sys

import psutil
import pytest

from common import metric_names as M
from common.app.run_cli import _depthsvc_command
from common.app.supervisor import Child, Supervisor
from common.app.up import UpConfig, run_up
from common.restarts import CrashLog, RestartPolicy


def test_backoff_doubles_for_a_child_that_crashes_soon_after_its_start():
    policy = RestartPolicy(max_crashes=5, window_s=60, base_delay_s=0.5, max_delay_s=1.5)
    log = CrashLog(policy)  # healthy_s 30: a crash within 30 s of a start is a loop
    assert log.crashed(0.0, "a", ran_s=1) == 0.5  # 0.5 · 2⁰
    assert log.crashed(2.0, "a", ran_s=1) == 1.0  # 0.5 · 2¹
    assert log.crashed(4.0, "b", ran_s=1) == 0.5  # another child: its own streak
    assert log.crashed(6.0, "a", ran_s=1) == 1.5  # 0.5 · 2² = 2.0, capped at 1.5
    assert log.crashed(50.0, "a", ran_s=40) == 0.5  # ran 40 s: not a loop, base delay


def test_more_than_k_crashes_of_a_role_in_the_window_give_up():
    log = CrashLog(RestartPolicy(max_crashes=1, window_s=60, base_delay_s=2.0))
    assert log.crashed(0.0, "a") == 2.0
    assert log.crashed(61.0, "b") == 2.0  # the crash at 0 left the window: 1 inside
    assert log.recent() == 1
    assert log.crashed(70.0, "a") is None  # two inside [10, 70], of any children
    assert log.describe() == "more than 1 crashes in 1 min"


def test_a_bad_policy_is_refused_by_name():
    with pytest.raises(ValueError, match="window_s > 0"):
        RestartPolicy(window_s=0)


def test_a_clean_exit_ends_the_run_and_is_not_a_crash(tmp_path):
    sup = Supervisor(tmp_path, RestartPolicy())
    sup.start(Child("job", lambda: [sys.executable, "-c", "pass"]))
    sup.procs["job"].wait()
    assert sup.tend() == ("job exited by itself (code 0): the run is over", False)
    assert sup.restarts() == {"job": 0}


def test_a_crash_beyond_the_limit_fails_naming_the_child_and_its_log(tmp_path):
    sup = Supervisor(tmp_path, RestartPolicy(max_crashes=1, base_delay_s=0.0))
    sup.start(Child("svc", lambda: [sys.executable, "-c", "raise SystemExit(3)"]))
    sup.procs["svc"].wait()
    assert sup.tend(now=0.0) is None and sup.restarting("svc")  # crash 1 of 1: restarted
    assert sup.tend(now=0.0) is None and sup.restarts() == {"svc": 1}
    sup.procs["svc"].wait()
    why, failed = sup.tend(now=1.0)
    log = tmp_path / "svc.log"
    assert (
        failed
        and why == f"svc exited unexpectedly (code 3): more than 1 crashes in 10 min; see {log}"
    )


def _name_of(proc: psutil.Process) -> str | None:
    cmd = proc.cmdline()
    return cmd[cmd.index("--name") + 1] if "--name" in cmd else None


def _find(run: str, *words: str) -> psutil.Process | None:
    """The live process of this run whose command line holds every word."""
    for p in psutil.process_iter(["cmdline", "status"]):
        cmd = p.info["cmdline"] or []
        alive = p.info["status"] != psutil.STATUS_ZOMBIE
        if alive and run in cmd and all(w in cmd for w in words):
            return p
    return None


@pytest.mark.slow
def test_each_role_sigkilled_mid_run_comes_back_and_training_goes_on(tmp_path):
    run = "chaos"
    cfg = UpConfig(
        run=run, actors=2, minutes=3, env="CartPole-v1", depth="gt", runs_dir=tmp_path,
        learner_args=("--min-fill=32", "--capacity=4000", "--checkpoint-every=1"),
        actor_args=("--chunk-steps=4",), restart_learner=True,
        restart=RestartPolicy(max_crashes=2, window_s=60, base_delay_s=0.2),
        services=(("depthsvc", _depthsvc_command("onnx")),),  # the real service, unused by gt
    )  # fmt: skip
    plan = [  # (what to kill, the words that find it, restarts seen once it is back)
        ("actor", ("actor", "--name"), 1),  # one actor child of the tree
        ("depthsvc", ("depthsvc",), 2),
        ("learner", ("learner",), 3),
    ]
    seen: list[tuple[str, int, int]] = []  # (victim, updates before, updates after)
    state: dict = {"before": None, "name": None}

    def tick(row: dict, _elapsed: float) -> None:
        updates = row.get(M.UPDATES) or 0
        if not plan:
            return
        victim, words, restarts_after = plan[0]
        if state["before"] is None:  # kill once the learner trains (and checkpointed)
            ready = updates > 20 and any((tmp_path / run / "checkpoints").glob("ckpt-*"))
            if ready and (proc := _find(run, *words)) is not None:
                state["name"] = _name_of(proc) if victim == "actor" else state["name"]
                proc.send_signal(signal.SIGKILL)
                state["before"] = updates
        elif row.get(M.RESTARTS) == restarts_after and updates > state["before"]:
            if victim == "actor":  # it came back under its own name
                assert _find(run, "actor", "--name", state["name"]) is not None
            seen.append((victim, state["before"], updates))
            plan.pop(0)
            state["before"] = None

    stop_when_done = _StopWhen(lambda: not plan)
    result = run_up(cfg, stop_when_done.wrap(tick), stop_when_done.event)
    assert not result.failed, result.reason
    assert [v for v, _, _ in seen] == ["actor", "depthsvc", "learner"], (seen, result.reason)
    assert all(after > before for _, before, after in seen)
    assert result.restarts == {"learner": 1, "actors": 0, "depthsvc": 1}
    assert result.last_row[M.RESTARTS] == 3  # + the actor tree's own restarts/actor: 1
    logs = tmp_path / run / "logs"
    assert "resumed from" in (logs / "learner.log").read_text()  # it continued the checkpoint
    said = [ln for ln in (logs / "actors.log").read_text().splitlines() if "oda actor:" in ln]
    assert said == [
        f"oda actor: actor {state['name']} exited with code -9 (SIGKILL); restarting it in "
        "0.5 s (crash 1 of at most 2 in 1 min)"  # the tree: the run's K and M, its own backoff
    ]


class _StopWhen:
    """A stop event set by the tick once `done()` holds."""

    def __init__(self, done) -> None:
        import threading

        self.done, self.event = done, threading.Event()

    def wrap(self, tick):
        def wrapped(row: dict, elapsed: float) -> None:
            tick(row, elapsed)
            if self.done():
                self.event.set()

        return wrapped
