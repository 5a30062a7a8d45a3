"""The actor on a small env (CartPole), publishing to a real Zenoh subscriber on loopback."""

from __future__ import annotations

import threading

import numpy as np
import pytest
from waiting import wait_until

from actors.actor import Actor, ActorConfig
from actors.experience import ChunkBuilder, CreditSender
from actors.exploration import Exploration, apex_epsilon
from actors.frame_stack import FrameStack
from common import keys, wire

RUN = "t-actor"


class FakeLearner:
    """A real Zenoh subscriber that decodes chunks and (optionally) acks them."""

    def __init__(self, session, acking: bool = True) -> None:
        self.session, self.acking = session, acking
        self.chunks: list[wire.ExpChunk] = []
        self.episodes: list[wire.Episode] = []
        self.lock = threading.Lock()
        self.sub = session.declare_subscriber(keys.exp_all(RUN), self._on_exp)
        self.ep_sub = session.declare_subscriber(keys.episodes_all(RUN), self._on_episode)

    def _on_exp(self, sample) -> None:
        c = wire.decode(sample.payload.to_bytes(), wire.ExpChunk)
        with self.lock:
            self.chunks.append(c)
        if self.acking:
            self.ack(c.actor, c.seq)

    def ack(self, actor: str, seq: int) -> None:
        self.session.put(keys.ack(RUN, actor), wire.encode(wire.Ack(actor, seq)))

    def _on_episode(self, sample) -> None:
        self.episodes.append(wire.decode(sample.payload.to_bytes(), wire.Episode))

    def close(self) -> None:
        self.sub.undeclare()
        self.ep_sub.undeclare()


def small_chunk(builder: ChunkBuilder, n: int = 2) -> wire.ExpChunk:
    for i in range(n):
        builder.add(np.full(4, i, np.float32), np.zeros(0, np.float32), i == 0, 0, 1, 0.5)
    return builder.take()


def test_chunk_builder_records_and_seq():
    b = ChunkBuilder("a", chunk_steps=3)
    b.add(np.zeros(4, np.float32), np.zeros(0, np.float32), True, 5)
    b.add(np.ones(4, np.float32), np.zeros(0, np.float32), False, 6, 2, 1.5, True, False)
    assert not b.full
    c = b.take()
    assert (c.seq, c.policy_version, len(c)) == (0, 5, 2)
    assert c.first.tolist() == [True, False] and c.actions.tolist() == [0, 2]
    assert c.rewards.tolist() == [0.0, 1.5] and c.terminated.tolist() == [False, True]
    assert c.vecs.shape == (2, 0) and b.take() is None
    assert small_chunk(b).seq == 1
    # one incarnation per builder (per actor start); a restarted actor draws another
    assert small_chunk(b).incarnation == c.incarnation != ChunkBuilder("a", 3).incarnation


def test_credit_window_bounds_in_flight_and_acks_release(pair):
    learner, actor = pair
    fake = FakeLearner(learner, acking=False)
    sender = CreditSender(actor, RUN, "w", window=3, backlog=5)
    b = ChunkBuilder("w", 2)
    try:
        assert wait_until(lambda: sender._pub.matching_status.matching)
        for _ in range(7):
            sender.submit(small_chunk(b))
            sender.pump()
        assert wait_until(lambda: len(fake.chunks) == 3)
        snap = sender.snapshot()
        # 7 submitted: 3 in flight (the window), seqs 3..6 wait in the backlog (4 ≤ 5).
        assert (
            snap["delivery/in_flight"],
            snap["delivery/backlog"],
            snap["delivery/chunks_dropped"],
        ) == (3, 4, 0)
        for _ in range(3):
            sender.submit(small_chunk(b))
        assert sender.snapshot()["delivery/chunks_dropped"] == 2  # seqs 3 and 4 made room, counted
        fake.ack("w", 1)  # cumulative: releases seqs 0 and 1
        assert wait_until(
            lambda: (sender.pump(), sender.snapshot()["delivery/chunks_acked"])[1] == 2
        )
        assert sender.snapshot()["delivery/in_flight"] == 3  # two new credits used at once
        fake.acking = True
        fake.ack("w", 2)
        assert sender.drain(5.0)
        s = sender.snapshot()
        assert (
            s["delivery/chunks_acked"] + s["delivery/chunks_dropped"]
            == s["delivery/chunks_submitted"]
            == 10
        )
        seqs = [c.seq for c in fake.chunks]
        assert seqs == sorted(seqs) and seqs[3:5] == [5, 6]  # 3, 4 dropped
    finally:
        sender.close()
        fake.close()


def test_resend_after_ack_timeout_and_no_send_without_learner(pair):
    learner, actor = pair
    sender = CreditSender(actor, RUN, "r", window=2, backlog=10, ack_timeout_s=0.2)
    b = ChunkBuilder("r", 2)
    try:
        sender.submit(small_chunk(b))
        sender.pump()
        assert sender.snapshot()["delivery/chunks_sent"] == 0  # nobody subscribes: kept
        fake = FakeLearner(learner, acking=False)
        assert wait_until(lambda: (sender.pump(), len(fake.chunks))[1] == 1)
        assert wait_until(lambda: (sender.pump(), len(fake.chunks))[1] == 2, 3)  # resent
        assert sender.snapshot()["delivery/chunks_resent"] >= 1
        fake.ack("r", 0)
        assert wait_until(lambda: (sender.pump(), sender.pending)[1] == 0, 3)
        fake.close()
    finally:
        sender.close()


def test_frame_stack_oldest_to_newest():
    s = FrameStack(4)
    assert s.reset(np.array([1])).ravel().tolist() == [1, 1, 1, 1]
    s.push(np.array([2]))
    assert s.push(np.array([3])).ravel().tolist() == [1, 1, 2, 3]


def test_epsilon_schedules():
    lin = Exploration("linear")
    assert lin.epsilon(0) == 1.0 and lin.epsilon(5_000) == pytest.approx(0.55)
    assert lin.epsilon(10_000) == pytest.approx(0.1) and lin.epsilon(50_000) == pytest.approx(0.1)
    assert apex_epsilon(0, 8) == pytest.approx(0.4)
    assert apex_epsilon(7, 8) == pytest.approx(0.4**8)
    with pytest.raises(ValueError, match="bad epsilon mode 'greedy'"):
        Exploration("greedy")


def cartpole_weights(version: int, step: int) -> wire.Weights:
    import torch

    from common.net_config import generic_net_config
    from common.qnet import build_qnet
    from common.weights import net_to_bytes

    torch.manual_seed(version)
    cfg = generic_net_config((4,), "float32", n_actions=2, stack=1, hidden=16)
    return wire.Weights(version, "dqn", cfg.to_json(), step, net_to_bytes(build_qnet(cfg)))


def test_actor_publishes_contiguous_chunks_and_adopts_weights(pair):
    learner, actor_session = pair
    fake = FakeLearner(learner)
    latest = cartpole_weights(3, 20_000)
    queryable = learner.declare_queryable(
        keys.weights(RUN), lambda q: q.reply(keys.weights(RUN), wire.encode(latest))
    )
    # The queryable's declaration must reach the actor's side before its start-up query
    # (a query that finds no queryable returns at once, by design).
    assert wait_until(
        lambda: any(r.ok is not None for r in actor_session.get(keys.weights(RUN), timeout=1.0))
    )
    cfg = ActorConfig(
        run=RUN, name="cp", env_id="CartPole-v1", chunk_steps=16, seed=1, max_env_steps=600
    )
    actor = Actor(cfg, actor_session)
    result = {}
    t = threading.Thread(target=lambda: result.update(actor.run()))
    t.start()
    try:
        # At start it queried the latest weights: it acts with version 3 at once.
        assert wait_until(lambda: actor.weights is not None and actor.weights.version == 3)
        learner.put(keys.weights(RUN), wire.encode(cartpole_weights(4, 20_500)))
        assert wait_until(lambda: actor.weights.version == 4)
        learner.put(keys.weights(RUN), b"garbage")
        assert wait_until(lambda: actor.weights.rejected.get("not_msgpack") == 1)
        t.join(30)
        assert not t.is_alive()
    finally:
        queryable.undeclare()
    assert (
        result["charts/env_steps"] == 600
        and result["delivery/chunks_acked"] == result["delivery/chunks_submitted"]
    )
    assert result["charts/epsilon"] == pytest.approx(0.1)  # linear schedule at step 20,500
    seqs = [c.seq for c in fake.chunks]
    assert seqs == list(range(len(seqs)))  # every chunk, in order, none lost
    records = sum(len(c) for c in fake.chunks)
    firsts = sum(int(c.first.sum()) for c in fake.chunks)
    assert records == 600 + firsts  # one record per step plus one per reset
    assert firsts - result["charts/episodes"] in (0, 1)  # a reset per episode (+ the one cut short)
    assert fake.chunks[0].policy_version == 3  # the start-up query: version 3 from step one
    assert fake.chunks[-1].policy_version == 4
    assert wait_until(lambda: len(fake.episodes) == result["charts/episodes"])
    assert [e.episode for e in fake.episodes] == list(range(result["charts/episodes"]))
    fake.close()


def test_frame_stack_over_gt_depth_equals_the_envs_own_stack():
    """What the actor stacks from single frames is exactly the env's observation."""
    from actors.actor import make_env
    from actors.depth_source import GroundTruthDepth

    env = make_env("oda/UavNav-v0", "train", "depth")
    source, stack = GroundTruthDepth(), FrameStack(4)
    try:
        obs, info = env.reset(seed=3)
        frame, goal = source.frame(obs, info)
        assert np.array_equal(stack.reset(frame), obs["depth"])
        np.testing.assert_array_equal(goal, obs["goal"])
        for action in [0, 4, 2, 1, 3, 2]:
            obs, _, terminated, truncated, info = env.step(action)
            frame, _ = source.frame(obs, info)
            assert np.array_equal(stack.push(frame), obs["depth"])
            if terminated or truncated:
                break
    finally:
        env.close()


@pytest.mark.parametrize(
    "args, message",
    [
        (["--env", "Nope-v9"], "'Nope-v9'"),
        (["--scene", "nowhere"], "'nowhere' is not one of"),
        (["--depth", "lidar"], "'lidar' is not one of"),
        (["--epsilon-mode", "greedy"], "'greedy' is not one of linear, apex"),
        (["--connect", "localhost:7447"], "bad Zenoh endpoint 'localhost:7447'"),
        (["--count", "2", "--name", "x"], "--name names one actor"),
        (["--envs", "2", "--teacher", "guide"], "--envs > 1 is for students"),
    ],
)
def test_oda_actor_bad_options_are_named_errors(args, message):
    from typer.testing import CliRunner

    from common.app.cli import app

    result = CliRunner().invoke(app, ["actor", *args])
    assert result.exit_code == 2 and message in " ".join(result.output.split()), result.output
