"""Experience out of an actor: chunk building and the credit-window sender.

`ChunkBuilder` turns the actor's observation records into `ExpChunk`s of `chunk_steps`
records with a per-actor `seq` and a random `incarnation` drawn once per builder, i.e. per
actor start (TEAM.md "Experience chunk"; docs/PROTOCOL.md). `CreditSender` delivers them
reliably without ever making the env loop wait for the network (docs/PROTOCOL.md):
a bounded backlog (drop oldest, counted), at most `window` chunks in flight, puts with
congestion control BLOCK (bounded by the window), cumulative acks from the learner on
`oda/<run>/ack/<actor>`, and resends after `ack_timeout_s` without an ack.
"""

from __future__ import annotations

import secrets
import time
from collections import OrderedDict, deque
from dataclasses import dataclass, field

import numpy as np
import zenoh

from common import keys, wire


class ChunkBuilder:
    """Collects observation records; `take()` gives the next chunk with seq 0, 1, 2, ..."""

    def __init__(self, actor: str, chunk_steps: int, incarnation: int | None = None) -> None:
        if chunk_steps < 1:
            raise ValueError(f"chunk_steps must be ≥ 1, got {chunk_steps}")
        self.actor = actor
        self.chunk_steps = chunk_steps
        # seq restarts at 0 with every builder: a fresh incarnation tells the learner that
        # this is a new stream, not resends of an earlier start under the same name
        self.incarnation = secrets.randbits(64) if incarnation is None else incarnation
        self.next_seq = 0
        self._records: list[tuple] = []
        self._version = 0

    def add(
        self,
        frame: np.ndarray,
        vec: np.ndarray,
        first: bool,
        policy_version: int,
        action: int = 0,
        reward: float = 0.0,
        terminated: bool = False,
        truncated: bool = False,
    ) -> None:
        """One record: a reset observation (`first`) or s' of the transition that led to it."""
        if not self._records:
            self._version = policy_version  # the policy that chose this chunk's first action
        self._records.append((frame, vec, first, action, reward, terminated, truncated))

    @property
    def full(self) -> bool:
        return len(self._records) >= self.chunk_steps

    def __len__(self) -> int:
        return len(self._records)

    def take(self) -> wire.ExpChunk | None:
        """The records so far as one chunk (None if there are none); starts a new one."""
        if not self._records:
            return None
        frames, vecs, first, actions, rewards, term, trunc = zip(*self._records, strict=True)
        chunk = wire.ExpChunk(
            actor=self.actor,
            seq=self.next_seq,
            incarnation=self.incarnation,
            policy_version=self._version,
            frames=np.stack(frames),  # [N, *frame_shape]
            vecs=np.stack(vecs).astype(np.float32).reshape(len(frames), -1),  # [N, vec_dim]
            first=np.array(first, dtype=bool),
            actions=np.array(actions, dtype=np.int64),
            rewards=np.array(rewards, dtype=np.float32),
            terminated=np.array(term, dtype=bool),
            truncated=np.array(trunc, dtype=bool),
        )
        self.next_seq += 1
        self._records = []
        return chunk


@dataclass
class _Pending:
    seq: int
    payload: bytes
    sends: int = 0
    sent_at: float = 0.0


@dataclass
class SenderStats:
    """Every chunk submitted ends in acked, dropped or abandoned, or is still pending."""

    submitted: int = 0
    sent: int = 0  # puts, resends included
    resent: int = 0
    acked: int = 0
    dropped: int = 0  # backlog full: the oldest chunk made room
    abandoned: int = 0  # sent max_resends + 1 times without an ack
    acks_rejected: dict[str, int] = field(default_factory=dict)


class CreditSender:
    """Reliable, non-blocking chunk delivery with an application-level credit window."""

    def __init__(
        self,
        session: zenoh.Session,
        run: str,
        actor: str,
        window: int = 8,
        backlog: int = 256,
        ack_timeout_s: float = 2.0,
        max_resends: int = 3,
    ) -> None:
        if window < 1 or backlog < 1:
            raise ValueError(f"window and backlog must be ≥ 1, got {window}, {backlog}")
        self.actor, self.window, self.max_backlog = actor, window, backlog
        self.ack_timeout_s, self.max_resends = ack_timeout_s, max_resends
        self._pub = session.declare_publisher(
            keys.exp(run, actor), congestion_control=zenoh.CongestionControl.BLOCK
        )
        # Acks are cumulative, so a small ring that keeps only the newest loses nothing.
        self._acks = session.declare_subscriber(
            keys.ack(run, actor), zenoh.handlers.RingChannel(64)
        )
        self._backlog: deque[_Pending] = deque()
        self._in_flight: OrderedDict[int, _Pending] = OrderedDict()
        self._last_progress = time.monotonic()
        self.stats = SenderStats()

    # ------------------------------------------------------------ the env loop's side

    def submit(self, chunk: wire.ExpChunk) -> None:
        """Queue a chunk (never blocks); the oldest queued chunk is dropped when full."""
        self._backlog.append(_Pending(chunk.seq, wire.encode(chunk)))
        self.stats.submitted += 1
        while len(self._backlog) > self.max_backlog:
            self._backlog.popleft()
            self.stats.dropped += 1

    def pump(self) -> None:
        """Take acks, resend on timeout, send while there is credit. Call once per env step."""
        self._take_acks()
        self._check_timeout()
        if not self._backlog or len(self._in_flight) >= self.window:
            return
        if not self._pub.matching_status.matching:  # no learner: keep it in the backlog
            return
        while self._backlog and len(self._in_flight) < self.window:
            self._send(self._backlog.popleft())

    def drain(self, timeout_s: float) -> bool:
        """Pump until every chunk is acked (True) or `timeout_s` passes (False): shutdown."""
        deadline = time.monotonic() + timeout_s
        while self.pending:
            if time.monotonic() >= deadline:
                return False
            self.pump()
            time.sleep(0.005)
        return True

    @property
    def pending(self) -> int:
        return len(self._backlog) + len(self._in_flight)

    def snapshot(self) -> dict:
        s = self.stats
        return {
            "chunks_submitted": s.submitted,
            "chunks_sent": s.sent,
            "chunks_resent": s.resent,
            "chunks_acked": s.acked,
            "chunks_dropped": s.dropped,
            "chunks_abandoned": s.abandoned,
            "backlog": len(self._backlog),
            "in_flight": len(self._in_flight),
            "acks_rejected": dict(s.acks_rejected),
        }

    def close(self) -> None:
        self._acks.undeclare()
        self._pub.undeclare()

    # ------------------------------------------------------------ internals

    def _send(self, p: _Pending) -> None:
        self._pub.put(p.payload)  # BLOCK: never dropped locally; bounded by the window
        if p.sends:
            self.stats.resent += 1
        p.sends += 1
        p.sent_at = time.monotonic()
        if not self._in_flight:
            self._last_progress = p.sent_at
        self._in_flight[p.seq] = p
        self.stats.sent += 1

    def _take_acks(self) -> None:
        while (sample := self._acks.try_recv()) is not None:
            try:
                ack = wire.decode(sample.payload.to_bytes(), wire.Ack)
                if ack.actor != self.actor:
                    raise wire.WireError("bad_value", f"ack for {ack.actor!r}")
            except wire.WireError as err:
                r = self.stats.acks_rejected
                r[err.reason] = r.get(err.reason, 0) + 1
                continue
            self._release(ack.seq)

    def _release(self, seq: int) -> None:
        """A cumulative ack: every chunk ≤ seq is done (in flight, or requeued for resend)."""
        released = 0
        while self._in_flight and next(iter(self._in_flight)) <= seq:
            self._in_flight.popitem(last=False)
            released += 1
        while self._backlog and self._backlog[0].seq <= seq and self._backlog[0].sends:
            self._backlog.popleft()
            released += 1
        if released:
            self.stats.acked += released
            self._last_progress = time.monotonic()

    def _check_timeout(self) -> None:
        """No ack for ack_timeout_s with chunks in flight: requeue them at the head."""
        if not self._in_flight or time.monotonic() - self._last_progress < self.ack_timeout_s:
            return
        for p in reversed(self._in_flight.values()):
            if p.sends > self.max_resends:
                self.stats.abandoned += 1
            else:
                self._backlog.appendleft(p)
        self._in_flight.clear()
