"""Dynamic batching: collect concurrent jobs into one forward pass, behind a bounded queue.

Pure Python (a thread and a `queue.Queue`), so it is tested without Zenoh or torch. The
policy is Sample Factory's: wait a bounded time, then run. A batch closes when it holds
`max_batch` jobs or when its *oldest* job has waited `max_delay_s`, whichever comes first;
under a backlog the oldest has already waited that long, so the worker takes whatever is
queued (up to `max_batch`) at once and never idles while work is waiting.
"""

from __future__ import annotations

import contextlib
import queue
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Generic, TypeVar

T = TypeVar("T")

_POLL_S = 0.05  # how often an idle worker looks at the stop flag


@dataclass(frozen=True)
class BatcherConfig:
    """How the batcher trades latency for batch size."""

    max_batch: int = 16
    """Largest number of jobs in one batch (one forward pass)."""
    max_delay_s: float = 0.001
    """Longest the oldest job of a batch waits for company before the batch runs."""
    queue_size: int = 64
    """Jobs that may wait; `submit` refuses past it (the caller replies "overloaded")."""

    def __post_init__(self) -> None:
        if self.max_batch < 1:
            raise ValueError(f"max_batch must be ≥ 1, got {self.max_batch}")
        if self.max_delay_s < 0:
            raise ValueError(f"max_delay_s must be ≥ 0, got {self.max_delay_s}")
        if self.queue_size < 1:
            raise ValueError(f"queue_size must be ≥ 1, got {self.queue_size}")


@dataclass(frozen=True)
class Job(Generic[T]):
    """One waiting request: its payload and when it entered the queue (monotonic s)."""

    payload: T
    enqueued_at: float


BatchHandler = Callable[[list[Job[T]]], None]


class DynamicBatcher(Generic[T]):
    """A worker thread that hands batches of submitted jobs to `handle_batch`.

    `handle_batch` owns each job from then on (it must answer every one); an exception
    it raises is passed to `on_error` with the batch, and the worker keeps running.
    """

    def __init__(
        self,
        config: BatcherConfig,
        handle_batch: BatchHandler[T],
        on_error: Callable[[list[Job[T]], BaseException], None] | None = None,
    ) -> None:
        self.config = config
        self._handle_batch = handle_batch
        self._on_error = on_error
        self._queue: queue.Queue[Job[T]] = queue.Queue(maxsize=config.queue_size)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="depth-batcher", daemon=True)

    def start(self) -> DynamicBatcher[T]:
        self._thread.start()
        return self

    def submit(self, payload: T) -> bool:
        """Enqueue without blocking; False when the queue is full (the caller rejects it)."""
        if self._stop.is_set():
            return False
        try:
            self._queue.put_nowait(Job(payload, time.monotonic()))
        except queue.Full:
            return False
        return True

    @property
    def stopping(self) -> bool:
        """True once `stop` was called: the worker finishes its batch and takes no other."""
        return self._stop.is_set()

    def depth(self) -> int:
        """Jobs waiting now (not counting the batch being computed)."""
        return self._queue.qsize()

    def stop(self, timeout: float = 5.0) -> list[Job[T]]:
        """Stop the worker after its current batch; return the jobs never run (to answer)."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout)
        leftovers: list[Job[T]] = []
        while True:
            try:
                leftovers.append(self._queue.get_nowait())
            except queue.Empty:
                return leftovers

    def _run(self) -> None:
        while not self._stop.is_set():
            batch = self._collect()
            if not batch:
                continue
            try:
                self._handle_batch(batch)
            except Exception as exc:  # a bad batch must not kill the service
                self._report(batch, exc)

    def _report(self, batch: list[Job[T]], exc: Exception) -> None:
        if self._on_error is None:
            return
        with contextlib.suppress(Exception):  # nothing left to tell; the worker lives on
            self._on_error(batch, exc)

    def _collect(self) -> list[Job[T]]:
        """Block for a first job, then gather more until full or the oldest's deadline."""
        try:
            first = self._queue.get(timeout=_POLL_S)
        except queue.Empty:
            return []
        batch = [first]
        deadline = first.enqueued_at + self.config.max_delay_s
        while len(batch) < self.config.max_batch:
            remaining = deadline - time.monotonic()
            try:
                if remaining <= 0:  # past the deadline: take only what is already queued
                    batch.append(self._queue.get_nowait())
                else:
                    batch.append(self._queue.get(timeout=remaining))
            except queue.Empty:
                break
        return batch
