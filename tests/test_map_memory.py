"""The map memory (memory for traps, issue 17 part 6): its sectors on hand-computed
numbers, a wall remembered after it left the view, and the vector it adds travelling
actor → real learner over Zenoh and into evaluation flights."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from waiting import wait_for

from actors.avoid.guide import GuidedPolicy
from actors.avoid.shield import ShieldedPolicy
from actors.eval.flights import EvalConfig, fly, make_eval_env
from actors.map_memory import MapMemory, sector_ranges, with_memory
from actors.policies import QNetPolicy, net_vec
from actors.weights_client import WeightsClient
from common.depth_codec import quantize
from common.net_config import NetConfig, uav_net_config, with_map_memory
from common.qnet import build_qnet
from common.task import ENV_ID, FRAME_SHAPE, GOAL_DIM, N_ACTIONS, STACK
from learner.dqn import DQNAgent, DQNConfig

torch.set_num_threads(1)


def test_each_sector_holds_its_nearest_cell_over_the_reach():
    cells = np.array([[2.0, 0.0], [0.0, 1.0], [-3.0, 0.0], [10.0, 0.0], [3.0, 0.1]])
    # heading +x: ahead (bearing 0) is sector (0 + π) / (2π/16) = 8, left (π/2) 12,
    # astern (π) wraps to 0; (10, 0) is beyond the 5 m reach; (3, 0.1) shares sector 8
    m = sector_ranges(cells, (0.0, 0.0, 0.0), sectors=16, reach_m=5.0)
    expected = np.ones(16, np.float32)
    expected[8], expected[12], expected[0] = 2 / 5, 1 / 5, 3 / 5
    np.testing.assert_allclose(m, expected, rtol=1e-6)
    # heading +y (yaw π/2): the cell at (2, 0) lies to the right, bearing −π/2 → sector 4
    m = sector_ranges(cells[:1], (0.0, 0.0, math.pi / 2), sectors=16, reach_m=5.0)
    assert np.argmin(m) == 4 and m[4] == pytest.approx(0.4)
    assert sector_ranges(np.zeros((0, 2)), (0, 0, 0), 8, 5.0).tolist() == [1.0] * 8


def test_a_wall_seen_ahead_is_remembered_abeam_after_turning_away():
    wall = quantize(np.full((120, 160), 2.0))  # a surface 2 m ahead in every column
    nothing = quantize(np.full((120, 160), 40.0))  # nothing within range
    memory = MapMemory(sectors=16, reach_m=5.0)
    memory.reset()
    # hovering at the start, goal 10 m ahead; then a quarter turn left in one step (ω·Δt)
    ahead = memory.observe(wall, np.array([0.0, 0.0, 10.0, 0.0], np.float32))
    assert ahead[7:9].min() == pytest.approx(2.0 / 5.0, abs=0.06)  # dead ahead, ≈ 2 m
    assert ahead[:4].min() == 1.0  # nothing behind
    turned = memory.observe(nothing, np.array([0.0, math.pi / 2, 10.0, -math.pi / 2], np.float32))
    assert memory.odometry.pose[2] == pytest.approx(math.pi / 2)
    assert np.argmin(turned) in (3, 4) and turned.min() == pytest.approx(0.4, abs=0.06)  # right
    memory.reset()  # a new flight forgets
    assert memory.observe(nothing, np.array([0.0, 0.0, 10.0, 0.0], np.float32)).min() == 1.0


def test_the_net_vector_is_the_goal_then_the_memory():
    goal = np.array([1.0, 0.0, 5.0, 0.2], np.float32)
    assert with_memory(goal, None, np.zeros((120, 160), np.uint8)) is not None
    assert with_memory(goal, None, np.zeros((120, 160), np.uint8)).tolist() == goal.tolist()
    vec = net_vec({"goal": goal, "memory": np.full(16, 0.5, np.float32)})
    assert vec.shape == (GOAL_DIM + 16,) and vec[:4].tolist() == goal.tolist()
    cfg = with_map_memory(uav_net_config(), 16)
    assert (cfg.vec_dim, cfg.memory) == (GOAL_DIM + 16, 16)
    assert NetConfig.from_json(cfg.to_json()) == cfg
    assert "memory" not in uav_net_config().to_json()  # the thesis net's JSON is unchanged
    with pytest.raises(ValueError, match="memory"):
        NetConfig.from_json({**uav_net_config().to_json(), "memory": 9})  # wider than the vector
    agent = DQNAgent(DQNConfig(memory=16), uav_net_config())
    assert agent.net_config.vec_dim == GOAL_DIM + 16
    resumed = DQNAgent(DQNConfig(memory=16), agent.net_config)  # a saved config has it
    assert resumed.net_config == agent.net_config


class _Recording:
    """A policy that wants a 16-sector memory and records what each decision got."""

    name, memory_sectors = "rec", 16

    def __init__(self) -> None:
        self.seen: list[np.ndarray] = []

    def reset(self, seed: int) -> None:
        self.seen.clear()

    def act(self, obs) -> int:
        self.seen.append(np.asarray(obs["memory"]).copy())
        return 2  # straight on

    def q_values(self, batch):
        return None


def test_evaluation_flights_build_the_memory_each_layer_asks_for():
    net = build_qnet(with_map_memory(uav_net_config(), 16))
    policy = QNetPolicy(net, "mem")
    assert policy.memory_sectors == 16
    assert ShieldedPolicy(GuidedPolicy(policy)).memory_sectors == 16
    assert QNetPolicy(build_qnet(uav_net_config()), "bare").memory_sectors == 0
    env = make_eval_env("horizontal", EvalConfig(scenes=("horizontal",), flights=1, max_steps=12))
    try:
        rec = _Recording()
        result = fly(env, rec, seed=7)
        assert len(rec.seen) == result.steps and all(m.shape == (16,) for m in rec.seen)
        assert min(m.min() for m in rec.seen) < 1.0  # the barrier ahead enters the memory
        result = fly(env, policy, seed=7)  # a memory net flies on the 20-wide vector
        assert result.steps >= 1
    finally:
        env.close()


def test_an_actor_with_memory_feeds_a_real_learner_twenty_wide_vectors(tmp_path):
    from actors.actor import ActorConfig
    from common import zenoh_setup as zs
    from tests.test_learner import client, fly_into, running_learner

    port = zs.free_port()
    dqn = DQNConfig(batch_size=8, min_fill=30, replay_ratio=2.0, weights_every=2, memory=16)
    cfg = ActorConfig(
        run="t", name="m", env_id=ENV_ID, scene="horizontal", chunk_steps=8, seed=3,
        max_env_steps=72, drain_s=10.0, memory=16,
    )  # fmt: skip
    with running_learner(tmp_path, port, env_id=ENV_ID, dqn=dqn) as learner, client(port) as s:
        fly_into(learner, s, cfg)
        wait_for(lambda: learner.replay.size >= 60, 30, "transitions inserted")
        assert learner.replay.vecs.shape[1] == GOAL_DIM + 16
        memory = learner.replay.vecs[: learner.replay.size, GOAL_DIM:]
        assert memory.min() < 1.0 and memory.max() == 1.0  # walls remembered, open sectors
        # the learner's 20-wide net is what a memory actor adopts (a fresh client: the actor
        # above may finish its 72 steps before the learner's first broadcast)
        wait_for(lambda: learner.version > 0, 60, "a broadcast")
        fresh = WeightsClient(s, "t", FRAME_SHAPE, GOAL_DIM + 16, N_ACTIONS, stack=STACK)
        try:
            wait_for(lambda: fresh.poll() or fresh.version > 0, 30, "weights adopted")
            assert fresh.net.net_config.memory == 16 and not fresh.rejected
        finally:
            fresh.close()
