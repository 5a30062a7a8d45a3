"""The depth-service client: RGB frame in, metric depth out, over Zenoh. Imports no torch.

Replicas are found by liveliness (`oda/<run>/alive/depthsvc/*`, kept current by a
subscriber). Each actor prefers the replica its id hashes to, so many actors spread over
the replicas; on a timeout, an "overloaded" or an "internal" error it fails over to the
next one, and a replica that timed out is tried last for a while. When no replica
answers, `depth()` raises `DepthUnavailable` naming what each one did — it never hangs
longer than one timeout per replica (plus the discovery wait when none is known).

    client = DepthClient(session, "actor-3", DepthClientConfig(run="r1"))
    result = client.depth(rgb)          # rgb: uint8 [120, 160, 3]; result.depth: float32 m
    results = client.depth_many(rgbs)   # N frames asked at once (a vectorised actor)

What travels is the config's choice: the frame raw (57.6 KB) or as a JPEG (`jpeg_quality`,
about 4–7 KB), the depth back as float32 metres (76.8 KB), float16 metres or the actors'
uint8 code (19.2 KB; `reply_dtype`). `result.depth` is float32 metres and `result.code`
the uint8 code whichever form came back.
"""

from __future__ import annotations

import hashlib
import threading
import time
from dataclasses import dataclass

import numpy as np
import zenoh

from common import keys, wire

RETRYABLE = ("overloaded", "internal")  # another replica may succeed; bad_request never will


class DepthUnavailable(RuntimeError):
    """No depth-service replica answered the request."""


class DepthRejected(ValueError):
    """The service refused the request as malformed ("bad_request")."""


@dataclass(frozen=True)
class DepthClientConfig:
    """How long the client waits and whom it asks."""

    run: str = "default"
    """Run name: replicas are oda/<run>/depth/<replica>."""
    timeout_s: float = 2.0
    """One attempt's limit (queue wait + a batch's compute + transfer must fit)."""
    discovery_timeout_s: float = 2.0
    """When no replica is known: how long to wait for one to appear."""
    suspect_s: float = 5.0
    """A replica that timed out is tried last for this long."""
    jpeg_quality: int | None = None
    """Send frames as JPEG of this quality (1..100); None: raw RGB bytes, exact."""
    reply_dtype: str = "float32"
    """The depth's form in the reply: float32 or float16 metres, or uint8 (depth_codec's code)."""

    def __post_init__(self) -> None:
        if self.jpeg_quality is not None and not 1 <= self.jpeg_quality <= 100:
            raise ValueError(f"jpeg_quality must be 1..100 or None, got {self.jpeg_quality}")
        if self.reply_dtype not in wire.DEPTH_REPLY_DTYPES:
            raise ValueError(
                f"reply_dtype must be one of {', '.join(wire.DEPTH_REPLY_DTYPES)}, "
                f"got {self.reply_dtype!r}"
            )


@dataclass(frozen=True, eq=False)
class DepthResult:
    reply: wire.DepthReply  # the depth as it came (the form the config asked for)
    replica: str  # who answered
    round_trip_ms: float  # as the client saw it, failed attempts included

    @property
    def depth(self) -> np.ndarray:
        """[120, 160] float32 metres."""
        return self.reply.metres()

    @property
    def code(self) -> np.ndarray:
        """[120, 160] uint8 inverse depth (common/depth_codec.py), what an actor stacks."""
        return self.reply.code()

    @property
    def model_version(self) -> str:
        return self.reply.model_version

    @property
    def queue_ms(self) -> float:  # the service's queue wait
        return self.reply.queue_ms

    @property
    def infer_ms(self) -> float:  # the service's forward pass (the whole batch)
        return self.reply.infer_ms


class DepthClient:
    """One actor's handle on the depth service (not shared between threads)."""

    def __init__(self, session: zenoh.Session, actor_id: str, config: DepthClientConfig):
        self.session = session
        self.config = config
        self._home = home_slot(actor_id)
        self._replicas: set[str] = set()
        self._suspect_until: dict[str, float] = {}
        self._changed = threading.Condition()
        self._subscriber = session.liveliness().declare_subscriber(
            keys.alive_all(config.run, "depthsvc"), self._on_token, history=True
        )

    def close(self) -> None:
        self._subscriber.undeclare()

    def __enter__(self) -> DepthClient:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    def _on_token(self, sample: zenoh.Sample) -> None:
        """Liveliness callback: update the replica set, nothing else."""
        replica = keys.last_chunk(str(sample.key_expr))
        with self._changed:
            if sample.kind == zenoh.SampleKind.PUT:
                self._replicas.add(replica)
            else:
                self._replicas.discard(replica)
            self._changed.notify_all()

    def replicas(self) -> list[str]:
        """Live replicas in this actor's order of preference: its home one first."""
        with self._changed:
            ring = sorted(self._replicas)
        if not ring:
            return []
        start = self._home % len(ring)
        ordered = ring[start:] + ring[:start]
        now = time.monotonic()
        return sorted(ordered, key=lambda r: self._suspect_until.get(r, 0.0) > now)

    def wait_for_replica(self, timeout_s: float) -> bool:
        with self._changed:
            return self._changed.wait_for(lambda: bool(self._replicas), timeout_s)

    def depth(self, frame: np.ndarray) -> DepthResult:
        """Metric depth of one RGB frame; fails over between replicas, raises when none answers."""
        payload = self._request(frame)
        t0 = time.monotonic()
        order = self.replicas()
        if not order and self.wait_for_replica(self.config.discovery_timeout_s):
            order = self.replicas()
        failures: list[str] = []
        for replica in order:
            outcome = self._ask(replica, payload)
            if isinstance(outcome, wire.DepthReply):
                return DepthResult(outcome, replica, (time.monotonic() - t0) * 1000.0)
            failures.append(f"{replica}: {outcome}")
        tried = "; ".join(failures) if failures else (
            f"none alive within {self.config.discovery_timeout_s:g} s"
        )  # fmt: skip
        raise DepthUnavailable(
            f"no depth-service replica answered on {keys.depth_all(self.config.run)} ({tried})"
        )

    def depth_many(self, frames: list[np.ndarray]) -> list[DepthResult]:
        """Metric depth of N RGB frames: N queries put to the home replica at once and
        awaited together, so its dynamic batcher runs them as one batch (the wire stays one
        frame per request). A frame whose query fails there goes through `depth()`'s
        failover on its own; raises `DepthUnavailable` as `depth()` does."""
        payloads = [self._request(f) for f in frames]
        t0 = time.monotonic()
        order = self.replicas()
        if not order and self.wait_for_replica(self.config.discovery_timeout_s):
            order = self.replicas()
        if not order or len(frames) == 1:
            return [self.depth(f) for f in frames]  # one frame, or none alive: depth()'s path
        replica = order[0]
        pending = [self._query(replica, p) for p in payloads]  # all N in flight
        results = []
        for frame, replies in zip(frames, pending, strict=True):
            outcome = self._outcome(replica, replies, t0)
            if isinstance(outcome, wire.DepthReply):
                results.append(DepthResult(outcome, replica, (time.monotonic() - t0) * 1000.0))
            else:
                results.append(self.depth(frame))
        return results

    def _request(self, frame: np.ndarray) -> bytes:
        """One frame's request payload, in the config's codec and reply form."""
        quality = self.config.jpeg_quality
        request = wire.DepthRequest(
            _checked_frame(frame),
            codec=None if quality is None else "jpeg",
            quality=quality or 90,
            reply_dtype=self.config.reply_dtype,
        )
        return wire.encode(request)

    def _query(self, replica: str, payload: bytes):
        """Put one query (non-blocking); its replies are read later."""
        return self.session.get(
            keys.depth(self.config.run, replica), payload=payload, timeout=self.config.timeout_s
        )

    def _ask(self, replica: str, payload: bytes) -> wire.DepthReply | str:
        """One attempt at one replica: the reply, or why it failed (a short string)."""
        return self._outcome(replica, self._query(replica, payload), time.monotonic())

    def _outcome(self, replica: str, replies, t0: float) -> wire.DepthReply | str:
        """The reply of one query, or why it failed (a short string)."""
        for reply in replies:
            if reply.ok is None:
                return f"zenoh error {reply.err.payload.to_bytes()[:80]!r}"
            try:
                msg = wire.decode(reply.ok.payload.to_bytes(), wire.DepthReply, wire.DepthError)
            except wire.WireError as exc:
                return f"unreadable reply ({exc})"
            if isinstance(msg, wire.DepthReply):
                self._suspect_until.pop(replica, None)
                return msg
            if msg.error not in RETRYABLE:
                raise DepthRejected(f"depth service {replica} refused the request: {msg.detail}")
            return f"{msg.error} ({msg.detail})"
        self._suspect_until[replica] = time.monotonic() + self.config.suspect_s
        return f"no reply after {time.monotonic() - t0:.2f} s (timeout {self.config.timeout_s:g} s)"


def home_slot(actor_id: str) -> int:
    """A well-mixed, process-independent hash of the actor id (crc32 and hash() are not:
    crc32 gives `actor-0` … `actor-3` the same parity, hash() changes per process)."""
    return int.from_bytes(hashlib.blake2b(actor_id.encode(), digest_size=8).digest(), "big")


def _checked_frame(frame: np.ndarray) -> np.ndarray:
    frame = np.asarray(frame)
    want = (*wire.DEPTH_FRAME_SHAPE, 3)
    if frame.dtype != np.uint8 or frame.shape != want:
        raise ValueError(
            f"depth request frame must be uint8 {list(want)}, got {frame.dtype} {list(frame.shape)}"
        )
    return frame
