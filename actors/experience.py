"""Experience out of an actor: chunk building and the credit-window sender.

`ChunkBuilder` turns the actor's observation records into `ExpChunk`s of `chunk_steps`
records with a per-actor `seq` and a random `incarnation` drawn once per builder, i.e. per
actor start (TEAM.md "Experience chunk"; docs/PROTOCOL.md); image frames (uint8 depth)
travel as lossless PNG, which the learner decodes back to the same bytes. `CreditSender` delivers them
reliably without ever making the env loop wait for the network (docs/PROTOCOL.md):
a bounded backlog (drop oldest, counted), at most `window` chunks in flight, puts with
congestion control BLOCK (bounded by the window), cumulative acks from the learner on
`oda/<run>/ack/<actor>` that mean "received" and may carry the learner's `credit`, and
resends on a timer that follows the measured ack round trip (RFC 6298, `RtoEstimator`).
When the learner gives no credit and the backlog reaches `pace_backlog`, the env loop
waits (`wait_for_room`) instead of generating chunks that would be dropped (issue 18).
"""

from __future__ import annotations

import secrets
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np
import zenoh

from common import keys, wire
from common import metric_names as M


class ChunkBuilder:
    """Collects observation records; `take()` gives the next chunk with seq 0, 1, 2, ..."""

    def __init__(
        self,
        actor: str,
        chunk_steps: int,
        incarnation: int | None = None,
        demo: bool = False,
        png: bool = True,
        labels: bool = False,
    ) -> None:
        if chunk_steps < 1:
            raise ValueError(f"chunk_steps must be ≥ 1, got {chunk_steps}")
        self.actor = actor
        self.chunk_steps = chunk_steps
        # seq restarts at 0 with every builder: a fresh incarnation tells the learner that
        # this is a new stream, not resends of an earlier start under the same name
        self.incarnation = secrets.randbits(64) if incarnation is None else incarnation
        self.next_seq = 0
        self.demo = demo  # a teacher's builder: every chunk is a demonstration (ExpChunk.demo)
        self.png = png  # uint8 image frames as PNG: a UavNav depth frame 19.2 KB → ~1–3 KB
        self.labels = labels  # a DAgger student's builder: chunks carry `expert` labels
        self.audit = None  # an AuditLog (actors/audit.py) that sees every chunk built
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
        expert: int = -1,
    ) -> None:
        """One record: a reset observation (`first`) or s' of the transition that led to it
        (`expert`: a teacher's action in that transition's state, −1: none)."""
        if not self._records:
            self._version = policy_version  # the policy that chose this chunk's first action
        self._records.append((frame, vec, first, action, reward, terminated, truncated, expert))

    @property
    def full(self) -> bool:
        return len(self._records) >= self.chunk_steps

    def __len__(self) -> int:
        return len(self._records)

    def take(self) -> wire.ExpChunk | None:
        """The records so far as one chunk (None if there are none); starts a new one."""
        if not self._records:
            return None
        frames, vecs, first, actions, rewards, term, trunc, expert = zip(
            *self._records, strict=True
        )
        stacked = np.stack(frames)  # [N, *frame_shape]
        chunk = wire.ExpChunk(
            actor=self.actor,
            seq=self.next_seq,
            incarnation=self.incarnation,
            policy_version=self._version,
            frames=stacked,
            vecs=np.stack(vecs).astype(np.float32).reshape(len(frames), -1),  # [N, vec_dim]
            first=np.array(first, dtype=bool),
            actions=np.array(actions, dtype=np.int64),
            rewards=np.array(rewards, dtype=np.float32),
            terminated=np.array(term, dtype=bool),
            truncated=np.array(trunc, dtype=bool),
            demo=self.demo,
            frame_codec="png" if self.png and _is_image_stack(stacked) else None,
            expert=np.array(expert, dtype=np.int64) if self.labels else None,
        )
        self.next_seq += 1
        self._records = []
        if self.audit is not None:
            self.audit.write(chunk)
        return chunk


def _is_image_stack(frames: np.ndarray) -> bool:
    """[N, H, W] or [N, H, W, 3] uint8: frames PNG can carry (vector observations cannot)."""
    return frames.dtype == np.uint8 and (
        frames.ndim == 3 or (frames.ndim == 4 and frames.shape[3] == 3)
    )


@dataclass
class RtoEstimator:
    """The resend timer of RFC 6298 (TCP's retransmission timer), in seconds.

    Each RTT sample R (never from a resent chunk: Karn's rule, §3) updates, §2.2–2.3,

        first sample:  SRTT = R,  RTTVAR = R / 2
        then:          RTTVAR = (1 − β)·RTTVAR + β·|SRTT − R|,  SRTT = (1 − α)·SRTT + α·R

    with α = 1/8, β = 1/4 (RTTVAR first, from the old SRTT), and RTO = SRTT + max(G, K·RTTVAR),
    K = 4, clamped to [min_s, max_s]. Each timeout doubles RTO (§5.5, "back off the timer");
    the next sample recomputes it from SRTT and RTTVAR. The floor is RFC 6298's 1 s (§2.4):
    on a loaded 2-vCPU machine an ack's round trip swings by hundreds of milliseconds (the
    learner's 140 ms updates, the scheduler), and with a 0.2 s floor the timer fired on
    acks merely late — 1.2 % of puts were resent, all spurious. A lost chunk waits ≤ 1 s
    longer; experience that late costs nothing.
    """

    initial_s: float = 1.0
    min_s: float = 1.0
    max_s: float = 30.0
    granularity_s: float = 0.001
    srtt: float | None = None
    rttvar: float | None = None
    rto: float = 1.0
    samples: int = 0

    ALPHA: ClassVar[float] = 1 / 8
    BETA: ClassVar[float] = 1 / 4
    K: ClassVar[float] = 4.0

    def __post_init__(self) -> None:
        self.rto = self._clamp(self.initial_s)

    def _clamp(self, x: float) -> float:
        return min(self.max_s, max(self.min_s, x))

    def sample(self, r: float) -> None:
        if self.srtt is None or self.rttvar is None:
            self.srtt, self.rttvar = r, r / 2
        else:
            self.rttvar = (1 - self.BETA) * self.rttvar + self.BETA * abs(self.srtt - r)
            self.srtt = (1 - self.ALPHA) * self.srtt + self.ALPHA * r
        self.rto = self._clamp(self.srtt + max(self.granularity_s, self.K * self.rttvar))
        self.samples += 1

    def backoff(self) -> None:
        self.rto = self._clamp(2 * self.rto)


@dataclass
class _Pending:
    seq: int
    payload: bytes
    records: int = 0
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
    records_dropped: int = 0  # the transitions in those chunks
    abandoned: int = 0  # sent max_resends + 1 times without an ack
    timeouts: int = 0  # resend timer expiries
    acks_rejected: dict[str, int] = field(default_factory=dict)


ADAPTIVE, FIXED = "adaptive", "fixed"
DELIVERY_MODES = (ADAPTIVE, FIXED)


class CreditSender:
    """Reliable, non-blocking chunk delivery with an application-level credit window.

    `delivery="adaptive"` (issue 18): the resend timer is `RtoEstimator`'s; a timeout
    resends only the oldest chunk in flight (a probe), and when its ack shows that the
    chunks sent before it did not arrive either, those are resent at once (Zenoh delivers
    one publisher's puts in order, so that ack is proof); the learner's `credit` caps the
    chunks in flight. `delivery="fixed"`: the delivery before issue 18, for side-by-side
    benchmarks: a fixed `ack_timeout_s` after which every chunk in flight is resent,
    credit ignored.
    """

    def __init__(
        self,
        session: zenoh.Session,
        run: str,
        actor: str,
        window: int = 8,
        backlog: int = 256,
        ack_timeout_s: float = 2.0,
        max_resends: int | None = None,
        delivery: str = ADAPTIVE,
        pace_backlog: int = 16,
        credit_ttl_s: float = 5.0,
    ) -> None:
        if window < 1 or backlog < 1:
            raise ValueError(f"window and backlog must be ≥ 1, got {window}, {backlog}")
        if delivery not in DELIVERY_MODES:
            raise ValueError(f"delivery must be one of {DELIVERY_MODES}, got {delivery!r}")
        self.actor, self.window, self.max_backlog = actor, window, backlog
        self.delivery, self.pace_backlog = delivery, max(1, min(pace_backlog, backlog))
        self.ack_timeout_s = ack_timeout_s
        # adaptive: backed-off resends reach minutes before a chunk is given up
        self.max_resends = (
            max_resends if max_resends is not None else (10 if delivery == ADAPTIVE else 3)
        )
        # the floor is RFC 6298's 1 s, or the first RTO where a test asks for less
        first = ack_timeout_s / 2
        self.rto = RtoEstimator(initial_s=first, min_s=min(RtoEstimator.min_s, first))
        self._pub = session.declare_publisher(
            keys.exp(run, actor), congestion_control=zenoh.CongestionControl.BLOCK
        )
        # Acks are cumulative, so keeping only the newest 64 loses nothing. The callback
        # only enqueues and notifies (Zenoh thread); the env loop decodes them.
        self._ack_bytes: deque[bytes] = deque(maxlen=64)
        self._ack_cond = threading.Condition()
        self._acks = session.declare_subscriber(keys.ack(run, actor), self._on_ack)
        self._backlog: deque[_Pending] = deque()
        self._in_flight: dict[int, _Pending] = {}  # seq → chunk; at most `window`
        self._timer_start = time.monotonic()
        self._probe: tuple[int, float] | None = None  # (seq, resent at) after a timeout
        self.credit: int | None = None  # None: no credit heard (a learner before issue 18)
        # A live learner repeats its ack every second (ack_refresh_s); a credit not heard
        # again for credit_ttl_s belongs to a learner that is gone (a restarted one knows
        # no actor and would never speak first), so it lapses to "none heard": TCP's
        # zero-window deadlock and its persist timer (RFC 9293 §3.8.6.1).
        self.credit_ttl_s = credit_ttl_s
        self._credit_at = 0.0
        self.stats = SenderStats()

    # ------------------------------------------------------------ the env loop's side

    def submit(self, chunk: wire.ExpChunk) -> None:
        """Queue a chunk (never blocks); the oldest queued chunk is dropped when full."""
        self._backlog.append(_Pending(chunk.seq, wire.encode(chunk), len(chunk)))
        self.stats.submitted += 1
        while len(self._backlog) > self.max_backlog:
            self.stats.records_dropped += self._backlog.popleft().records
            self.stats.dropped += 1

    def pump(self) -> None:
        """Take acks, resend on timeout, send while there is credit. Call once per env step."""
        self._take_acks()
        if self.credit is not None and time.monotonic() - self._credit_at > self.credit_ttl_s:
            self.credit = None  # lapsed: its learner is gone (see __init__)
        if not self._backlog and not self._in_flight:  # the common step: nothing to do
            return
        matching = self._pub.matching_status.matching
        if not matching:  # no learner: keep everything, and the timer does not run
            self._timer_start = time.monotonic()
            return
        if self.delivery == FIXED:
            self._check_timeout_fixed()
        else:
            self._check_timeout()
        while self._backlog and len(self._in_flight) < self._limit():
            self._send(self._backlog.popleft())

    def _limit(self) -> int:
        if self.delivery == FIXED or self.credit is None:
            return self.window
        return min(self.window, self.credit)

    def needs_pacing(self) -> bool:
        """The backlog is at its pacing bound while a learner is there but gives no credit:
        generating more now would only push chunks off the backlog (issue 18, part 2)."""
        return (
            self.delivery == ADAPTIVE
            and len(self._backlog) >= self.pace_backlog
            and self._pub.matching_status.matching
        )

    def wait_for_room(self, timeout_s: float, stop: threading.Event | None = None) -> float:
        """Pump until `needs_pacing()` is over, `stop` is set or `timeout_s` passes; wakes on
        each ack. Returns the seconds waited."""
        t0 = time.monotonic()
        deadline = t0 + timeout_s
        while (now := time.monotonic()) < deadline and not (stop and stop.is_set()):
            self.pump()
            if not self.needs_pacing():
                break
            with self._ack_cond:
                if not self._ack_bytes:
                    self._ack_cond.wait(min(deadline - now, 0.05))
        return time.monotonic() - t0

    def drain(self, timeout_s: float) -> bool:
        """Pump until every chunk is acked (True) or `timeout_s` passes (False): shutdown."""
        deadline = time.monotonic() + timeout_s
        while self.pending:
            if time.monotonic() >= deadline:
                return False
            self.pump()
            with self._ack_cond:
                if not self._ack_bytes:
                    self._ack_cond.wait(0.005)
        return True

    @property
    def pending(self) -> int:
        return len(self._backlog) + len(self._in_flight)

    def snapshot(self) -> dict:
        s = self.stats
        return {
            M.CHUNKS_SUBMITTED: s.submitted,
            M.CHUNKS_SENT: s.sent,
            M.CHUNKS_RESENT: s.resent,
            M.CHUNKS_ACKED: s.acked,
            M.CHUNKS_DROPPED: s.dropped,
            M.TRANSITIONS_DROPPED: s.records_dropped,
            M.CHUNKS_ABANDONED: s.abandoned,
            M.RESEND_TIMEOUTS: s.timeouts,
            M.BACKLOG: len(self._backlog),
            M.IN_FLIGHT: len(self._in_flight),
            M.CREDIT: self.credit,
            M.RTO_S: round(self.rto.rto, 4) if self.delivery == ADAPTIVE else self.ack_timeout_s,
            M.SRTT_S: None if self.rto.srtt is None else round(self.rto.srtt, 4),
            M.DELIVERY_MODE: self.delivery,
            **M.by(M.ACKS_REJECTED, s.acks_rejected),
        }

    def close(self) -> None:
        self._acks.undeclare()
        self._pub.undeclare()

    # ------------------------------------------------------------ internals

    def _on_ack(self, sample: zenoh.Sample) -> None:  # Zenoh thread: enqueue + notify only
        with self._ack_cond:
            self._ack_bytes.append(sample.payload.to_bytes())
            self._ack_cond.notify_all()

    def _send(self, p: _Pending) -> None:
        if not self._in_flight:
            self._timer_start = time.monotonic()  # RFC 6298 §5.1: start the timer
        self._put(p)
        self._in_flight[p.seq] = p

    def _put(self, p: _Pending) -> None:
        self._pub.put(p.payload)  # BLOCK: never dropped locally; bounded by the window
        if p.sends:
            self.stats.resent += 1
        p.sends += 1
        p.sent_at = time.monotonic()
        self.stats.sent += 1

    def _take_acks(self) -> None:
        while True:
            with self._ack_cond:
                if not self._ack_bytes:
                    return
                payload = self._ack_bytes.popleft()
            try:
                ack = wire.decode(payload, wire.Ack)
                if ack.actor != self.actor:
                    raise wire.WireError("bad_value", f"ack for {ack.actor!r}")
            except wire.WireError as err:
                r = self.stats.acks_rejected
                r[err.reason] = r.get(err.reason, 0) + 1
                continue
            if ack.credit is not None:
                self.credit, self._credit_at = ack.credit, time.monotonic()
            self._release(ack.seq)

    def _release(self, seq: int) -> None:
        """A cumulative ack: every chunk ≤ seq is done (in flight, or requeued for resend)."""
        now = time.monotonic()
        released, newest_once = 0, None
        for s in sorted(k for k in self._in_flight if k <= seq):
            p = self._in_flight.pop(s)
            released += 1
            if p.sends == 1:
                newest_once = p
        while self._backlog and self._backlog[0].seq <= seq and self._backlog[0].sends:
            self._backlog.popleft()
            released += 1
        if not released:
            return
        self.stats.acked += released
        self._timer_start = now  # §5.3: new data acknowledged, restart the timer
        if newest_once is not None:  # Karn: only chunks sent once give an RTT sample
            self.rto.sample(now - newest_once.sent_at)
        if self._probe is not None and seq >= self._probe[0]:
            probe_seq, probe_at = self._probe
            self._probe = None
            # An ack of exactly the probe, a round trip after it: the chunks put before the
            # probe did not arrive either (in-order delivery), so resend them now rather
            # than one timeout each. (An ack sooner than that is the original's, late.)
            if seq != probe_seq or now - probe_at < 0.5 * (self.rto.srtt or 0.0):
                return
            lost = [p for p in self._in_flight.values() if p.sent_at < probe_at]
            for p in sorted(lost, key=lambda p: p.seq):
                self._resend_or_abandon(p)

    def _resend_or_abandon(self, p: _Pending) -> None:
        if p.sends > self.max_resends:
            del self._in_flight[p.seq]
            self.stats.abandoned += 1
        else:
            self._put(p)

    def _check_timeout(self) -> None:
        """RFC 6298 §5.4–5.6: on expiry resend the oldest chunk in flight, back off, restart."""
        now = time.monotonic()
        if not self._in_flight or now - self._timer_start < self.rto.rto:
            return
        self.stats.timeouts += 1
        self.rto.backoff()
        oldest = self._in_flight[min(self._in_flight)]
        self._resend_or_abandon(oldest)
        self._timer_start = now
        self._probe = (oldest.seq, now) if oldest.seq in self._in_flight else None

    def _check_timeout_fixed(self) -> None:
        """Before issue 18: no ack for ack_timeout_s with chunks in flight: requeue them all."""
        if not self._in_flight or time.monotonic() - self._timer_start < self.ack_timeout_s:
            return
        self.stats.timeouts += 1
        for p in sorted(self._in_flight.values(), key=lambda p: -p.seq):
            if p.sends > self.max_resends:
                self.stats.abandoned += 1
            else:
                self._backlog.appendleft(p)
        self._in_flight.clear()
