"""The depth-inference service: one replica's queryable `oda/<run>/depth/<replica>`.

Requests flow: Zenoh callback → bounded queue (DynamicBatcher) → decode (raw, JPEG or PNG
RGB) → one forward pass per batch → one reply per request, its depth in the form the
request asked (float32 or float16 metres, or the actors' uint8 code) → the query is
finalised (dropped). The callback only
enqueues: a request that finds the queue full goes to a small rejection queue that a
second thread answers with an explicit "overloaded" error, so no Zenoh call and no
decoding ever runs on Zenoh's own thread. Every query is answered exactly once, with a
depth map or an error, and then dropped, so no client waits for its full timeout.

    with open_session(opts) as session, DepthService(session, predictor, config):
        ...  # serving until the block exits
"""

from __future__ import annotations

import queue
import threading
import time
from contextlib import ExitStack
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
import zenoh

from common import keys, wire
from common import metric_names as M
from common.metrics import serve_metrics
from depthsvc.batcher import BatcherConfig, DynamicBatcher, Job
from depthsvc.service_stats import ServiceStats

REJECT_QUEUE_FACTOR = 4  # the rejection queue holds this many times the request queue


class Predictor(Protocol):
    """What the service needs of a depth model (depthsvc/predictor.py's DepthPredictor)."""

    version: str

    def predict(self, frames: np.ndarray) -> np.ndarray:
        """uint8 [B,120,160,3] → float32 [B,120,160] metres."""
        ...


@dataclass(frozen=True)
class ServiceConfig:
    """One replica's identity and batching policy."""

    run: str = "default"
    """Run name: keys live under oda/<run>/."""
    replica: str = "0"
    """This replica's id: its queryable is oda/<run>/depth/<replica>."""
    batching: BatcherConfig = field(default_factory=BatcherConfig)
    """max batch, max delay and queue size."""


class DepthService:
    """A running replica: queryable, metrics queryable, liveliness token, batch worker."""

    def __init__(self, session: zenoh.Session, predictor: Predictor, config: ServiceConfig):
        self.session = session
        self.predictor = predictor
        self.config = config
        self.key = keys.depth(config.run, config.replica)
        self.stats = ServiceStats()
        self._batcher: DynamicBatcher[zenoh.Query] = DynamicBatcher(
            config.batching, self._handle_batch, self._on_batch_error
        )
        self._rejects: queue.Queue[zenoh.Query | None] = queue.Queue(
            maxsize=REJECT_QUEUE_FACTOR * config.batching.queue_size
        )
        self._rejecter = threading.Thread(
            target=self._answer_rejects, name="depth-rejecter", daemon=True
        )
        self._stack = ExitStack()

    # ------------------------------------------------------------ lifecycle

    def __enter__(self) -> DepthService:
        self._batcher.start()
        self._rejecter.start()
        queryable = self.session.declare_queryable(self.key, self._on_query)
        self._stack.callback(queryable.undeclare)
        # The liveliness token comes after the queryable: whoever sees it can query at once.
        self._stack.enter_context(
            serve_metrics(
                self.session, self.config.run, "depthsvc", self.config.replica, self.metrics
            )
        )
        return self

    def __exit__(self, *exc_info: object) -> None:
        self._stack.close()  # token and queryables gone: no new requests arrive
        for job in self._batcher.stop():
            self._reply_error(job.payload, "overloaded", "replica shutting down")
        self._rejects.put(None, timeout=5)  # after every rejection still waiting (FIFO)
        self._rejecter.join(5)

    @property
    def stopping(self) -> bool:
        return self._batcher.stopping

    def metrics(self) -> dict[str, float | int | str]:
        snap: dict[str, float | int | str] = {
            M.SVC_MODEL_VERSION: self.predictor.version,
            M.SVC_MAX_BATCH: self.config.batching.max_batch,
            **self.stats.snapshot(self._batcher.depth()),
        }
        return snap

    # ------------------------------------------------------------ Zenoh thread

    def _on_query(self, query: zenoh.Query) -> None:
        """Zenoh's callback: count and enqueue, nothing else (no decoding, no replies)."""
        self.stats.request_arrived()
        if self._batcher.submit(query):
            return
        try:
            self._rejects.put_nowait(query)
        except queue.Full:  # beyond even that: the query is finalised unanswered on return
            self.stats.error("overloaded")

    # ------------------------------------------------------------ worker threads

    def _answer_rejects(self) -> None:
        while (query := self._rejects.get()) is not None:
            depth = self.config.batching.queue_size
            self._reply_error(query, "overloaded", f"queue full ({depth} waiting)")

    def _handle_batch(self, jobs: list[Job[zenoh.Query]]) -> None:
        """Decode each request, one forward pass over the good ones, reply to every one."""
        started = time.monotonic()
        good: list[Job[zenoh.Query]] = []
        frames: list[np.ndarray] = []
        reply_dtypes: list[str] = []
        for job in jobs:
            try:
                request = wire.decode(_payload(job.payload), wire.DepthRequest)
            except wire.WireError as exc:
                self._reply_error(job.payload, "bad_request", str(exc))
                continue
            good.append(job)
            frames.append(request.frame)  # JPEG / PNG already decoded by wire.decode
            reply_dtypes.append(request.reply_dtype)
        if not good:
            return
        batch = np.stack(frames)  # [B, 120, 160, 3] uint8
        t0 = time.monotonic()
        try:
            depth = self.predictor.predict(batch)  # [B, 120, 160] float32 metres
        except Exception as exc:  # a model failure answers the batch, the service goes on
            for job in good:
                self._reply_error(job.payload, "internal", f"{type(exc).__name__}: {exc}")
            return
        infer_ms = (time.monotonic() - t0) * 1000.0
        queue_ms = [(started - job.enqueued_at) * 1000.0 for job in good]
        self.stats.batch_done(queue_ms, infer_ms)  # before the replies: a client may look next
        for job, depth_map, waited, form in zip(good, depth, queue_ms, reply_dtypes, strict=True):
            reply = wire.DepthReply.of(depth_map, form, self.predictor.version, waited, infer_ms)
            self._reply(job.payload, wire.encode(reply))

    def _on_batch_error(self, jobs: list[Job[zenoh.Query]], exc: BaseException) -> None:
        for job in jobs:  # a bug past the model call: still answer, then drop
            self._reply_error(job.payload, "internal", f"{type(exc).__name__}: {exc}")

    def _reply_error(self, query: zenoh.Query, kind: str, detail: str) -> None:
        self.stats.error(kind)
        self._reply(query, wire.encode(wire.DepthError(kind, detail)))

    def _reply(self, query: zenoh.Query, payload: bytes) -> None:
        """Answer and finalise one query; a vanished requester is not our failure."""
        try:
            query.reply(self.key, payload)
        except zenoh.ZError:
            pass  # e.g. already answered, or the session is closing
        finally:
            query.drop()


def _payload(query: zenoh.Query) -> bytes:
    return query.payload.to_bytes() if query.payload is not None else b""
