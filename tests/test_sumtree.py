"""The sum tree and proportional prioritized replay (Schaul et al. 2016) on hand-computed
numbers: prefix-sum queries, P(i) = p_i^α / Σ p^α, importance weights, β annealing, new
transitions at the max priority, write-back, and priorities kept by a checkpoint."""

import numpy as np
import pytest

from learner.replay import ReplayBuffer, annealed_beta, importance_weights
from learner.sumtree import SumTree
from tests.replay_support import chunk


def test_prefix_sum_queries_hand_computed():
    tree = SumTree(4)
    tree.update(np.arange(4), np.array([1.0, 2.0, 3.0, 4.0]))
    assert tree.total == 10.0
    # cumulative [1, 3, 6, 10]: slot 3 owns [6, 10), i.e. probability 4 / 10 = 0.4
    got = tree.find(np.array([0.0, 0.99, 1.0, 2.99, 3.0, 5.99, 6.0, 9.99, 10.0]))
    assert got.tolist() == [0, 0, 1, 1, 2, 2, 3, 3, 3]


def test_sampling_frequency_and_updates():
    tree = SumTree(5)  # not a power of two: padded with empty leaves
    tree.update(np.arange(4), np.array([1.0, 2.0, 3.0, 4.0]))
    counts = np.bincount(tree.stratified(100_000, np.random.default_rng(0)), minlength=5)
    assert counts.tolist() == [10_000, 20_000, 30_000, 40_000, 0]  # stratified: exact here
    tree.update(np.array([3, 0, 3]), np.array([9.0, 0.0, 0.5]))  # the last write wins
    assert tree.total == 5.5 and tree.get(np.array([0, 3])).tolist() == [0.0, 0.5]
    with pytest.raises(ValueError):
        tree.update(np.array([1]), np.array([-1.0]))


def test_importance_weights_and_beta_hand_computed():
    # P = [0.1, 0.4], N = 4, β = 0.5: (N·P)^−β = [0.4^−0.5, 1.6^−0.5]; ÷ max → [1, 0.5]
    assert importance_weights(np.array([0.1, 0.4]), np.array([4, 4]), 0.5).tolist() == [1.0, 0.5]
    assert annealed_beta(0.4, 0, 100) == 0.4
    assert annealed_beta(0.4, 50, 100) == pytest.approx(0.7)
    assert annealed_beta(0.4, 500, 100) == 1.0


def per_buffer(**kw):
    return ReplayBuffer(
        capacity=16,
        frame_shape=(1,),
        frame_dtype="float32",
        vec_dim=0,
        stack=1,
        prioritized=True,
        **kw,
    )


def five_records():
    """f0 (first), then 4 transitions into f1..f4."""
    n = 5
    return chunk(
        "a",
        0,
        np.arange(n, dtype=np.float32).reshape(n, 1),
        np.zeros((n, 0), np.float32),
        np.arange(n) == 0,
        np.zeros(n, np.int64),
        np.ones(n, np.float32),
        np.zeros(n, bool),
        np.zeros(n, bool),
    )


def test_new_transitions_enter_at_max_priority_then_follow_td_errors():
    buf = per_buffer(alpha=1.0, priority_eps=0.0, beta0=0.5, beta_updates=4)
    buf.add_chunk(five_records())
    assert buf.tree.get(np.arange(5)).tolist() == [0.0, 1.0, 1.0, 1.0, 1.0]  # `first`: never
    b = buf.sample(4)
    assert sorted(b.indices.tolist()) == [1, 2, 3, 4] and b.weights.tolist() == [1.0] * 4
    # |δ| = 1, 2, 3, 4 for slots 1..4 (α = 1): P = 0.1, 0.2, 0.3, 0.4
    buf.update_priorities(np.array([1, 2, 3, 4]), np.array([-1.0, 2.0, 3.0, -4.0]))
    assert buf.max_priority == 4.0 and buf.priority_updates == 1 and buf.beta == 0.625
    b = buf.sample(10)
    assert np.bincount(b.indices, minlength=5).tolist() == [0, 1, 2, 3, 4]
    # w = (N · P)^−β / max w with N = 5 slots held, β = 0.625
    p = b.indices / 10
    expect = (5 * p) ** -0.625 / (5 * 0.1) ** -0.625
    assert np.allclose(b.weights, expect) and b.weights.max() == 1.0
    buf.add_chunk(chunk("a", 1, *[np.asarray(x)[1:2] for x in (
        five_records().frames, five_records().vecs, np.zeros(5, bool), np.zeros(5, np.int64),
        np.ones(5, np.float32), np.zeros(5, bool), np.zeros(5, bool))]))  # fmt: skip
    assert buf.tree.get(np.array([5])).tolist() == [4.0]  # the max so far


def test_priorities_survive_a_checkpoint_or_reset_to_max():
    buf = per_buffer(alpha=0.5)
    buf.add_chunk(five_records())
    buf.update_priorities(np.array([1, 2]), np.array([3.0, 8.0]))
    meta, arrays = buf.state_meta(), {k: v.copy() for k, v in buf.state_arrays().items()}
    restored = ReplayBuffer.from_state(meta, arrays)
    assert np.array_equal(restored.tree.get(np.arange(5)), buf.tree.get(np.arange(5)))
    assert restored.max_priority == buf.max_priority and restored.priority_updates == 1
    del arrays["priorities"]  # a checkpoint written without priorities: all at the max
    old = ReplayBuffer.from_state(meta, arrays)
    assert np.allclose(old.tree.get(np.arange(5)), [0] + [(8.0 + 1e-6) ** 0.5] * 4)


def test_uniform_buffer_ignores_priority_write_back():
    buf = ReplayBuffer(capacity=16, frame_shape=(1,), frame_dtype="float32", vec_dim=0, stack=1)
    buf.add_chunk(five_records())
    b = buf.sample(4)
    assert b.weights is None and b.discount.tolist() == [np.float32(0.99)] * 4
    buf.update_priorities(b.indices, np.ones(4))
    assert buf.tree is None and buf.priority_updates == 0


def test_range_update_equals_indexed_update():
    a, b = SumTree(100), SumTree(100)
    rng = np.random.default_rng(1)
    for start, n in [(0, 100), (5, 8), (95, 5), (0, 1), (63, 2)]:
        v = rng.random(n)
        a.update(np.arange(start, start + n), v)
        b.update_range(start, v)
        assert np.array_equal(a.nodes, b.nodes)


def test_chunk_wrapping_the_ring_sets_both_ends():
    buf = per_buffer()  # capacity 16
    for seq in range(4):  # 20 records: the last chunk wraps from slot 15 to slot 3
        buf.add_chunk(chunk("a", seq, *[np.asarray(getattr(five_records(), k)) for k in (
            "frames", "vecs", "first", "actions", "rewards", "terminated", "truncated")]))  # fmt: skip
    prio = buf.tree.get(np.arange(16))
    assert np.array_equal(prio > 0, buf.is_transition) and buf.tree.total == prio.sum()
