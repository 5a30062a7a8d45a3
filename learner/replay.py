"""The replay buffer: each frame stored once, stacks rebuilt at sample time.

Records arrive as the experience chunks of DESIGN.md: record i is an observation; unless
`first[i]`, it is s' of the transition (previous record, action[i], reward[i],
terminated[i], truncated[i]) → record i. Every stored record gets a global id (its
insertion number; its slot is id % capacity) and a `prev` pointer to the id of the same
actor's previous record (itself for a `first` record, so the frames before an episode's
first observation are that observation repeated, as the env's reset stack is). Actors may
interleave freely: a stack follows `prev`, never slot − 1.

A stack of s' is the chain c0 = id, c1 = prev(c0), ..., c_{stack-1}; s is c1..c_stack. A
sample is valid while every slot of its chain still holds the id the chain expects (the
ring has not overwritten it). At 160×120 one stored transition costs 19,200 frame bytes
plus ≈40 bytes of vectors and bookkeeping, ≈19.3 KB (stacked float32 s, s' would be
≈600 KB).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

ARRAY_NAMES = (
    "frames",
    "vecs",
    "actions",
    "rewards",
    "terminated",
    "truncated",
    "is_transition",
    "ids",
    "prev",
)


@dataclass(frozen=True)
class Batch:
    """A sampled batch of transitions (numpy, ready for torch.from_numpy)."""

    obs: np.ndarray  # [B, stack, *frame_shape]
    obs_vec: np.ndarray  # [B, vec_dim]
    actions: np.ndarray  # [B] int64
    rewards: np.ndarray  # [B] float32
    next_obs: np.ndarray  # [B, stack, *frame_shape]
    next_vec: np.ndarray  # [B, vec_dim]
    terminated: np.ndarray  # [B] bool: no bootstrap
    truncated: np.ndarray  # [B] bool: bootstraps (time limit only)


@dataclass
class ActorStream:
    """Per-actor continuity: the last chunk seq seen and the id of its last stored record,
    within one incarnation (one start) of the actor."""

    last_seq: int = -1
    last_id: int = -1  # -1: broken (start, or a chunk was lost) → wait for the next `first`
    incarnation: int = 0


@dataclass(frozen=True)
class ChunkResult:
    """What one chunk did to the buffer."""

    stored: int  # records stored
    transitions: int  # of which transitions (records that are not `first`)
    skipped: int  # records dropped while waiting for a `first` after a loss
    lost_chunks: int  # chunks missing before this one (seq gap)
    duplicate: bool = False  # seq already taken (a resend): nothing stored


@dataclass
class ReplayBuffer:
    """Ring buffer of single frames; see the module docstring."""

    capacity: int = 60_000
    frame_shape: tuple[int, ...] = (120, 160)
    frame_dtype: str = "uint8"
    vec_dim: int = 4
    stack: int = 4
    seed: int = 0
    total: int = 0  # records ever stored; the next record's id
    floor: int = 0  # ids below this are invalid (raised when restored from a checkpoint)
    transitions_added: int = 0
    streams: dict[str, ActorStream] = field(default_factory=dict)
    lost_by_actor: dict[str, int] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.frame_shape = tuple(self.frame_shape)
        cap = self.capacity
        self.frames = np.zeros((cap, *self.frame_shape), dtype=self.frame_dtype)
        self.vecs = np.zeros((cap, self.vec_dim), dtype=np.float32)
        self.actions = np.zeros(cap, dtype=np.int64)
        self.rewards = np.zeros(cap, dtype=np.float32)
        self.terminated = np.zeros(cap, dtype=bool)
        self.truncated = np.zeros(cap, dtype=bool)
        self.is_transition = np.zeros(cap, dtype=bool)
        self.ids = np.full(cap, -1, dtype=np.int64)
        self.prev = np.full(cap, -1, dtype=np.int64)
        self.rng = np.random.default_rng(self.seed)

    def prefault(self, block: int = 1024) -> None:
        """Touch every page of the storage now. np.zeros memory is mapped lazily, and the
        first write to each 4 KiB page costs a page fault: on some VMs ≈10 µs, i.e. ≈50 µs
        a 160×120 frame, which would otherwise throttle ingest until the ring is full.
        Only for a fresh buffer (it writes zeros)."""
        if self.total:
            raise ValueError("prefault is for a fresh buffer only")
        for name in (
            "frames",
            "vecs",
            "actions",
            "rewards",
            "terminated",
            "truncated",
            "is_transition",
        ):
            arr = getattr(self, name)
            for i in range(0, len(arr), block):
                arr[i : i + block] = 0

    # ---- insertion -------------------------------------------------------------------
    @property
    def size(self) -> int:
        """Slots filled (records held), ≤ capacity."""
        return min(self.total, self.capacity)

    def bytes_per_record(self) -> int:
        """Bytes of storage per stored record (= per transition in steady state)."""
        return sum(
            getattr(self, n).itemsize * int(np.prod(getattr(self, n).shape[1:]))
            for n in ARRAY_NAMES
        )

    def check_fits(self, frames: np.ndarray, vecs: np.ndarray) -> None:
        """Raise ValueError unless the chunk's frames/vecs fit this buffer."""
        if frames.shape[1:] != self.frame_shape or frames.dtype != np.dtype(self.frame_dtype):
            raise ValueError(
                f"frames {frames.dtype}{list(frames.shape[1:])} do not fit the buffer's "
                f"{self.frame_dtype}{list(self.frame_shape)}"
            )
        if vecs.shape != (len(frames), self.vec_dim):
            raise ValueError(f"vecs shape {list(vecs.shape)} != [{len(frames)}, {self.vec_dim}]")

    def add_chunk(
        self,
        actor: str,
        seq: int,
        frames: np.ndarray,  # [N, *frame_shape]
        vecs: np.ndarray,  # [N, vec_dim]
        first: np.ndarray,  # [N] bool
        actions: np.ndarray,  # [N]
        rewards: np.ndarray,  # [N]
        terminated: np.ndarray,  # [N] bool
        truncated: np.ndarray,  # [N] bool
        incarnation: int = 0,
    ) -> ChunkResult:
        """Store one experience chunk, keeping per-actor continuity by (`incarnation`, `seq`)."""
        self.check_fits(frames, vecs)
        if self.is_duplicate(actor, seq, incarnation):
            return ChunkResult(0, 0, 0, 0, duplicate=True)
        if len(frames) > self.capacity:
            raise ValueError(f"chunk of {len(frames)} records exceeds the capacity {self.capacity}")
        stream = self.streams.get(actor)
        if stream is None or stream.incarnation != incarnation:
            # a new actor, or one restarted under the same name (its seq from 0 again):
            # a new baseline, and its chain restarts at its next `first`
            stream = self.streams[actor] = ActorStream(incarnation=incarnation)
        lost = self._advance_seq(actor, stream, seq)
        first = np.asarray(first, dtype=bool)
        start = 0
        if stream.last_id < 0 and not first[0]:  # broken stream: skip to the next `first`
            firsts = np.flatnonzero(first)
            start = int(firsts[0]) if len(firsts) else len(first)
        keep = slice(start, len(first))
        n = len(first) - start
        if n == 0:
            return ChunkResult(0, 0, start, lost)
        new_ids = self.total + np.arange(n, dtype=np.int64)
        prev = new_ids - 1
        f = first[keep]
        prev[f] = new_ids[f]
        if not f[0]:
            prev[0] = stream.last_id
        slots = new_ids % self.capacity
        self.frames[slots] = frames[keep]
        self.vecs[slots] = vecs[keep]
        self.actions[slots] = actions[keep]
        self.rewards[slots] = rewards[keep]
        self.terminated[slots] = terminated[keep]
        self.truncated[slots] = truncated[keep]
        self.is_transition[slots] = ~f
        self.ids[slots] = new_ids
        self.prev[slots] = prev
        self.total += n
        added = int(n - f.sum())
        self.transitions_added += added
        stream.last_id = int(new_ids[-1])
        return ChunkResult(n, added, start, lost)

    def _advance_seq(self, actor: str, stream: ActorStream, seq: int) -> int:
        """Update the stream for chunk `seq`; return how many chunks were lost before it.
        The first chunk seen from an actor sets its baseline (no loss counted before it)."""
        lost = seq - stream.last_seq - 1 if stream.last_seq >= 0 else 0
        if lost:  # a gap: the stack history is gone until the next `first`
            stream.last_id = -1
            self.lost_by_actor[actor] = self.lost_by_actor.get(actor, 0) + lost
        stream.last_seq = seq
        return lost

    def is_duplicate(self, actor: str, seq: int, incarnation: int = 0) -> bool:
        """A chunk at or below the highest seq already taken from this incarnation of
        `actor` (a resend). Another incarnation's chunk is never one: it starts a stream."""
        stream = self.streams.get(actor)
        return stream is not None and stream.incarnation == incarnation and seq <= stream.last_seq

    # ---- sampling --------------------------------------------------------------------
    def _chains(self, slots: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Ids of each slot's chain, newest first [n, stack+1], and whether all are live."""
        chain = np.empty((len(slots), self.stack + 1), dtype=np.int64)
        chain[:, 0] = self.ids[slots]
        for k in range(1, self.stack + 1):
            chain[:, k] = self.prev[chain[:, k - 1] % self.capacity]
        live = (chain >= self.floor) & (chain < self.total)
        live &= self.ids[chain % self.capacity] == chain
        return chain, live.all(axis=1) & self.is_transition[slots]

    def num_valid_hint(self) -> int:
        """Transitions currently stored (upper bound of what can be sampled)."""
        return int(self.is_transition[: self.size].sum())

    def sample(self, batch_size: int, max_tries: int = 64) -> Batch:
        """Uniformly sample valid transitions (vectorised rejection of stale/`first` slots)."""
        if self.total == 0:
            raise ValueError("cannot sample from an empty replay buffer")
        picked: list[np.ndarray] = []
        need = batch_size
        for _ in range(max_tries):
            cand = self.rng.integers(0, self.size, size=2 * need + 8)
            chain, ok = self._chains(cand)
            picked.append(chain[ok][:need])
            need -= len(picked[-1])
            if need == 0:
                break
        else:
            raise ValueError("replay buffer holds too few valid transitions to sample")
        chain = np.concatenate(picked)  # [B, stack+1], newest first
        return self._gather(chain)

    def _gather(self, chain: np.ndarray) -> Batch:
        slots = chain[:, ::-1] % self.capacity  # [B, stack+1]: c_stack … c1, c0 (oldest → newest)
        frames = self.frames[slots]  # [B, stack+1, *frame_shape]
        s, s_next = slots[:, -2], slots[:, -1]
        return Batch(
            obs=frames[:, :-1],  # c_stack .. c1
            obs_vec=self.vecs[s],
            actions=self.actions[s_next],
            rewards=self.rewards[s_next],
            next_obs=frames[:, 1:],  # c_{stack-1} .. c0
            next_vec=self.vecs[s_next],
            terminated=self.terminated[s_next],
            truncated=self.truncated[s_next],
        )

    # ---- checkpoints -----------------------------------------------------------------
    def state_arrays(self) -> dict[str, np.ndarray]:
        """Live views (no copy) of the filled part of every array, for saving."""
        n = self.size
        return {name: getattr(self, name)[:n] for name in ARRAY_NAMES}

    def state_meta(self) -> dict[str, Any]:
        """The JSON-able rest of the state, taken at snapshot time."""
        return {
            "capacity": self.capacity,
            "frame_shape": list(self.frame_shape),
            "frame_dtype": self.frame_dtype,
            "vec_dim": self.vec_dim,
            "stack": self.stack,
            "seed": self.seed,
            "total": self.total,
            "floor": self.floor,
            "transitions_added": self.transitions_added,
            "streams": {a: [s.last_seq, s.last_id, s.incarnation] for a, s in self.streams.items()},
            "lost_by_actor": dict(self.lost_by_actor),
            "rng": self.rng.bit_generator.state,
        }

    @staticmethod
    def settle_meta(meta: dict[str, Any], total_after_write: int) -> dict[str, Any]:
        """Arrays written while the learner kept inserting are exact except in the slots
        the ring overwrote meanwhile: ids [meta.total − cap, total_after_write − cap).
        Raise the floor past them (and ids ≥ meta.total are excluded by `total`)."""
        settled = dict(meta)
        settled["floor"] = max(meta["floor"], total_after_write - meta["capacity"])
        return settled

    @classmethod
    def from_state(cls, meta: dict[str, Any], arrays: dict[str, np.ndarray]) -> ReplayBuffer:
        """Rebuild a buffer saved with `state_meta`/`settle_meta` + `state_arrays`."""
        keys = ("capacity", "frame_shape", "frame_dtype", "vec_dim", "stack", "seed")
        buf = cls(**{k: meta[k] for k in keys})
        n = len(arrays["ids"])
        for name in ARRAY_NAMES:
            getattr(buf, name)[:n] = arrays[name]
        buf.total, buf.floor = int(meta["total"]), int(meta["floor"])
        buf.transitions_added = int(meta["transitions_added"])
        # [last_seq, last_id, incarnation]; checkpoints before the incarnation: 2 items (0)
        buf.streams = {a: ActorStream(*map(int, v)) for a, v in meta["streams"].items()}
        buf.lost_by_actor = {a: int(v) for a, v in meta["lost_by_actor"].items()}
        buf.rng.bit_generator.state = meta["rng"]
        return buf
