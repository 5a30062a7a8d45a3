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


def test_backoff_doubles_within_the_window_and_gives_up_after_k_crashes():
    log = CrashLog(RestartPolicy(max_crashes=3, window_s=60, base_delay_s=0.5, max_delay_s=1.5))
    assert log.crashed(0.0) == 0.5  # 0.5 · 2⁰
    assert log.crashed(10.0) == 1.0  # 0.5 · 2¹
    assert log.crashed(20.0) == 1.5  # 0.5 · 2² = 2.0, capped at 1.5
    assert log.crashed(30.0) is None  # a 4th crash within 60 s: more than K = 3
    assert log.describe() == "more than 3 crashes in 1 min"


def test_crashes_older_than_the_window_are_forgotten():
    log = CrashLog(RestartPolicy(max_crashes=1, window_s=60, base_delay_s=2.0))
    assert log.crashed(0.0) == 2.0
    assert log.crashed(61.0) == 2.0  # the crash at 0 left the window: n = 1 again
    assert log.recent() == 1
    assert log.crashed(70.0) is None  # two inside [10, 70]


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


def _find(run: str, *words: str) -> psutil.Process | None:
    """The live process of this run whose command line holds every word."""
    for p in psutil.process_iter(["cmdline"]):
        cmd = p.info["cmdline"] or []
        if run in cmd and all(w in cmd for w in words):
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
    state = {"before": None}

    def tick(row: dict, _elapsed: float) -> None:
        updates = row.get(M.UPDATES) or 0
        if not plan:
            return
        victim, words, restarts_after = plan[0]
        if state["before"] is None:  # kill once the learner trains (and checkpointed)
            ready = updates > 20 and any((tmp_path / run / "checkpoints").glob("ckpt-*"))
            if ready and (proc := _find(run, *words)) is not None:
                proc.send_signal(signal.SIGKILL)
                state["before"] = updates
        elif row.get(M.RESTARTS) == restarts_after and updates > state["before"]:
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
    learner_log = (tmp_path / run / "logs" / "learner.log").read_text()
    assert "resumed from" in learner_log  # the second learner continued the checkpoint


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
