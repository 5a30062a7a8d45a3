"""The replay buffer: each frame stored once, stacks rebuilt at sample time.

Records arrive as the experience chunks of DESIGN.md: record i is an observation; unless
`first[i]`, it is s' of the transition (previous record, action[i], reward[i],
terminated[i], truncated[i]) → record i. Every stored record gets a global id (its
insertion number; its slot is id % capacity) and a `prev` pointer to the id of the same
actor's previous record (itself for a `first` record, so the frames before an episode's
first observation are that observation repeated, as the env's reset stack is). Actors may
interleave freely: a stack follows `prev`, never slot − 1. A `next` pointer (derived from
`prev`, rebuilt on load) links a record to its successor for n-step returns.

A stack of s' is the chain c0 = id, c1 = prev(c0), ..., c_{stack-1}; s is c1..c_stack. A
sample is valid while every slot of its chain still holds the id the chain expects (the
ring has not overwritten it). At 160×120 one stored transition costs 19,200 frame bytes
plus ≈48 bytes of vectors and bookkeeping, ≈19.3 KB (stacked float32 s, s' would be
≈600 KB).

The recipe switches (docs/LEARNER.md "Recipe"), all off by default:

- `n_step` > 1: the return of the next n steps, walked forward along `next` at sample
  time (`nstep_return`); a terminal ends it (no bootstrap), a truncation ends it and
  bootstraps there, a broken chain (lost chunk, a successor not yet received, or
  overwritten by the ring) shortens it. The batch's `discount` is γ^m for the m steps taken.
- `prioritized`: proportional prioritized replay (Schaul et al. 2016) over a sum tree.
- `demo_capacity` > 0: chunks with `demo` go to a separate ring of that size (never
  evicted by online data); `demo_fraction` of every batch comes from it (`is_demo`).

Every record also keeps an `expert` label, the action a teacher chose (or would have
chosen) in the transition's state, for DQfD's margin loss: a demonstration's own action
in the demonstration partition, a DAgger label (`ExpChunk.expert`) on a student's record,
−1 where there is none. The batch carries it as `expert`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from common.task import FRAME_SHAPE, GOAL_DIM, REPLAY_CAPACITY, STACK
from common.wire import ExpChunk
from learner.sumtree import SumTree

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
DERIVED_NAMES = ("next",)  # rebuilt from `prev` on load, never saved
LABELS = "expert"  # saved; checkpoints from before the labels load with their defaults
PRIORITIES = "priorities"  # saved array of the sum tree's leaves, when prioritized
DEMO_PREFIX = "demo."  # array names of the demonstration partition in a checkpoint
BATCH_ARRAYS = (
    "obs",
    "obs_vec",
    "actions",
    "rewards",
    "next_obs",
    "next_vec",
    "terminated",
    "truncated",
    "discount",
    "expert",
)
RECIPE_KEYS = (
    "n_step",
    "gamma",
    "prioritized",
    "alpha",
    "beta0",
    "beta_updates",
    "priority_eps",
    "demo_capacity",
    "demo_fraction",
)


@dataclass(frozen=True)
class Batch:
    """A sampled batch of transitions (numpy, ready for torch.from_numpy). The optional
    fields are always set by `ReplayBuffer.sample`; hand-built batches may leave them."""

    obs: np.ndarray  # [B, stack, *frame_shape]
    obs_vec: np.ndarray  # [B, vec_dim]
    actions: np.ndarray  # [B] int64
    rewards: np.ndarray  # [B] float32: Σ_{k<m} γ^k r_{t+k} (the reward when n_step = 1)
    next_obs: np.ndarray  # [B, stack, *frame_shape]: s_{t+m}
    next_vec: np.ndarray  # [B, vec_dim]
    terminated: np.ndarray  # [B] bool: no bootstrap
    truncated: np.ndarray  # [B] bool: bootstraps (time limit only)
    discount: np.ndarray | None = None  # [B] float32 γ^m; None: γ of the agent
    expert: np.ndarray | None = None  # [B] int64 a teacher's action at s, −1: no label
    weights: np.ndarray | None = None  # [B] float32 importance weights; None: all 1
    is_demo: np.ndarray | None = None  # [B] bool: from the demonstration partition
    indices: np.ndarray | None = None  # [B] int64 keys for update_priorities


@dataclass
class ActorStream:
    """Per-actor continuity: the last chunk seq seen and the id of its last stored record,
    within one incarnation (one start) of the actor."""

    last_seq: int = -1
    last_id: int = -1  # -1: broken (start, or a chunk was lost) → wait for the next `first`
    incarnation: int = 0
    demo: bool = False  # which partition last_id is in


@dataclass(frozen=True)
class ChunkResult:
    """What one chunk did to the buffer."""

    stored: int  # records stored
    transitions: int  # of which transitions (records that are not `first`)
    skipped: int  # records dropped while waiting for a `first` after a loss
    lost_chunks: int  # chunks missing before this one (seq gap)
    duplicate: bool = False  # seq already taken (a resend): nothing stored


def nstep_return(
    rewards: np.ndarray,  # [B, n] r_t … r_{t+n−1}, 0 past the walk's end
    steps: np.ndarray,  # [B] m ∈ 1..n: rewards taken
    gamma: float,
) -> tuple[np.ndarray, np.ndarray]:
    """G = Σ_{k<m} γ^k r_{t+k} and the discount γ^m of the bootstrap (Sutton 1988; Rainbow,
    Hessel et al. 2018): the target is G + γ^m (1 − terminal) Q(s_{t+m}, a*). [B], [B]."""
    k = np.arange(rewards.shape[1])
    taken = k[None, :] < steps[:, None]  # [B, n]
    g = (np.where(taken, rewards, 0.0) * gamma ** k[None, :]).sum(axis=1)
    return g.astype(np.float32), (gamma ** steps.astype(np.float64)).astype(np.float32)


def importance_weights(probs: np.ndarray, n: np.ndarray, beta: float) -> np.ndarray:
    """w_i = (N · P(i))^−β / max_j w_j, Schaul et al. 2016 sec. 3.4 and alg. 1; N is the
    size of the partition each sample came from; the max is over the batch (as Dopamine)."""
    w = (n * probs) ** (-beta)
    return (w / w.max()).astype(np.float32)


def annealed_beta(beta0: float, updates: int, over: int) -> float:
    """β from β₀ linearly to 1 over `over` updates (Schaul et al. 2016 sec. 3.4)."""
    return beta0 + (1.0 - beta0) * min(1.0, updates / over)


@dataclass
class ReplayBuffer:
    """Ring buffer of single frames; see the module docstring."""

    capacity: int = REPLAY_CAPACITY
    frame_shape: tuple[int, ...] = FRAME_SHAPE
    frame_dtype: str = "uint8"
    vec_dim: int = GOAL_DIM
    stack: int = STACK
    seed: int = 0
    n_step: int = 1  # returns over n steps (1: the one-step transition)
    gamma: float = 0.99  # discount of the n-step sum and of `discount`
    prioritized: bool = False  # proportional prioritized sampling
    alpha: float = 0.6  # P(i) ∝ p_i^α
    beta0: float = 0.4  # importance-weight exponent at update 0 …
    beta_updates: int = 100_000  # … annealed to 1 over this many priority updates
    priority_eps: float = 1e-6  # p_i = |δ_i| + ε
    demo_capacity: int = 0  # slots of the demonstration partition (0: none)
    demo_fraction: float = 0.25  # share of each batch from the demonstration partition
    total: int = 0  # records ever stored; the next record's id
    floor: int = 0  # ids below this are invalid (raised when restored from a checkpoint)
    transitions_added: int = 0
    streams: dict[str, ActorStream] = field(default_factory=dict)
    lost_by_actor: dict[str, int] = field(default_factory=dict)
    max_priority: float = 1.0  # the largest p so far: a new transition's priority
    priority_updates: int = 0  # update_priorities calls (drives β)

    def __post_init__(self) -> None:
        self.frame_shape = tuple(self.frame_shape)
        if self.n_step < 1 or self.stack < 1:
            raise ValueError("n_step and stack must be ≥ 1")
        cap = self.capacity
        self.frames = np.zeros((cap, *self.frame_shape), dtype=self.frame_dtype)
        self.vecs = np.zeros((cap, self.vec_dim), dtype=np.float32)
        self.actions = np.zeros(cap, dtype=np.int64)
        self.expert = np.full(cap, -1, dtype=np.int16)
        self.rewards = np.zeros(cap, dtype=np.float32)
        self.terminated = np.zeros(cap, dtype=bool)
        self.truncated = np.zeros(cap, dtype=bool)
        self.is_transition = np.zeros(cap, dtype=bool)
        self.ids = np.full(cap, -1, dtype=np.int64)
        self.prev = np.full(cap, -1, dtype=np.int64)
        self.next = np.full(cap, -1, dtype=np.int64)
        self.rng = np.random.default_rng(self.seed)
        self.tree = SumTree(cap) if self.prioritized else None
        self.demos: ReplayBuffer | None = None
        if self.demo_capacity > 0:
            opts = {k: getattr(self, k) for k in RECIPE_KEYS if k != "demo_capacity"}
            self.demos = ReplayBuffer(
                capacity=self.demo_capacity,
                frame_shape=self.frame_shape,
                frame_dtype=self.frame_dtype,
                vec_dim=self.vec_dim,
                stack=self.stack,
                seed=self.seed + 1,
                **opts,
            )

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
        if self.demos is not None:
            self.demos.prefault(block)

    # ---- insertion -------------------------------------------------------------------
    @property
    def size(self) -> int:
        """Slots filled (records held), ≤ capacity."""
        return min(self.total, self.capacity)

    def bytes_per_record(self) -> int:
        """Bytes of storage per stored record (= per transition in steady state)."""
        return sum(
            getattr(self, n).itemsize * int(np.prod(getattr(self, n).shape[1:]))
            for n in (*ARRAY_NAMES, LABELS, *DERIVED_NAMES)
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

    def add_chunk(self, chunk: ExpChunk) -> ChunkResult:
        """Store one experience chunk, keeping per-actor continuity by (`incarnation`,
        `seq`). A `demo` chunk goes to the demonstration partition when there is one (else
        it is ordinary experience); a stream that changes partition restarts at its next
        `first` (no stack spans two partitions)."""
        actor, seq, incarnation = chunk.actor, chunk.seq, chunk.incarnation
        self.check_fits(chunk.frames, chunk.vecs)
        if self.is_duplicate(actor, seq, incarnation):
            return ChunkResult(0, 0, 0, 0, duplicate=True)
        demo = bool(chunk.demo) and self.demos is not None
        ring = self.demos if demo else self
        if len(chunk) > ring.capacity:
            raise ValueError(f"chunk of {len(chunk)} records exceeds the capacity {ring.capacity}")
        stream = self.streams.get(actor)
        if stream is None or stream.incarnation != incarnation:
            # a new actor, or one restarted under the same name (its seq from 0 again):
            # a new baseline, and its chain restarts at its next `first`
            stream = self.streams[actor] = ActorStream(incarnation=incarnation)
        lost = self._advance_seq(actor, stream, seq)
        if stream.demo != demo:
            stream.last_id, stream.demo = -1, demo
        first = np.asarray(chunk.first, dtype=bool)
        start = 0
        if stream.last_id < 0 and not first[0]:  # broken stream: skip to the next `first`
            firsts = np.flatnonzero(first)
            start = int(firsts[0]) if len(firsts) else len(first)
        if start == len(first):
            return ChunkResult(0, 0, start, lost)
        # a demonstration labels itself, unless it carries labels (a DAgger file's planner)
        labels = chunk.expert if chunk.expert is not None else chunk.actions if demo else None
        n, added = ring._store(chunk, start, stream.last_id, self.max_priority, labels)
        stream.last_id = ring.total - 1
        return ChunkResult(n, added, start, lost)

    def _store(
        self, chunk: ExpChunk, start: int, last_id: int, priority: float,
        labels: np.ndarray | None = None,
    ) -> tuple[int, int]:  # fmt: skip
        """Write records start.. of `chunk` into this ring, chained onto `last_id`, with
        the `expert` labels (None: none); return (records, transitions) stored."""
        keep = slice(start, len(chunk))
        f = np.asarray(chunk.first, dtype=bool)[keep]
        n = len(f)
        new_ids = self.total + np.arange(n, dtype=np.int64)
        prev = new_ids - 1
        prev[f] = new_ids[f]
        if not f[0]:
            prev[0] = last_id
        slots = new_ids % self.capacity
        self.frames[slots] = chunk.frames[keep]
        self.vecs[slots] = chunk.vecs[keep]
        self.actions[slots] = chunk.actions[keep]
        self.expert[slots] = -1 if labels is None else np.where(f, -1, labels[keep])
        self.rewards[slots] = chunk.rewards[keep]
        self.terminated[slots] = chunk.terminated[keep]
        self.truncated[slots] = chunk.truncated[keep]
        self.is_transition[slots] = ~f
        self.ids[slots] = new_ids
        self.prev[slots] = prev
        self.next[slots] = -1
        self._link(prev[~f], new_ids[~f])
        if self.tree is not None:  # one or two contiguous ranges of slots (the ring wraps)
            prio = np.where(f, 0.0, priority**self.alpha)
            split = min(n, self.capacity - int(slots[0]))
            self.tree.update_range(int(slots[0]), prio[:split])
            self.tree.update_range(0, prio[split:])
        self.total += n
        added = int(n - f.sum())
        self.transitions_added += added
        return n, added

    def _link(self, prev: np.ndarray, ids: np.ndarray) -> None:
        """next[prev] = id where the slot of prev still holds it."""
        held = self.ids[prev % self.capacity] == prev
        self.next[prev[held] % self.capacity] = ids[held]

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
    def _live(self, ids: np.ndarray) -> np.ndarray:
        """Whether each id is still held by its slot (and inside [floor, total))."""
        return (ids >= self.floor) & (ids < self.total) & (self.ids[ids % self.capacity] == ids)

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

    @property
    def beta(self) -> float:
        """The importance-weight exponent now (annealed with the priority updates)."""
        return annealed_beta(self.beta0, self.priority_updates, self.beta_updates)

    def sample(self, batch_size: int, max_tries: int = 64, demos_only: bool = False) -> Batch:
        """Sample valid transitions (vectorised rejection of stale/`first` slots): uniformly,
        or ∝ p^α when prioritized; `demo_fraction` of them from the demonstration partition
        (all of them with `demos_only`: DQfD's pre-training)."""
        n_demo = 0
        if self.demos is not None and self.demos.transitions_added:
            whole = demos_only or self.total == 0
            n_demo = batch_size if whole else round(self.demo_fraction * batch_size)
        elif demos_only:
            raise ValueError("no demonstrations to sample")
        if self.total == 0 and n_demo == 0:
            raise ValueError("cannot sample from an empty replay buffer")
        parts = []
        if n_demo < batch_size:
            parts.append(self._pick(batch_size - n_demo, max_tries))
        if n_demo:
            try:
                parts.append(self.demos._pick(n_demo, max_tries))
            except ValueError:  # demonstrations all stale: the batch is online data only
                if self.total == 0 or demos_only:
                    raise
                parts.append(self._pick(n_demo, max_tries))
        return self._assemble(parts)

    def _pick(self, n: int, max_tries: int) -> dict[str, np.ndarray]:
        """n valid chains of this ring (+ their slots and sampling probabilities)."""
        if self.total == 0:
            raise ValueError("cannot sample from an empty replay buffer")
        chains, slots = [], []
        need = n
        for _ in range(max_tries):
            if self.tree is None:
                cand = self.rng.integers(0, self.size, size=2 * need + 8)
            elif self.tree.total > 0:
                cand = self.tree.stratified(need, self.rng)
            else:
                break
            chain, ok = self._chains(cand)
            if self.tree is not None and not ok.all():  # stale or `first`: never again
                self.tree.update(cand[~ok], np.zeros(int((~ok).sum())))
            chains.append(chain[ok][:need])
            slots.append(cand[ok][:need])
            need -= len(chains[-1])
            if need == 0:
                break
        if need:
            raise ValueError("replay buffer holds too few valid transitions to sample")
        part = {"chain": np.concatenate(chains), "slots": np.concatenate(slots)}
        if self.tree is not None:
            part["probs"] = self.tree.get(part["slots"]) / self.tree.total
        part["ring"] = self  # type: ignore[assignment]
        return part

    def _assemble(self, parts: list[dict[str, Any]]) -> Batch:
        pieces = [p["ring"]._gather(p["chain"]) for p in parts]
        if len(pieces) == 1:  # the common case: no copies
            cat = {name: getattr(pieces[0], name) for name in BATCH_ARRAYS}
        else:
            cat = {n: np.concatenate([getattr(b, n) for b in pieces]) for n in BATCH_ARRAYS}
        is_demo = np.concatenate([np.full(len(p["slots"]), p["ring"] is not self) for p in parts])
        offset = [0 if p["ring"] is self else self.capacity for p in parts]
        indices = np.concatenate([p["slots"] + o for p, o in zip(parts, offset, strict=True)])
        weights = None
        if self.prioritized:
            probs = np.concatenate([p["probs"] for p in parts])
            sizes = np.concatenate([np.full(len(p["slots"]), p["ring"].size) for p in parts])
            weights = importance_weights(probs, sizes, self.beta)
        return Batch(**cat, weights=weights, is_demo=is_demo, indices=indices)

    def _gather(self, chain: np.ndarray) -> Batch:
        if self.n_step > 1:
            return self._gather_nstep(chain)
        slots = chain[:, ::-1] % self.capacity  # [B, stack+1]: c_stack … c1, c0 (oldest → newest)
        frames = self.frames[slots]  # [B, stack+1, *frame_shape]
        s, s_next = slots[:, -2], slots[:, -1]
        return Batch(
            obs=frames[:, :-1],  # c_stack .. c1
            obs_vec=self.vecs[s],
            actions=self.actions[s_next],
            expert=self.expert[s_next].astype(np.int64),
            rewards=self.rewards[s_next],
            next_obs=frames[:, 1:],  # c_{stack-1} .. c0
            next_vec=self.vecs[s_next],
            terminated=self.terminated[s_next],
            truncated=self.truncated[s_next],
            discount=np.full(len(chain), self.gamma, dtype=np.float32),
        )

    def _walk(self, c0: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Follow `next` from each transition's s' record c0 for up to n − 1 more steps,
        stopping after a terminal or truncated record and before a broken link. Returns the
        rewards met [B, n], the steps taken m [B] and the last record's id [B]."""
        cap = self.capacity
        rewards = np.zeros((len(c0), self.n_step), dtype=np.float64)
        rewards[:, 0] = self.rewards[c0 % cap]
        steps = np.ones(len(c0), dtype=np.int64)
        end = c0.copy()
        done = self.terminated[c0 % cap] | self.truncated[c0 % cap]
        for k in range(1, self.n_step):
            nxt = self.next[end % cap]
            go = ~done & self._live(nxt)
            s = nxt[go] % cap
            rewards[go, k] = self.rewards[s]
            end[go], steps[go] = nxt[go], k + 1
            done[go] = self.terminated[s] | self.truncated[s]
            done |= ~go
        return rewards, steps, end

    def _gather_nstep(self, chain: np.ndarray) -> Batch:
        rewards, steps, end = self._walk(chain[:, 0])
        ret, discount = nstep_return(rewards, steps, self.gamma)
        end_chain, _ = self._chains(end % self.capacity)  # live by construction
        s_slots = chain[:, :0:-1] % self.capacity  # [B, stack]: c_stack … c1
        n_slots = end_chain[:, -2::-1] % self.capacity  # [B, stack]: … end
        s, e = s_slots[:, -1], n_slots[:, -1]
        return Batch(
            obs=self.frames[s_slots],
            obs_vec=self.vecs[s],
            actions=self.actions[chain[:, 0] % self.capacity],
            expert=self.expert[chain[:, 0] % self.capacity].astype(np.int64),
            rewards=ret,
            next_obs=self.frames[n_slots],
            next_vec=self.vecs[e],
            terminated=self.terminated[e],
            truncated=self.truncated[e],
            discount=discount,
        )

    def update_priorities(self, indices: np.ndarray | None, td_abs: np.ndarray) -> None:
        """p_i = |δ_i| + ε for the sampled keys (`Batch.indices`) after an update; the
        largest p so far is what new transitions enter with. No-op unless prioritized."""
        if not self.prioritized or indices is None:
            return
        p = np.abs(np.asarray(td_abs, dtype=np.float64)) + self.priority_eps
        self.max_priority = max(self.max_priority, float(p.max()))
        online = indices < self.capacity
        self.tree.update(indices[online], p[online] ** self.alpha)
        if self.demos is not None and not online.all():
            self.demos.tree.update(indices[~online] - self.capacity, p[~online] ** self.alpha)
        self.priority_updates += 1

    # ---- checkpoints -----------------------------------------------------------------
    def state_arrays(self) -> dict[str, np.ndarray]:
        """Live views (no copy) of the filled part of every array, for saving."""
        n = self.size
        arrays = {name: getattr(self, name)[:n] for name in (*ARRAY_NAMES, LABELS)}
        if self.tree is not None:
            arrays[PRIORITIES] = self.tree.nodes[self.tree.leaves : self.tree.leaves + n]
        if self.demos is not None:
            arrays.update({DEMO_PREFIX + k: v for k, v in self.demos.state_arrays().items()})
        return arrays

    def state_meta(self) -> dict[str, Any]:
        """The JSON-able rest of the state, taken at snapshot time."""
        meta = {
            "capacity": self.capacity,
            "frame_shape": list(self.frame_shape),
            "frame_dtype": self.frame_dtype,
            "vec_dim": self.vec_dim,
            "stack": self.stack,
            "seed": self.seed,
            "total": self.total,
            "floor": self.floor,
            "transitions_added": self.transitions_added,
            "streams": {
                a: [s.last_seq, s.last_id, s.incarnation, int(s.demo)]
                for a, s in self.streams.items()
            },
            "lost_by_actor": dict(self.lost_by_actor),
            "rng": self.rng.bit_generator.state,
            **{k: getattr(self, k) for k in RECIPE_KEYS},
            "max_priority": self.max_priority,
            "priority_updates": self.priority_updates,
        }
        if self.demos is not None:
            meta["demo"] = self.demos.state_meta()
        return meta

    @staticmethod
    def settle_meta(
        meta: dict[str, Any], total_after_write: int, demo_total_after_write: int | None = None
    ) -> dict[str, Any]:
        """Arrays written while the learner kept inserting are exact except in the slots
        the ring overwrote meanwhile: ids [meta.total − cap, total_after_write − cap).
        Raise the floor past them (and ids ≥ meta.total are excluded by `total`). The
        demonstration partition is settled alike."""
        settled = dict(meta)
        settled["floor"] = max(meta["floor"], total_after_write - meta["capacity"])
        if meta.get("demo") is not None and demo_total_after_write is not None:
            settled["demo"] = ReplayBuffer.settle_meta(meta["demo"], demo_total_after_write)
        return settled

    @classmethod
    def from_state(cls, meta: dict[str, Any], arrays: dict[str, np.ndarray]) -> ReplayBuffer:
        """Rebuild a buffer saved with `state_meta`/`settle_meta` + `state_arrays`.
        Checkpoints from before the recipe load with every switch off."""
        keys = ("capacity", "frame_shape", "frame_dtype", "vec_dim", "stack", "seed")
        buf = cls(**{k: meta[k] for k in keys + RECIPE_KEYS if k in meta})
        buf._restore(meta, arrays)
        return buf

    def _restore(
        self, meta: dict[str, Any], arrays: dict[str, np.ndarray], demo: bool = False
    ) -> None:
        n = len(arrays["ids"])
        for name in ARRAY_NAMES:
            getattr(self, name)[:n] = arrays[name]
        if LABELS in arrays:
            self.expert[:n] = arrays[LABELS]
        else:  # saved before the labels: a demonstration's label is its action
            self.expert[:n] = np.where(self.is_transition[:n], self.actions[:n], -1) if demo else -1
        self.total, self.floor = int(meta["total"]), int(meta["floor"])
        self.transitions_added = int(meta["transitions_added"])
        # [last_seq, last_id, incarnation, demo]; older checkpoints: 2 or 3 items
        self.streams = {a: _stream(v) for a, v in meta["streams"].items()}
        self.lost_by_actor = {a: int(v) for a, v in meta["lost_by_actor"].items()}
        self.rng.bit_generator.state = meta["rng"]
        self.max_priority = float(meta.get("max_priority", 1.0))
        self.priority_updates = int(meta.get("priority_updates", 0))
        ids = self.ids[:n]
        linked = self.is_transition[:n] & self._live(ids)
        self._link(self.prev[:n][linked], ids[linked])
        if self.tree is not None:  # saved priorities, or (older files) the max for all
            saved = arrays.get(PRIORITIES)
            prio = (
                np.asarray(saved)
                if saved is not None
                else np.full(n, self.max_priority**self.alpha)
            )
            self.tree.update(np.arange(n), np.where(linked, prio, 0.0))
        if self.demos is not None and meta.get("demo") is not None:
            sub = {k[len(DEMO_PREFIX) :]: v for k, v in arrays.items() if k.startswith(DEMO_PREFIX)}
            self.demos._restore(meta["demo"], sub, demo=True)


def _stream(v: list) -> ActorStream:
    last_seq, last_id, *rest = (int(x) for x in v)
    incarnation = rest[0] if rest else 0
    return ActorStream(last_seq, last_id, incarnation, bool(rest[1]) if len(rest) > 1 else False)
