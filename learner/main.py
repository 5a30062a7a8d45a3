"""Run the learner as a process: threads, signals, the Zenoh session, a status line.

The learner's own thread runs `Learner.run`; the main thread handles SIGINT/SIGTERM (a
clean stop writes a last checkpoint) and prints a status line every few seconds.
"""

from __future__ import annotations

import signal
import threading

from rich.console import Console

from common import metric_names as M
from learner.learner import Learner, LearnerConfig

STATUS_EVERY_S = 5.0


def status_line(m: dict) -> str:
    def f(key: str, fmt: str = "{:.3g}") -> str:
        v = m.get(key)
        return "–" if v is None else fmt.format(v)

    done, target = m.get(M.PRETRAIN_UPDATES) or 0, m.get(M.PRETRAIN_TARGET) or 0
    pretraining = f"pre-training {done}/{target} on demonstrations  " if done < target else ""
    return pretraining + (
        f"updates {f(M.UPDATES, '{}')} ({f(M.UPDATES_PER_S, '{:.1f}')}/s)  "
        f"inserts {f(M.INSERTS, '{}')} ({f(M.INSERTS_PER_S, '{:.0f}')}/s)  "
        f"replay {f(M.REPLAY_FILL, '{:.1%}')}  loss {f(M.TD_LOSS)}  Q {f(M.Q_VALUES)}  "
        f"ε {f(M.EPSILON, '{:.2f}')}  v{f(M.POLICY_VERSION, '{}')}  "
        f"episodes {f(M.EPISODES, '{}')} return {f(M.EPISODIC_RETURN, '{:.1f}')} "
        f"success {f(M.SUCCESS_RATE, '{:.0%}')}  rejected {f(M.REJECTED, '{}')}"
    )


def run_learner(cfg: LearnerConfig, zopts, torch_threads: int) -> int:
    """The `oda learner` process; returns the exit code."""
    import torch

    from learner.allocator import keep_freed_memory

    keep_freed_memory()  # before the replay and the first update allocate
    torch.set_num_threads(torch_threads)
    console = Console(stderr=True)
    stop = threading.Event()
    previous = {
        sig: signal.signal(sig, lambda *_: stop.set()) for sig in (signal.SIGINT, signal.SIGTERM)
    }
    try:
        return _serve(cfg, zopts, console, stop)
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def _serve(cfg: LearnerConfig, zopts, console: Console, stop: threading.Event) -> int:
    from common.zenoh_setup import ZenohSetupError, open_session
    from learner.envspec import EnvSpecError
    from learner.learner import LearnerError

    if cfg.prefault_replay and not cfg.resume:
        console.print(f"allocating the replay buffer ({cfg.dqn.capacity:,} transitions) …")
    try:
        with open_session(zopts) as session, Learner(cfg, session) as learner:
            if learner.resume_note:  # one line: which checkpoint was unusable, which is used
                console.print(f"[yellow]checkpoint:[/] {learner.resume_note}")
            where = f"resumed from {learner.resumed_from}" if learner.resumed_from else "new run"
            console.print(
                f"learner run={cfg.run} algo={learner.dqn_cfg.algo} env={cfg.env_id} ({where})"
            )
            failure: list[BaseException] = []

            def work() -> None:
                try:
                    learner.run(stop)
                except Exception as exc:  # reported below; the exit code says it failed
                    failure.append(exc)

            worker = threading.Thread(target=work, name="learner")
            worker.start()
            while worker.is_alive():
                worker.join(STATUS_EVERY_S)
                console.print(status_line(learner.stats.frozen), soft_wrap=True)
            stop.set()
            console.print(f"stopping: last checkpoint into {learner.ckpt_dir}")
        console.print(f"resume with: oda learner --resume {cfg.run}")
        if failure:
            console.print(f"oda learner: the training loop failed: {failure[0]!r}")
            return 1
        return 0
    except (LearnerError, EnvSpecError, ZenohSetupError) as exc:
        console.print(f"oda learner: {exc}")
        return 2
