"""Ingest: Zenoh callbacks only size-check and enqueue; the learner's thread decodes.

`Inbox.offer` runs on Zenoh's threads: it never blocks, never decodes and never calls
Zenoh; a message that does not fit (too large, or the inbox full by count or bytes) is
dropped and counted. The actor's credit window resends an unacknowledged chunk, so a full
inbox costs time, not data. `decode_chunk` runs on the learner thread: the wire checks of
`common/wire.py` plus the ones only this run knows (frame shape, action range).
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
    if chunk.frames.shape[1:] != tuple(frame_shape) or chunk.frames.dtype.name != frame_dtype:
        raise wire.WireError(
            "bad_shape",
            f"frames {chunk.frames.dtype.name}{list(chunk.frames.shape[1:])}, "
            f"run expects {frame_dtype}{list(frame_shape)}",
        )
    if chunk.vecs.shape[1] != vec_dim:
        raise wire.WireError("bad_shape", f"vecs width {chunk.vecs.shape[1]} != {vec_dim}")
    acts = chunk.actions[~chunk.first]
    if len(acts) and (acts.min() < 0 or acts.max() >= n_actions):
        raise wire.WireError("bad_value", f"action outside 0..{n_actions - 1}")
    return chunk
