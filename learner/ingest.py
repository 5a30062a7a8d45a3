"""Ingest: Zenoh callbacks only size-check and enqueue; the learner's thread decodes.

`Inbox.offer` runs on Zenoh's threads: it never blocks, never decodes and never calls
Zenoh; a message that does not fit (too large, or the inbox full by count or bytes) is
dropped and counted. The actor's credit window resends an unacknowledged chunk, so a full
inbox costs time, not data. `decode_chunk` runs on the learner thread: the wire checks of
`common/wire.py` (PNG frames decoded there, headers checked first) plus the ones only this
run knows (frame shape, action range).
"""

from __future__ import annotations

import threading
from collections import deque
from dataclasses import dataclass

from common import wire

EXP, EPISODE = "exp", "episode"


@dataclass(frozen=True)
class Message:
    channel: str  # EXP or EPISODE
    key: str
    payload: bytes


class Inbox:
    """A bounded FIFO between Zenoh's threads and the learner's own."""

    def __init__(self, max_items: int = 4096, max_bytes: int = 512 * 2**20) -> None:
        self.max_items, self.max_bytes = max_items, max_bytes
        self._items: deque[Message] = deque()
        self._bytes = 0
        self._cond = threading.Condition()
        self.dropped: dict[str, int] = {}
        self.accepted = 0

    def offer(self, channel: str, key: str, payload) -> bool:
        """Zenoh thread: enqueue `payload` (a zenoh.ZBytes or bytes) unless it does not fit."""
        n = len(payload)
        if n > wire.MAX_MESSAGE_BYTES:
            return self._drop("too_large")
        with self._cond:
            if len(self._items) >= self.max_items or self._bytes + n > self.max_bytes:
                return self._drop("inbox_full")
            data = payload if isinstance(payload, bytes) else payload.to_bytes()
            self._items.append(Message(channel, key, data))
            self._bytes += n
            self.accepted += 1
            self._cond.notify()
        return True

    def _drop(self, reason: str) -> bool:
        self.dropped[reason] = self.dropped.get(reason, 0) + 1
        return False

    def take(self, max_items: int = 256, timeout_s: float = 0.0) -> list[Message]:
        """Learner thread: up to `max_items` messages, waiting up to `timeout_s` for one."""
        with self._cond:
            if not self._items and timeout_s > 0:
                self._cond.wait(timeout_s)
            out = []
            while self._items and len(out) < max_items:
                msg = self._items.popleft()
                self._bytes -= len(msg.payload)
                out.append(msg)
            return out

    def __len__(self) -> int:
        return len(self._items)

    @property
    def bytes_queued(self) -> int:
        return self._bytes


def decode_chunk(
    payload: bytes, frame_shape: tuple[int, ...], frame_dtype: str, vec_dim: int, n_actions: int
) -> wire.ExpChunk:
    """Validated chunk for this run, or WireError (reasons as in common/wire.py)."""
    chunk = wire.decode(payload, wire.ExpChunk)
    chunk.check_fits(frame_shape, frame_dtype, vec_dim, n_actions)
    return chunk


NEW, DUPLICATE, FULL = "new", "duplicate", "full"


@dataclass
class _Stream:
    incarnation: int
    last_seq: int  # highest seq received (staged or inserted) from this incarnation
    staged: int = 0  # its chunks waiting in the staging queue
    seen_at: float = 0.0


class Staging:
    """Decoded chunks between the inbox and the replay buffer (issue 18, part 1).

    The learner decodes and acks every chunk as soon as it arrives ("received"), then
    inserts from here only as fast as the replay ratio allows. So a learner behind on
    training never leaves a chunk unacked (no resends), and what bounds the actors is
    their `credit`: for actor A, `quota − staged(A)` chunks beyond its acked seq, where
    quota = min(per_actor, max_chunks // actors seen in the last `active_s`), at least 1.
    The queue holds at most `max_chunks`; a chunk beyond that is refused (not acked, the
    actor resends it), which a credit-respecting actor never causes.

    Duplicates are found here: a seq at or below the highest received from the same
    incarnation (`known` answers for streams that only the replay buffer knows, e.g.
    after `--resume`).
    """

    def __init__(self, max_chunks: int = 256, per_actor: int = 16, active_s: float = 30.0):
        if max_chunks < 1 or per_actor < 1:
            raise ValueError(f"max_chunks and per_actor must be ≥ 1: {max_chunks}, {per_actor}")
        self.max_chunks, self.per_actor, self.active_s = max_chunks, per_actor, active_s
        self._queue: deque[tuple[str, wire.ExpChunk]] = deque()
        self._streams: dict[str, _Stream] = {}
        self.refused = 0

    def offer(self, actor: str, chunk: wire.ExpChunk, known_duplicate: bool, now: float) -> str:
        """NEW (queued), DUPLICATE (a resend: drop, ack again) or FULL (refused, no ack)."""
        st = self._streams.get(actor)
        same = st is not None and st.incarnation == chunk.incarnation
        if (same and chunk.seq <= st.last_seq) or (not same and known_duplicate):
            if st is not None:
                st.seen_at = now
            return DUPLICATE
        if len(self._queue) >= self.max_chunks:
            self.refused += 1
            return FULL
        if not same:  # a new actor or a new incarnation: its own stream from here
            staged = st.staged if st is not None else 0
            st = self._streams[actor] = _Stream(chunk.incarnation, chunk.seq, staged)
        st.last_seq, st.seen_at = chunk.seq, now
        st.staged += 1
        self._queue.append((actor, chunk))
        return NEW

    def pop(self) -> tuple[str, wire.ExpChunk] | None:
        """The oldest staged chunk (FIFO across actors), for the replay buffer."""
        if not self._queue:
            return None
        actor, chunk = self._queue.popleft()
        self._streams[actor].staged -= 1
        return actor, chunk

    def acked_seq(self, actor: str) -> int:
        """What the ack to `actor` says: the highest seq received from its current stream."""
        return self._streams[actor].last_seq

    def credit(self, actor: str, now: float) -> int:
        active = sum(1 for s in self._streams.values() if now - s.seen_at <= self.active_s)
        quota = max(1, min(self.per_actor, self.max_chunks // max(1, active)))
        return max(0, quota - self._streams[actor].staged)

    def actors(self) -> list[str]:
        """Every actor with books here (until `forget_idle`): each gets the periodic ack
        refresh, so a paced actor's credit of 0 stays fresh and does not lapse at the actor
        (actors/experience.py `credit_ttl_s`) while this learner lives."""
        return list(self._streams)

    def forget_idle(self, now: float, idle_s: float = 600.0) -> None:
        """Drop the books of actors silent for `idle_s` with nothing staged (bounded memory)."""
        for a in [a for a, s in self._streams.items() if not s.staged and now - s.seen_at > idle_s]:
            del self._streams[a]

    def __len__(self) -> int:
        return len(self._queue)
