"""The replay buffer: sampled stacks equal what the actor saw (frames of known content),
across episode boundaries, chunk boundaries, interleaved actors, lost chunks and ring
overwrites; an actor restarted under its name (a new incarnation); termination vs
truncation flags; checkpoint state round trip."""

import json

import numpy as np
import pytest

from learner.replay import ActorStream, ReplayBuffer
from tests.replay_support import chunk

SHAPE = (4, 5)


def encode(uid: int) -> np.ndarray:
    frame = np.full(SHAPE, uid % 251, dtype=np.uint8)
    frame.flat[:3] = [uid & 255, (uid >> 8) & 255, (uid >> 16) & 255]
    return frame


def decode(frames: np.ndarray) -> np.ndarray:
    flat = frames.reshape(*frames.shape[: -len(SHAPE)], -1).astype(np.int64)
    return flat[..., 0] + 256 * flat[..., 1] + 65536 * flat[..., 2]


def simulate_actor(actor: int, n: int, rng, stack: int = 4):
    """Records as an actor emits them + the transitions it saw, keyed by s' frame uid."""
    recs = {
        k: [] for k in ("frames", "vecs", "first", "actions", "rewards", "terminated", "truncated")
    }
    seen, window, left = {}, [], 0
    for t in range(n):
        uid = actor * 100_000 + t
        if left == 0:  # reset: the env's stack is the first frame repeated
            window, left, first, a, r, term, trunc = (
                [uid] * stack,
                int(rng.integers(1, 7)),
                True,
                0,
                0.0,
                False,
                False,
            )
        else:
            prev_window = tuple(window)
            window = [*window[1:], uid]
            left -= 1
            first, a, r = False, int(rng.integers(0, 5)), float(uid % 97)
            term = left == 0 and bool(rng.random() < 0.5)
            trunc = left == 0 and not term
            seen[uid] = (prev_window, tuple(window), a, r, term, trunc, float(uid - 1))
        for k, v in zip(
            recs, (encode(uid), [float(uid), 1, 2, 3], first, a, r, term, trunc), strict=True
        ):
            recs[k].append(v)
    dtypes = dict(
        frames=np.uint8,
        vecs=np.float32,
        first=bool,
        actions=np.int64,
        rewards=np.float32,
        terminated=bool,
        truncated=bool,
    )
    return {k: np.asarray(v, dtype=dtypes[k]) for k, v in recs.items()}, seen


def chunks_of(recs, rng, max_len=7):
    i, out = 0, []
    while i < len(recs["first"]):
        j = i + int(rng.integers(1, max_len + 1))
        out.append({k: v[i:j] for k, v in recs.items()})
        i = j
    return out


def interleave(actors_chunks, rng):
    """Yield (actor, seq, chunk) with each actor's chunks in order, actors mixed at random."""
    pos = [0] * len(actors_chunks)
    while any(p < len(c) for p, c in zip(pos, actors_chunks, strict=True)):
        a = int(rng.choice([i for i, c in enumerate(actors_chunks) if pos[i] < len(c)]))
        yield a, pos[a], actors_chunks[a][pos[a]]
        pos[a] += 1


def check_batch(batch, seen):
    obs, nxt = decode(batch.obs), decode(batch.next_obs)
    for i in range(len(obs)):
        s_win, n_win, a, r, term, trunc, vec0 = seen[int(nxt[i, -1])]
        assert tuple(obs[i]) == s_win and tuple(nxt[i]) == n_win
        assert (batch.actions[i], batch.rewards[i]) == (a, r)
        assert (bool(batch.terminated[i]), bool(batch.truncated[i])) == (term, trunc)
        assert batch.obs_vec[i, 0] == vec0 and batch.next_vec[i, 0] == nxt[i, -1]


def fill(buf, n_actors, n_steps, seed, first_actor=0):
    rng = np.random.default_rng(seed)
    seen, all_chunks = {}, []
    for a in range(first_actor, first_actor + n_actors):
        recs, s = simulate_actor(a, n_steps, rng, stack=buf.stack)
        seen.update(s)
        all_chunks.append(chunks_of(recs, rng))
    for a, seq, ch in interleave(all_chunks, rng):
        buf.add_chunk(chunk(f"actor{a + first_actor}", seq, **ch))
    return seen


def test_single_actor_stacks_across_episode_boundaries():
    buf = ReplayBuffer(capacity=1000, frame_shape=SHAPE, stack=4)
    seen = fill(buf, 1, 300, seed=1)
    assert buf.transitions_added == len(seen)
    sampled = set()
    for _ in range(40):
        b = buf.sample(64)
        check_batch(b, seen)
        sampled |= set(decode(b.next_obs)[:, -1].tolist())
    # transitions right after a reset (repeated first frame) were drawn and checked too
    assert any(len(set(seen[u][0])) == 1 for u in sampled)
    assert len(sampled) > 0.9 * len(seen)


def test_interleaved_actors_and_chunk_boundaries():
    buf = ReplayBuffer(capacity=5000, frame_shape=SHAPE, stack=4)
    seen = fill(buf, 5, 400, seed=2)
    for _ in range(30):
        check_batch(buf.sample(64), seen)
    assert buf.lost_by_actor == {}


def test_ring_overwrite_never_yields_stale_stacks():
    buf = ReplayBuffer(capacity=97, frame_shape=SHAPE, stack=4)
    seen = fill(buf, 3, 500, seed=3)
    assert buf.total == 1500 and buf.size == 97
    for _ in range(50):
        b = buf.sample(32)
        check_batch(b, seen)
        assert decode(b.next_obs)[:, -1].min() % 100_000 >= 500 - 97 * 2  # only recent ones


def test_lost_chunk_skips_until_next_first():
    rng = np.random.default_rng(4)
    recs, seen = simulate_actor(0, 200, rng)
    chunks = chunks_of(recs, rng)
    buf = ReplayBuffer(capacity=1000, frame_shape=SHAPE, stack=4)
    dropped = {3, 10, 11}
    skipped = 0
    for seq, ch in enumerate(chunks):
        if seq not in dropped:
            skipped += buf.add_chunk(chunk("a", seq, **ch)).skipped
    assert buf.lost_by_actor == {"a": 3}
    assert skipped > 0
    for _ in range(30):
        check_batch(buf.sample(64), seen)  # no stack spans the gap


def test_duplicate_chunk_is_not_stored_twice():
    rng = np.random.default_rng(10)
    recs, seen = simulate_actor(0, 60, rng)
    chunks = chunks_of(recs, rng)
    buf = ReplayBuffer(capacity=500, frame_shape=SHAPE)
    for seq in [0, 1, 2, 1, 2, 3, *range(4, len(chunks))]:  # 1 and 2 resent
        res = buf.add_chunk(chunk("a", seq, **chunks[seq]))
    assert buf.total == 60 and not res.duplicate and buf.lost_by_actor == {}
    assert buf.add_chunk(chunk("a", 0, **chunks[0])).duplicate
    for _ in range(10):
        check_batch(buf.sample(64), seen)


def test_restarted_actor_under_the_same_name_is_a_new_stream():
    rng = np.random.default_rng(12)
    old_recs, old_seen = simulate_actor(0, 80, rng)
    new_recs, new_seen = simulate_actor(1, 60, rng)
    old, new = chunks_of(old_recs, rng), chunks_of(new_recs, rng)
    buf = ReplayBuffer(capacity=500, frame_shape=SHAPE)
    for seq, ch in enumerate(old):
        buf.add_chunk(chunk("a", seq, **ch, incarnation=11))
    # restarted: seq from 0 again, below the old stream's last seq, under a new incarnation
    results = [buf.add_chunk(chunk("a", seq, **ch, incarnation=22)) for seq, ch in enumerate(new)]
    assert not any(r.duplicate for r in results) and sum(r.skipped for r in results) == 0
    assert buf.total == 140 and buf.transitions_added == len(old_seen) + len(new_seen)
    assert buf.lost_by_actor == {}  # a new baseline: no loss counted for the restart
    # resends within one incarnation stay duplicates
    assert buf.add_chunk(chunk("a", 1, **new[1], incarnation=22)).duplicate
    assert (buf.streams["a"].incarnation, buf.streams["a"].last_seq) == (22, len(new) - 1)
    for _ in range(20):
        check_batch(buf.sample(64), old_seen | new_seen)


def test_new_incarnation_chain_restarts_at_its_next_first():
    rng = np.random.default_rng(13)
    old_recs, _ = simulate_actor(0, 40, rng)
    new_recs, _ = simulate_actor(1, 40, rng)
    buf = ReplayBuffer(capacity=200, frame_shape=SHAPE)
    buf.add_chunk(chunk("a", 0, **old_recs, incarnation=1))
    assert buf.streams["a"].last_id == 39  # mid-stream: a next chunk would chain onto it
    start = int(np.flatnonzero(~new_recs["first"])[0])  # its seq 0 was lost, say
    res = buf.add_chunk(chunk("a", 1, **{k: v[start:] for k, v in new_recs.items()}, incarnation=2))
    firsts = np.flatnonzero(new_recs["first"][start:])
    assert (res.duplicate, res.lost_chunks, res.skipped) == (False, 0, firsts[0])
    assert buf.prev[40] == 40  # its first stored record starts a chain, not the old one's


def test_new_actor_mid_episode_waits_for_first():
    rng = np.random.default_rng(5)
    recs, _ = simulate_actor(0, 50, rng)
    buf = ReplayBuffer(capacity=100, frame_shape=SHAPE)
    start = int(np.flatnonzero(~recs["first"])[0])  # a record inside an episode
    firsts = np.flatnonzero(recs["first"][start:])
    res = buf.add_chunk(chunk("late", 7, **{k: v[start:] for k, v in recs.items()}))
    assert res.skipped == firsts[0] and res.lost_chunks == 0


def test_termination_and_truncation_flags():
    buf = ReplayBuffer(capacity=2000, frame_shape=SHAPE)
    seen = fill(buf, 2, 600, seed=6)
    b = buf.sample(512)
    check_batch(b, seen)
    assert b.terminated.any() and b.truncated.any()
    assert not (b.terminated & b.truncated).any()


def test_full_size_frames_and_bytes_per_transition():
    buf = ReplayBuffer(capacity=64)
    assert buf.bytes_per_record() <= 21_000
    frames = np.stack([np.full((120, 160), i, np.uint8) for i in range(10)])
    first = np.zeros(10, bool)
    first[[0, 6]] = True
    z = np.zeros(10)
    buf.add_chunk(
        chunk(
            "x",
            0,
            frames,
            np.zeros((10, 4), np.float32),
            first,
            z.astype(np.int64),
            z.astype(np.float32),
            first * 0 > 0,
            first * 0 > 0,
        )
    )
    b = buf.sample(200)
    newest = b.next_obs[:, -1, 0, 0]
    expect = {1: [0, 0, 0, 0], 2: [0, 0, 0, 1], 5: [1, 2, 3, 4], 7: [6, 6, 6, 6], 9: [6, 6, 7, 8]}
    for n, s in expect.items():
        rows = np.flatnonzero(newest == n)
        if len(rows):
            assert b.obs[rows[0], :, 60, 80].tolist() == s
    assert set(newest.tolist()) <= {1, 2, 3, 4, 5, 7, 8, 9}  # never a `first` as s'


def test_vector_frames_with_stack_one():
    buf = ReplayBuffer(capacity=50, frame_shape=(3,), frame_dtype="float32", vec_dim=0, stack=1)
    n = 6
    frames = np.arange(n * 3, dtype=np.float32).reshape(n, 3)
    first = np.array([1, 0, 0, 1, 0, 0], bool)
    b_kw = dict(
        actions=np.arange(n),
        rewards=np.ones(n, np.float32),
        terminated=np.zeros(n, bool),
        truncated=np.zeros(n, bool),
    )
    buf.add_chunk(chunk("v", 0, frames, np.zeros((n, 0), np.float32), first, **b_kw))
    b = buf.sample(100)
    assert b.obs.shape == (100, 1, 3) and b.obs_vec.shape == (100, 0)
    assert np.array_equal(b.next_obs[:, 0, 0] - 3, b.obs[:, 0, 0])  # s' follows s
    assert set(b.actions.tolist()) == {1, 2, 4, 5}


def test_bad_chunk_shapes_raise():
    buf = ReplayBuffer(capacity=10, frame_shape=SHAPE)
    with pytest.raises(ValueError, match="do not fit"):
        buf.check_fits(np.zeros((2, 3, 3), np.uint8), np.zeros((2, 4), np.float32))
    with pytest.raises(ValueError, match="vecs"):
        buf.check_fits(np.zeros((2, *SHAPE), np.uint8), np.zeros((2, 3), np.float32))


def test_state_round_trip_and_settled_floor():
    buf = ReplayBuffer(capacity=300, frame_shape=SHAPE, seed=9)
    seen = fill(buf, 3, 150, seed=7)
    meta = buf.state_meta()
    arrays = {k: v.copy() for k, v in buf.state_arrays().items()}
    restored = ReplayBuffer.from_state(meta, arrays)
    assert np.array_equal(decode(restored.sample(64).next_obs), decode(buf.sample(64).next_obs))
    # arrays written while inserts went on: slots overwritten meanwhile must not be sampled
    seen2 = fill(buf, 2, 60, seed=8, first_actor=5)  # 120 more records overwrite 120 oldest slots
    torn = {k: v.copy() for k, v in buf.state_arrays().items()}
    settled = ReplayBuffer.settle_meta(meta, buf.total)
    restored = ReplayBuffer.from_state(settled, torn)
    assert restored.floor == 450 + 120 - 300
    for _ in range(20):
        b = restored.sample(64)
        check_batch(b, seen)  # only records from before the snapshot, all consistent
        assert not set(decode(b.next_obs)[:, -1].tolist()) & set(seen2)


def test_state_keeps_incarnations_and_loads_checkpoints_without_them():
    buf = ReplayBuffer(capacity=100, frame_shape=SHAPE)
    recs, _ = simulate_actor(0, 20, np.random.default_rng(14))
    buf.add_chunk(chunk("a", 3, **recs, incarnation=2**64 - 1))
    buf.add_chunk(chunk("b", 0, **recs))
    meta = json.loads(json.dumps(buf.state_meta()))  # as state.json holds it
    arrays = {k: v.copy() for k, v in buf.state_arrays().items()}
    restored = ReplayBuffer.from_state(meta, arrays)
    assert restored.streams == buf.streams and restored.streams["a"].incarnation == 2**64 - 1
    assert restored.add_chunk(chunk("a", 3, **recs, incarnation=2**64 - 1)).duplicate
    # a checkpoint from before the field: [last_seq, last_id] → incarnation 0
    old = {**meta, "streams": {a: s[:2] for a, s in meta["streams"].items()}}
    streams = ReplayBuffer.from_state(old, arrays).streams
    assert streams["a"] == ActorStream(3, 19, 0) and streams["b"] == ActorStream(0, 39, 0)


def test_prefault_only_on_a_fresh_buffer():
    buf = ReplayBuffer(capacity=300, frame_shape=SHAPE)
    buf.prefault()
    seen = fill(buf, 2, 100, seed=11)
    check_batch(buf.sample(64), seen)
    with pytest.raises(ValueError, match="fresh"):
        buf.prefault()
