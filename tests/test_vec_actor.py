"""Vectorised actors (`--envs N`): N envs in one process, one stream each, one batched
Q-network forward and one round of depth queries per step; real Zenoh on loopback."""

from __future__ import annotations

import threading

import numpy as np
import torch
from waiting import wait_for

from actors.actor import Actor, ActorConfig
from actors.weights_client import WeightsClient
from common import keys, wire
from common.net_config import generic_net_config, uav_net_config
from common.qnet import build_qnet
from common.weights import net_to_bytes
from depthsvc.batcher import BatcherConfig
from depthsvc.service import DepthService, ServiceConfig
from tests.depthsvc_support import loopback_sessions, tiny_predictor
from tests.test_learner import client, learner_metrics, running_learner

torch.set_num_threads(1)
RUN = "t"  # tests/test_learner.py's run


def hand_net_weights() -> wire.Weights:
    """frames [B, 1, 2] = (x0, x1), vec [B, 1] = v, all ≥ 0: every layer an identity or a
    selection, so Q = (x0 + v, x1) and the greedy action is 1 exactly when x1 > x0 + v."""
    cfg = generic_net_config((2,), "float32", n_actions=2, stack=1, vec_dim=1, hidden=2)
    net = build_qnet(cfg)
    eye = torch.eye(2)
    with torch.no_grad():
        for layer in (net.trunk.body[1], net.trunk.body[3], net.q_head[2]):
            layer.weight.copy_(eye)
            layer.bias.zero_()
        net.q_head[0].weight.copy_(torch.tensor([[1.0, 0.0, 1.0], [0.0, 1.0, 0.0]]))
        net.q_head[0].bias.zero_()
    return wire.Weights(1, "dqn", cfg.to_json(), 0, net_to_bytes(net))


def test_the_batched_greedy_action_is_each_envs_own(pair):
    _, session = pair
    weights = WeightsClient(session, "t-vec", (2,), 1, 2, query_timeout_s=0.5)
    try:
        assert weights._adopt(wire.encode(hand_net_weights()), only_newer=False)
        frames = np.array([[[1, 3]], [[4, 2]], [[1, 3]], [[0, 1]]], np.float32)  # [4, 1, 2]
        vecs = np.array([[0], [0], [5], [0.5]], np.float32)  # [4, 1]
        batched = weights.greedy_actions(frames, vecs)  # Q: (1,3) (4,2) (6,3) (0.5,1)
        assert batched.tolist() == [1, 0, 0, 1]
        assert [weights.greedy_action(f, v) for f, v in zip(frames, vecs, strict=True)] == [
            1, 0, 0, 1,
        ]  # fmt: skip
    finally:
        weights.close()


def test_three_envs_are_three_streams_the_real_learner_inserts_without_loss(tmp_path):
    from common import zenoh_setup as zs

    port = zs.free_port()
    cfg = ActorConfig(
        run=RUN, name="v", env_id="CartPole-v1", envs=3, chunk_steps=16, seed=1,
        max_env_steps=600, drain_s=10.0,
    )  # fmt: skip
    with running_learner(tmp_path, port), client(port) as s:
        wait_for(lambda: learner_metrics(s).get("charts/updates") is not None, 30, "learner")
        episodes: list[wire.Episode] = []
        sub = s.declare_subscriber(
            keys.episodes_all(RUN),
            lambda smp: episodes.append(wire.decode(smp.payload.to_bytes(), wire.Episode)),
        )
        actor = Actor(cfg, s)
        names = [slot.name for slot in actor.slots]
        assert names == ["v.0", "v.1", "v.2"]
        wait_for(lambda: all(x.sender._pub.matching_status.matching for x in actor.slots), 10)
        result = {}
        t = threading.Thread(target=lambda: result.update(actor.run()))
        t.start()
        t.join(120)
        assert not t.is_alive()
        # every env step is a transition the learner rebuilt from its own stream's chunks
        m = wait_for(lambda: (m := learner_metrics(s)).get("replay/inserts") == 600 and m, 30)
        sub.undeclare()
    assert result["charts/env_steps"] == 600
    assert result["delivery/chunks_acked"] == result["delivery/chunks_submitted"] >= 3 * 12
    assert m["replay/actors_seen"] == 3 and m["replay/lost_chunks"] == 0
    assert all(m.get(f"replay/lost_chunks/{n}", 0) == 0 for n in names)
    # a resend that the loaded machine's timer fired early arrives as a duplicate: not twice
    assert (
        m["delivery/chunks_received"] - m["delivery/duplicates"]
        == result["delivery/chunks_submitted"]
    )
    by_env = {n: [e.episode for e in episodes if e.actor == n] for n in names}
    assert sum(map(len, by_env.values())) == result["charts/episodes"]
    assert all(eps == list(range(len(eps))) and eps for eps in by_env.values())  # per env


def test_four_envs_on_the_depth_service_make_its_batches_follow(tmp_path):
    """`--depth svc --envs 4`: each step's 4 RGB frames reach the service together."""
    steps = 4 * 10
    weights = wire.encode(
        wire.Weights(
            version=3, algo="dqn", net=uav_net_config().to_json(), step=10**6,
            data=net_to_bytes(build_qnet(uav_net_config())),
        )
    )  # fmt: skip
    svc_cfg = ServiceConfig(
        run="t-vec-svc", replica="r0", batching=BatcherConfig(max_delay_s=0.001)
    )
    cfg = ActorConfig(
        run="t-vec-svc", name="v", depth="svc", envs=4, max_env_steps=steps, seed=0, drain_s=0.1
    )
    with (
        loopback_sessions(2) as (_, (svc_session, actor_session)),
        DepthService(svc_session, tiny_predictor(), svc_cfg) as service,
    ):
        learner = svc_session.declare_queryable(
            keys.weights(cfg.run), lambda q: q.reply(keys.weights(cfg.run), weights)
        )
        wait_for(lambda: list(actor_session.get(keys.weights(cfg.run), timeout=0.5)), 5)
        actor = Actor(cfg, actor_session)
        assert actor.source.client.wait_for_replica(5)
        snap = actor.run()
        svc = service.metrics()
        learner.undeclare()
    assert snap["charts/env_steps"] == steps and snap["policy_version"] == 3
    assert snap["depth/requests"] == svc["depthsvc/replies"] >= steps + 4
    assert svc["depthsvc/batch_size_mean"] >= 2.0, svc
