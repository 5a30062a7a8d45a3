"""Demonstrations, learner side (DQfD, Hester et al. 2018): the wire's optional `demo`
field, a partition that online data never evicts, `demo_fraction` of every batch with an
`is_demo` mask, the large-margin loss J_E on hand-computed numbers (demonstration samples
only), and the partition kept by a checkpoint."""

import numpy as np
import pytest
import torch

from common import wire
from common.net_config import generic_net_config
from learner.checkpoint import load_checkpoint, take_snapshot, write_checkpoint
from learner.dqn import DQNAgent, DQNConfig, large_margin_loss, td_loss
from learner.replay import Batch, ReplayBuffer
from tests.replay_support import chunk

torch.set_num_threads(1)


def episode(actor, seq, start_uid, n, demo=False, action=0):
    """n records (a `first`, then n − 1 transitions), frame = uid."""
    first = np.arange(n) == 0
    z = np.zeros(n, bool)
    frames = np.arange(start_uid, start_uid + n, dtype=np.float32).reshape(n, 1)
    return chunk(actor, seq, frames, np.zeros((n, 0), np.float32), first,
                 np.full(n, action), np.ones(n, np.float32), z, z, demo=demo)  # fmt: skip


def buffer(demo_capacity=8, **kw):
    return ReplayBuffer(
        capacity=10,
        frame_shape=(1,),
        frame_dtype="float32",
        vec_dim=0,
        stack=1,
        demo_capacity=demo_capacity,
        **kw,
    )


def test_wire_demo_field_is_optional():
    c = episode("t", 0, 0, 3, demo=True)
    assert wire.decode(wire.encode(c), wire.ExpChunk).demo is True
    plain = episode("a", 0, 0, 3)
    assert "demo" not in plain.to_wire()  # absent when False: old learners see no change
    assert wire.decode(wire.encode(plain), wire.ExpChunk).demo is False


def test_demonstrations_are_never_evicted_by_online_data():
    buf = buffer(demo_fraction=0.25)
    buf.add_chunk(episode("teacher", 0, 1000, 5, demo=True))
    for seq in range(6):  # 60 online records through a 10-slot ring
        buf.add_chunk(episode("a", seq, seq * 10, 10))
    assert buf.demos.transitions_added == 4 and buf.transitions_added == 54
    b = buf.sample(8)
    assert b.is_demo.tolist() == [False] * 6 + [True] * 2  # round(0.25 · 8) = 2
    uids = b.next_obs[:, 0, 0]
    assert (uids[b.is_demo] >= 1001).all() and (uids[~b.is_demo] >= 50).all()
    assert (b.indices[b.is_demo] >= buf.capacity).all()  # keys of the demo partition
    assert (b.indices[~b.is_demo] < buf.capacity).all()


def test_only_demonstrations_fill_the_batch_before_online_data_arrives():
    buf = buffer()
    buf.add_chunk(episode("teacher", 0, 0, 5, demo=True))
    assert buf.sample(4).is_demo.all()  # DQfD's pre-training phase


def test_without_a_partition_demo_chunks_are_ordinary_experience():
    buf = buffer(demo_capacity=0)
    buf.add_chunk(episode("teacher", 0, 0, 5, demo=True))
    assert buf.demos is None and buf.transitions_added == 4
    assert not buf.sample(4).is_demo.any()


def test_a_stream_switching_partition_restarts_at_its_next_first():
    buf = buffer()
    buf.add_chunk(episode("x", 0, 0, 4, demo=True))
    mid = episode("x", 1, 4, 4)  # online now, and not starting with a `first`
    mid = chunk("x", 1, mid.frames, mid.vecs, np.zeros(4, bool), mid.actions, mid.rewards,
                mid.terminated, mid.truncated)  # fmt: skip
    res = buf.add_chunk(mid)
    assert (res.stored, res.skipped) == (0, 4)  # no stack spans the two partitions


def test_large_margin_loss_hand_computed():
    q = torch.tensor([[1.0, 2.0, 0.5], [1.0, 2.0, 0.5], [9.0, 0.0, 0.0]])
    a_e = torch.tensor([0, 1, 1])
    is_demo = torch.tensor([True, True, False])
    # row 0: max(1 + 0, 2 + 0.8, 0.5 + 0.8) − 1 = 1.8; row 1: max(1.8, 2, 1.3) − 2 = 0;
    # row 2 is online data: not counted. Mean over the 2 demonstration samples: 0.9
    assert large_margin_loss(q, a_e, is_demo, 0.8).item() == pytest.approx(0.9)
    assert large_margin_loss(q, a_e, torch.zeros(3, dtype=torch.bool)).item() == 0.0


def terminal_pair(expert: int):
    """Two one-step terminal transitions (r = 1, so y = 1): row 0 a demonstration labelled
    `expert`, row 1 online data."""
    obs = np.array([[[1.0, 0.0]], [[0.0, 1.0]]], np.float32)
    z = np.zeros(2, bool)
    return Batch(obs, np.zeros((2, 0), np.float32), np.array([0, 1]), np.ones(2, np.float32),
                 obs.copy(), np.zeros((2, 0), np.float32), z | True, z,
                 is_demo=np.array([True, False]), expert=np.array([expert, -1]))  # fmt: skip


def expected_td(agent: DQNAgent, batch: Batch) -> tuple[torch.Tensor, torch.Tensor]:
    """(Q(s, ·) [2, A], the batch's Huber TD loss against y = 1) before the update."""
    with torch.no_grad():
        q = agent.online(torch.from_numpy(batch.obs))
        q_taken = q.gather(1, torch.tensor([[0], [1]])).squeeze(1)
        return q, td_loss(q_taken, torch.ones(2), "huber")


def test_agent_adds_weighted_margin_loss_on_demo_samples_only():
    net = generic_net_config((2,), "float32", n_actions=2, stack=1, hidden=8)
    agent = DQNAgent(DQNConfig(demo_capacity=10, demo_weight=0.5, gamma=0.5), net)
    batch = terminal_pair(expert=0)
    q, td = expected_td(agent, batch)
    j_e = (q[0] + torch.tensor([0.0, 0.8])).max() - q[0, 0]  # row 0 only
    assert agent.update(batch).loss == pytest.approx((td + 0.5 * j_e).item(), rel=1e-5)


def test_agent_with_demo_loss_ce_adds_the_cross_entropy_beside_the_td_loss():
    """--demo-loss ce: J_E is −log softmax(Q(s, ·))[a_E] on the labelled row alone."""
    net = generic_net_config((2,), "float32", n_actions=2, stack=1, hidden=8)
    agent = DQNAgent(DQNConfig(demo_capacity=10, demo_weight=2.0, demo_loss="ce", gamma=0.5), net)
    batch = terminal_pair(expert=1)
    q, td = expected_td(agent, batch)
    nll = torch.logsumexp(q[0], 0) - q[0, 1]  # row 0's label is action 1
    assert agent.update(batch).loss == pytest.approx((td + 2.0 * nll).item(), rel=1e-5)
    with pytest.raises(ValueError, match="unknown demo_loss 'hinge'"):
        DQNConfig(demo_loss="hinge")


def test_checkpoint_keeps_the_demo_partition_and_priorities(tmp_path):
    buf = buffer(prioritized=True)
    buf.add_chunk(episode("teacher", 0, 1000, 5, demo=True))
    buf.add_chunk(episode("a", 0, 0, 6))
    b = buf.sample(8)
    buf.update_priorities(b.indices, np.arange(8.0))
    net = generic_net_config((1,), "float32", n_actions=5, stack=1, hidden=8)
    agent = DQNAgent(DQNConfig(demo_capacity=8, prioritized=True), net)
    path = write_checkpoint(tmp_path, take_snapshot(agent, {"updates": 0}, buf), buf)
    assert (path / "replay" / "demo.frames.npy").is_file()
    restored = load_checkpoint(path).replay
    assert restored.demos.transitions_added == 4 and restored.demos.capacity == 8
    assert np.array_equal(restored.demos.frames, buf.demos.frames)
    assert np.array_equal(restored.demos.tree.nodes, buf.demos.tree.nodes)
    assert np.array_equal(restored.tree.nodes, buf.tree.nodes)
    assert restored.streams["teacher"].demo and not restored.streams["a"].demo
    assert restored.sample(8).is_demo.sum() == 2
