"""The dynamic batcher alone: batch closing rules, the bounded queue, errors, stop."""

from __future__ import annotations

import threading
import time

import pytest
from waiting import wait_until

from depthsvc.batcher import BatcherConfig, DynamicBatcher, Job


class Recorder:
    """A batch handler that records batches and can be held shut to build a backlog."""

    def __init__(self) -> None:
        self.batches: list[list[int]] = []
        self.started_at: list[float] = []
        self.gate = threading.Event()
        self.gate.set()
        self.cond = threading.Condition()

    def __call__(self, jobs: list[Job[int]]) -> None:
        self.gate.wait(10)
        with self.cond:
            self.started_at.append(time.monotonic())
            self.batches.append([j.payload for j in jobs])
            self.cond.notify_all()

    def wait_jobs(self, n: int, timeout: float = 5.0) -> None:
        with self.cond:
            ok = self.cond.wait_for(lambda: sum(map(len, self.batches)) >= n, timeout)
        assert ok, f"only {self.batches} after {timeout} s"


def test_backlog_is_split_into_full_batches_in_fifo_order() -> None:
    rec = Recorder()
    batcher = DynamicBatcher(BatcherConfig(max_batch=4, max_delay_s=0.5, queue_size=20), rec)
    for i in range(10):
        assert batcher.submit(i)
    batcher.start()
    rec.wait_jobs(10)
    batcher.stop()
    assert rec.batches == [[0, 1, 2, 3], [4, 5, 6, 7], [8, 9]]


def test_jobs_already_past_the_delay_run_without_waiting_again() -> None:
    rec = Recorder()
    rec.gate.clear()  # the first batch blocks in the handler while the rest age
    batcher = DynamicBatcher(BatcherConfig(max_batch=2, max_delay_s=0.4, queue_size=8), rec)
    for i in range(3):
        batcher.submit(i)
    batcher.start()
    time.sleep(0.5)  # ageing the queued job past max_delay (the condition under test)
    opened = time.monotonic()
    rec.gate.set()
    rec.wait_jobs(3)
    batcher.stop()
    assert rec.batches == [[0, 1], [2]]
    assert rec.started_at[1] - opened < 0.25  # job 2 was late already: no new 0.4 s wait


def test_lone_job_waits_for_max_delay_then_runs() -> None:
    rec = Recorder()
    batcher = DynamicBatcher(BatcherConfig(max_batch=8, max_delay_s=0.15), rec).start()
    t0 = time.monotonic()
    batcher.submit(7)
    rec.wait_jobs(1)
    waited = rec.started_at[0] - t0
    batcher.stop()
    assert rec.batches == [[7]]
    assert 0.14 <= waited < 0.6


def test_jobs_arriving_within_the_delay_share_one_batch() -> None:
    rec = Recorder()
    batcher = DynamicBatcher(BatcherConfig(max_batch=8, max_delay_s=0.3), rec).start()
    for i in range(3):
        batcher.submit(i)
        time.sleep(0.02)  # spacing the arrivals, not synchronising: they all land in 0.3 s
    rec.wait_jobs(3)
    batcher.stop()
    assert rec.batches == [[0, 1, 2]]


def test_full_batch_runs_before_the_deadline() -> None:
    rec = Recorder()
    batcher = DynamicBatcher(BatcherConfig(max_batch=2, max_delay_s=5.0), rec).start()
    t0 = time.monotonic()
    batcher.submit(1)
    batcher.submit(2)
    rec.wait_jobs(2)
    batcher.stop()
    assert rec.batches == [[1, 2]]
    assert rec.started_at[0] - t0 < 1.0


def test_queue_is_bounded_and_refuses_past_it() -> None:
    rec = Recorder()
    rec.gate.clear()  # hold the first batch inside the handler
    batcher = DynamicBatcher(BatcherConfig(max_batch=1, max_delay_s=0.0, queue_size=3), rec)
    batcher.start()
    assert batcher.submit(0)
    assert wait_until(lambda: batcher.depth() == 0, 5, 0.005)  # the worker took job 0
    accepted = [batcher.submit(i) for i in range(1, 7)]
    assert accepted == [True, True, True, False, False, False]
    assert batcher.depth() == 3
    rec.gate.set()
    rec.wait_jobs(4)
    batcher.stop()
    assert rec.batches == [[0], [1], [2], [3]]


def test_handler_error_is_reported_and_the_worker_goes_on() -> None:
    failed: list[tuple[list[int], str]] = []
    seen: list[int] = []
    done = threading.Event()

    def handle(jobs: list[Job[int]]) -> None:
        if jobs[0].payload == 0:
            raise RuntimeError("boom")
        seen.extend(j.payload for j in jobs)
        done.set()

    def on_error(jobs: list[Job[int]], exc: BaseException) -> None:
        failed.append(([j.payload for j in jobs], str(exc)))

    batcher = DynamicBatcher(BatcherConfig(max_batch=1, max_delay_s=0.0), handle, on_error)
    batcher.start()
    batcher.submit(0)
    batcher.submit(1)
    assert done.wait(5)
    batcher.stop()
    assert failed == [([0], "boom")]
    assert seen == [1]


def test_stop_hands_back_the_jobs_never_run() -> None:
    rec = Recorder()
    batcher = DynamicBatcher(BatcherConfig(max_batch=4, queue_size=8), rec)
    for i in range(3):
        batcher.submit(i)
    leftovers = batcher.stop()  # never started: all three are handed back to be answered
    assert [j.payload for j in leftovers] == [0, 1, 2]
    assert not batcher.submit(9)


@pytest.mark.parametrize("kwargs", [{"max_batch": 0}, {"max_delay_s": -1.0}, {"queue_size": 0}])
def test_config_rejects_nonsense(kwargs: dict) -> None:
    with pytest.raises(ValueError):
        BatcherConfig(**kwargs)
