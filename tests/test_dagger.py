"""DAgger (Ross et al. 2011): a student's visited states labelled by the privileged planner.

The wire's optional `expert` labels, their checks at the learner's door, the replay
keeping them beside the actions (1-step and n-step, a demonstration labelling itself,
old checkpoints), DQfD's margin loss on a label that differs from the action taken (hand-
computed), and a real student actor whose chunks carry the planner's labels over Zenoh
on loopback (real PyBullet), refusing validation seeds."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from test_teacher import RUN, run_actor

from actors.actor import Actor, ActorConfig, ActorSetupError
from actors.experience import ChunkBuilder
from common import wire
from common.net_config import generic_net_config
from learner.checkpoint import load_checkpoint, take_snapshot, write_checkpoint
from learner.dqn import DQNAgent, DQNConfig, td_loss
from learner.ingest import decode_chunk
from learner.replay import Batch, ReplayBuffer
from tests.replay_support import chunk

torch.set_num_threads(1)


def labelled(actor, seq, start_uid, n, labels, demo=False, first0=True):
    """n records of frame = uid, actions all 0, the given `expert` labels."""
    first = (np.arange(n) == 0) & first0
    z = np.zeros(n, bool)
    frames = np.arange(start_uid, start_uid + n, dtype=np.float32).reshape(n, 1)
    c = chunk(actor, seq, frames, np.zeros((n, 0), np.float32), first, np.zeros(n),
              np.ones(n, np.float32), z, z, demo=demo)  # fmt: skip
    return wire.ExpChunk(**{**c.__dict__, "expert": None if labels is None else np.asarray(labels, np.int64)})  # fmt: skip


def buffer(**kw):
    return ReplayBuffer(capacity=16, frame_shape=(1,), frame_dtype="float32", vec_dim=0, stack=1, **kw)  # fmt: skip


def by_uid(batch):
    """{uid of s': expert label} of a sampled batch (s' frame = uid)."""
    return {int(u): int(e) for u, e in zip(batch.next_obs[:, 0, 0], batch.expert, strict=True)}


# ---------------------------------------------------------------- wire and the learner's door


def test_the_expert_labels_are_optional_on_the_wire():
    c = labelled("a", 0, 0, 4, [-1, 2, -1, 0])
    back = wire.decode(wire.encode(c), wire.ExpChunk)
    assert back.expert.tolist() == [-1, 2, -1, 0]
    plain = labelled("a", 0, 0, 4, None)
    assert "expert" not in plain.to_wire()  # absent: old learners and senders unchanged
    assert wire.decode(wire.encode(plain), wire.ExpChunk).expert is None


def test_a_label_outside_the_action_space_is_rejected_at_the_door():
    for bad in ([-1, 3, 0, 0], [-2, 0, 0, 0]):
        payload = wire.encode(labelled("a", 0, 0, 4, bad))
        with pytest.raises(wire.WireError) as err:
            decode_chunk(payload, (1,), "float32", 0, n_actions=3)
        assert err.value.reason == "bad_value"
    payload = wire.encode(labelled("a", 0, 0, 4, [-1, 2, -1, 0]))
    assert decode_chunk(payload, (1,), "float32", 0, n_actions=3).expert.tolist() == [-1, 2, -1, 0]
    wrong_length = labelled("a", 0, 0, 4, [-1, 2, -1, 0]).to_wire()
    wrong_length["expert"] = wire.pack_array(np.array([1, 2], np.int64))
    with pytest.raises(wire.WireError):
        wire.ExpChunk.from_wire(wrong_length)


def test_a_dagger_builder_sends_its_labels_and_a_plain_one_none():
    b = ChunkBuilder("a", 3, labels=True)
    b.add(np.zeros(1), np.zeros(0), True, 0)
    b.add(np.zeros(1), np.zeros(0), False, 0, action=1, expert=2)
    b.add(np.zeros(1), np.zeros(0), False, 0, action=1)
    assert b.take().expert.tolist() == [-1, 2, -1]
    plain = ChunkBuilder("a", 2)
    plain.add(np.zeros(1), np.zeros(0), True, 0)
    assert plain.take().expert is None


# ---------------------------------------------------------------- replay


def test_replay_keeps_each_label_beside_its_transition():
    buf = buffer()
    buf.add_chunk(labelled("a", 0, 100, 6, [-1, 2, -1, 1, -1, 0]))  # uid 100 is the `first`
    got = by_uid(buf.sample(64))
    assert got == {101: 2, 102: -1, 103: 1, 104: -1, 105: 0}
    assert int(buf.expert[0]) == -1  # a `first` record has no transition to label


def test_n_step_batches_carry_the_label_of_their_first_step():
    buf = buffer(n_step=3, gamma=0.5)
    buf.add_chunk(labelled("a", 0, 100, 6, [-1, 2, -1, 1, -1, 0]))
    b = buf.sample(64)
    # an n-step sample starts at transition (c1 → c0): its action and label are c0's
    firsts = {int(u): int(e) for u, e in zip(b.obs[:, -1, 0], b.expert, strict=True)}
    assert firsts == {100: 2, 101: -1, 102: 1, 103: -1, 104: 0}


def test_a_demonstration_labels_itself_with_its_action():
    buf = buffer(demo_capacity=8, demo_fraction=0.5)
    c = labelled("t", 0, 500, 4, None, demo=True)
    buf.add_chunk(wire.ExpChunk(**{**c.__dict__, "actions": np.array([0, 2, 1, 2])}))
    buf.add_chunk(labelled("a", 0, 0, 5, None))  # an online stream without labels
    b = buf.sample(8)
    assert (b.expert[b.is_demo] == b.actions[b.is_demo]).all()
    assert (b.expert[~b.is_demo] == -1).all()


def test_labels_survive_a_checkpoint_and_old_checkpoints_load_with_defaults(tmp_path):
    buf = buffer(demo_capacity=8)
    c = labelled("t", 0, 500, 4, None, demo=True)
    buf.add_chunk(wire.ExpChunk(**{**c.__dict__, "actions": np.array([0, 2, 1, 2])}))
    buf.add_chunk(labelled("a", 0, 0, 5, [-1, 1, -1, 2, -1]))
    agent = DQNAgent(DQNConfig(demo_capacity=8), generic_net_config((1,), "float32", 3, stack=1, hidden=8))  # fmt: skip
    path = write_checkpoint(tmp_path, take_snapshot(agent, {"updates": 0}, buf), buf)
    restored = load_checkpoint(path).replay
    assert np.array_equal(restored.expert, buf.expert)
    assert np.array_equal(restored.demos.expert, buf.demos.expert)
    (path / "replay" / "expert.npy").unlink()  # a checkpoint written before the labels
    (path / "replay" / "demo.expert.npy").unlink()
    old = load_checkpoint(path).replay
    assert (old.expert == -1).all()
    assert old.demos.expert[:4].tolist() == [-1, 2, 1, 2]  # the demonstration's own actions


# ---------------------------------------------------------------- the margin loss


def test_the_margin_loss_pulls_towards_the_label_not_the_action_taken():
    net = generic_net_config((2,), "float32", n_actions=2, stack=1, hidden=8)
    agent = DQNAgent(DQNConfig(demo_weight=0.5, gamma=0.5), net)  # no demo partition at all
    obs = np.array([[[1.0, 0.0]], [[0.0, 1.0]]], np.float32)
    z = np.zeros(2, bool)
    # sample 0: the student flew action 0, the planner would have flown 1; sample 1: no label
    batch = Batch(obs, np.zeros((2, 0), np.float32), np.array([0, 1]), np.ones(2, np.float32),
                  obs.copy(), np.zeros((2, 0), np.float32), z | True, z,
                  expert=np.array([1, -1]))  # fmt: skip
    with torch.no_grad():
        q = agent.online(torch.from_numpy(obs))  # [2, A]
        q_taken = q.gather(1, torch.tensor([[0], [1]])).squeeze(1)
        j_e = (q[0] + torch.tensor([0.8, 0.0])).max() - q[0, 1]  # a_E = 1, row 0 only
        expect = td_loss(q_taken, torch.ones(2), "huber") + 0.5 * j_e
    assert agent.update(batch).loss == pytest.approx(expect.item(), rel=1e-5)


def test_without_labels_the_update_is_the_thesis_update():
    net = generic_net_config((2,), "float32", n_actions=2, stack=1, hidden=8)
    agent = DQNAgent(DQNConfig(gamma=0.5), net)
    obs = np.array([[[1.0, 0.0]], [[0.0, 1.0]]], np.float32)
    z = np.zeros(2, bool)
    batch = Batch(obs, np.zeros((2, 0), np.float32), np.array([0, 1]), np.ones(2, np.float32),
                  obs.copy(), np.zeros((2, 0), np.float32), z | True, z,
                  expert=np.array([-1, -1]))  # fmt: skip
    with torch.no_grad():
        q_taken = agent.online(torch.from_numpy(obs)).gather(1, torch.tensor([[0], [1]])).squeeze(1)
        expect = td_loss(q_taken, torch.ones(2), "huber")
    assert agent.update(batch).loss == pytest.approx(expect.item(), rel=1e-5)


# ---------------------------------------------------------------- a real student actor


@pytest.mark.slow
def test_a_dagger_students_chunks_carry_the_planners_labels_end_to_end(pair):
    result, got, actor = run_actor(pair, dagger_every=3, seed=7, max_env_steps=40)
    assert actor.name.startswith("a0-") and not any(c.demo for c in got.chunks)
    labels = np.concatenate([c.expert[~c.first] for c in got.chunks])  # decoded from the wire
    steps = np.concatenate([np.arange(len(c))[~c.first] for c in got.chunks])
    assert len(labels) == 40
    asked = labels >= 0
    assert asked.sum() == result["teacher/dagger_labels"] >= 40 // 3  # every 3rd step at least
    assert labels[asked].max() < actor.n_actions
    agree = result["teacher/dagger_agreement"]
    assert 0.0 <= agree <= 1.0
    flown = np.concatenate([c.actions[~c.first] for c in got.chunks])
    assert agree == pytest.approx(float((flown[asked] == labels[asked]).mean()))
    assert len(steps) == 40


def test_dagger_is_for_uavnav_students_on_training_seeds(pair):
    _, session = pair
    with pytest.raises(ActorSetupError, match="never a validation seed"):
        Actor(ActorConfig(run=RUN, dagger_every=2, seed=1_000_000_000), session)
    with pytest.raises(ActorSetupError, match="oda/UavNav-v0"):
        Actor(ActorConfig(run=RUN, env_id="CartPole-v1", dagger_every=2), session)
    with pytest.raises(ActorSetupError, match="demonstrations already"):
        Actor(ActorConfig(run=RUN, teacher="planner", dagger_every=2), session)


def test_oda_up_gives_dagger_to_the_students_only():
    from common.app.up import UpConfig, actors_command, teachers_command

    cfg = UpConfig(run="r", teachers=1, teacher="planner", dagger_every=2)
    students, teachers = actors_command(cfg, "tcp/127.0.0.1:1"), teachers_command(cfg, "tcp/127.0.0.1:1")  # fmt: skip
    assert students[students.index("--dagger-every") + 1] == "2"
    assert teachers[teachers.index("--dagger-every") + 1] == "0"
