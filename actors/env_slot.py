"""One env of a (vectorised) actor: its own experience stream and episode bookkeeping.

An actor process steps `--envs N` envs in lock step (Gymnasium's and Sample Factory's
vector convention: one batched depth request and one batched Q-network forward for all N,
actors/actor.py). Each env is a stream of its own to the learner — its own name
(`<actor>` with one env, today's traffic; `<actor>.<i>` with more), its own `ChunkBuilder`
(seq and incarnation), its own `CreditSender` (acks and credit on `oda/<run>/ack/<name>`)
and its own episodes key — so the learner's per-stream continuity, acks and credit work
unchanged (docs/PROTOCOL.md "Vectorised actors"). Resets follow Gymnasium's next-step
autoreset: an env whose episode ended is reset at the start of the next vector step.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import zenoh

from actors.experience import ChunkBuilder, CreditSender
from actors.frame_stack import FrameStack
from actors.map_memory import MapMemory
from common import keys
from common import metric_names as M


def stream_name(actor: str, index: int, envs: int) -> str:
    """The experience stream (and episodes key) of env `index` of `envs`: the actor's own
    name with one env (today's wire traffic), `<actor>.<index>` with more."""
    return actor if envs == 1 else f"{actor}.{index}"


@dataclass
class EnvSlot:
    """One env, its stream to the learner and its episode in progress."""

    index: int
    name: str
    env: Any
    builder: ChunkBuilder
    sender: CreditSender
    episodes_pub: zenoh.Publisher
    stack: FrameStack = field(default_factory=lambda: FrameStack(1))
    vec: np.ndarray = field(default_factory=lambda: np.zeros(0, np.float32))
    episodes: int = 0
    ret: float = 0.0
    length: int = 0
    needs_reset: bool = True  # next-step autoreset: reset before this env's next step
    memory: MapMemory | None = None  # the map memory (`--memory`), appended to the goal
    labeller: Any = None  # DAgger (`--dagger-every`): the planner teacher on this env

    def observation(self) -> dict[str, np.ndarray]:
        """The thesis observation of the latest step, for a teacher or the training shield:
        {"depth": the stack, "goal"} (+ "memory": the vector's tail)."""
        if self.memory is None:
            return {"depth": self.stack.stack(), "goal": self.vec}
        goal_dim = len(self.vec) - self.memory.sectors
        return {"depth": self.stack.stack(), "goal": self.vec[:goal_dim], "memory": self.vec[goal_dim:]}  # fmt: skip

    @classmethod
    def open(
        cls, session: zenoh.Session, run: str, index: int, name: str, env: Any,
        builder: ChunkBuilder, sender: CreditSender,
    ) -> EnvSlot:  # fmt: skip
        pub = session.declare_publisher(
            keys.episodes(run, name), congestion_control=zenoh.CongestionControl.BLOCK
        )
        return cls(index, name, env, builder, sender, pub)

    def episode_seed(self, base: int | None, envs: int) -> int | None:
        """Env i's e-th episode: base + e·envs + i (one env: base + e, as before)."""
        return None if base is None else base + self.episodes * envs + self.index

    def restack(self, k: int, frame: np.ndarray) -> None:
        if self.stack.k != k:
            self.stack = FrameStack(k)
        self.stack.reset(frame)

    def submit_full_chunk(self) -> None:
        if self.builder.full:
            self.sender.submit(self.builder.take())
        self.sender.pump()

    def close(self) -> None:
        self.env.close()
        self.sender.close()
        if self.builder.audit is not None:
            self.builder.audit.close()
        self.episodes_pub.undeclare()


_SUMMED = (
    M.CHUNKS_SUBMITTED, M.CHUNKS_SENT, M.CHUNKS_RESENT, M.CHUNKS_ACKED, M.CHUNKS_DROPPED,
    M.TRANSITIONS_DROPPED, M.CHUNKS_ABANDONED, M.RESEND_TIMEOUTS, M.BACKLOG, M.IN_FLIGHT,
)  # fmt: skip


def senders_snapshot(senders: list[CreditSender]) -> dict:
    """The delivery metrics of an actor's streams: one sender's own; with more, counts
    summed, the credit summed over streams that heard one, RTO and SRTT the worst."""
    snaps = [s.snapshot() for s in senders]
    if len(snaps) == 1:
        return snaps[0]
    out = dict(snaps[0])
    for key in {k for s in snaps for k in s if k in _SUMMED or k.startswith(M.ACKS_REJECTED)}:
        out[key] = sum(s.get(key) or 0 for s in snaps)
    credits = [s[M.CREDIT] for s in snaps if s.get(M.CREDIT) is not None]
    out[M.CREDIT] = sum(credits) if credits else None
    for key in (M.RTO_S, M.SRTT_S):
        values = [s[key] for s in snaps if s.get(key) is not None]
        out[key] = max(values) if values else None
    return out
