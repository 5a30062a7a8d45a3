"""The DQN family: hand-computed TD targets per variant (eqs. 4.6, 4.8), the dueling
switch, target sync, the replay ratio, the ε schedule (eq. 4.12), and a tiny problem
learned."""

import numpy as np
import pytest
import torch

from common.net_config import generic_net_config
from learner.dqn import VARIANTS, DQNAgent, DQNConfig, td_loss, td_target, updates_due
from learner.replay import Batch

torch.set_num_threads(1)

R = torch.tensor([1.0, -100.0, 1000.0])
TERM = torch.tensor([False, True, False])
Q_T = torch.tensor([[1.0, 5.0, 2.0], [3.0, 3.0, 3.0], [0.0, -1.0, 4.0]])  # Q(s', ·; θ⁻)
Q_O = torch.tensor([[9.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 8.0, 0.0]])  # Q(s', ·; θ)


def test_max_target_hand_computed():
    y = td_target(R, TERM, Q_T, gamma=0.5, rule="max")
    # 1 + 0.5·5; terminal: r only; 1000 + 0.5·4
    assert y.tolist() == [3.5, -100.0, 1002.0]


def test_double_target_hand_computed():
    y = td_target(R, TERM, Q_T, gamma=0.5, rule="double", q_next_online=Q_O)
    # online argmax = [0, 0, 1] → θ⁻ values [1, (3), −1]
    assert y.tolist() == [1.5, -100.0, 999.5]


def test_truncation_bootstraps_termination_does_not():
    q = torch.tensor([[10.0, 20.0]])
    truncated_only = td_target(torch.tensor([1.0]), torch.tensor([False]), q, 0.99)
    terminated = td_target(torch.tensor([1.0]), torch.tensor([True]), q, 0.99)
    assert truncated_only.item() == pytest.approx(1.0 + 0.99 * 20.0)
    assert terminated.item() == 1.0


def test_variants_table():
    assert {k: (v.target_rule, v.dueling) for k, v in VARIANTS.items()} == {
        "dqn": ("max", False),
        "double": ("double", False),
        "dueling": ("max", True),
        "double-dueling": ("double", True),
    }
    with pytest.raises(ValueError, match="unknown algo"):
        DQNConfig(algo="rainbow")


def test_losses_hand_computed():
    q, y = torch.tensor([0.0, 0.0]), torch.tensor([0.5, 3.0])
    assert td_loss(q, y, "mse").item() == pytest.approx((0.25 + 9.0) / 2)
    assert td_loss(q, y, "huber").item() == pytest.approx((0.5 * 0.25 + 2.5) / 2)


def test_updates_due_follows_replay_ratio():
    cfg = DQNConfig(min_fill=100, replay_ratio=8.0, batch_size=64)
    assert updates_due(99, 0, cfg) == 0
    assert updates_due(100, 0, cfg) == 0
    assert updates_due(100 + 8, 0, cfg) == 1  # 8 inserts · 8 samples / 64 = 1 update
    assert updates_due(100 + 800, 40, cfg) == 60


def _batch(n, actions, rewards, terminated):
    obs = np.zeros((n, 1, 2), np.float32)
    obs[:, 0, 0] = 1.0
    return Batch(
        obs=obs,
        obs_vec=np.zeros((n, 0), np.float32),
        actions=np.asarray(actions, np.int64),
        rewards=np.asarray(rewards, np.float32),
        next_obs=obs.copy(),
        next_vec=np.zeros((n, 0), np.float32),
        terminated=np.asarray(terminated, bool),
        truncated=np.zeros(n, bool),
    )


@pytest.mark.parametrize("algo", list(VARIANTS))
def test_each_variant_learns_a_one_step_bandit(algo):
    net = generic_net_config((2,), "float32", n_actions=2, stack=1, hidden=32)
    agent = DQNAgent(DQNConfig(algo=algo, lr=1e-2, target_sync_every=10, loss="mse"), net)
    assert agent.online.dueling == VARIANTS[algo].dueling
    batch = _batch(64, [0, 1] * 32, [1.0, 0.0] * 32, [True] * 64)
    for _ in range(300):
        stats = agent.update(batch)
    q = agent.online(torch.from_numpy(batch.obs[:1]))[0]
    assert q[0].item() == pytest.approx(1.0, abs=0.05) and q[1].item() == pytest.approx(
        0.0, abs=0.05
    )
    assert stats.loss < 1e-3


def test_double_uses_online_argmax_in_agent():
    net = generic_net_config((2,), "float32", n_actions=2, stack=1, hidden=8)
    agent = DQNAgent(DQNConfig(algo="double", gamma=0.5), net)
    batch = _batch(4, [0, 1, 0, 1], [1.0, 2.0, 3.0, 4.0], [False] * 4)
    with torch.no_grad():  # perturb the target so max and double targets differ
        agent.target.q_head[2].bias.copy_(torch.tensor([5.0, -5.0]))
        agent.online.q_head[2].bias.copy_(torch.tensor([-5.0, 5.0]))
        s = torch.from_numpy(batch.obs)
        qo, qt = agent.online(s), agent.target(s)
        y = torch.from_numpy(batch.rewards) + 0.5 * qt[:, 1]  # a* = 1 from θ, valued by θ⁻
        expect = td_loss(qo.gather(1, torch.tensor([[0], [1], [0], [1]])).squeeze(1), y, "huber")
    assert agent.update(batch).loss == pytest.approx(expect.item(), rel=1e-5)


def test_target_syncs_every_c_updates():
    net = generic_net_config((2,), "float32", n_actions=2, stack=1, hidden=8)
    agent = DQNAgent(DQNConfig(target_sync_every=3, lr=1e-2), net)
    batch = _batch(8, [0] * 8, [1.0] * 8, [True] * 8)

    def same():
        return all(
            torch.equal(a, b)
            for a, b in zip(
                agent.online.state_dict().values(), agent.target.state_dict().values(), strict=True
            )
        )

    assert same()
    agent.update(batch)
    agent.update(batch)
    assert not same()
    agent.update(batch)
    assert same() and agent.updates == 3


def test_weighted_loss_hand_computed():
    q, y, w = torch.tensor([0.0, 0.0]), torch.tensor([0.5, 3.0]), torch.tensor([1.0, 0.5])
    # huber: 0.125 and 2.5, weighted 0.125 + 1.25, mean over 2
    assert td_loss(q, y, "huber", w).item() == pytest.approx((0.125 + 1.25) / 2)
    assert td_loss(q, y, "mse", w).item() == pytest.approx((0.25 + 4.5) / 2)


def test_agent_uses_the_batch_discount_and_importance_weights():
    net = generic_net_config((2,), "float32", n_actions=2, stack=1, hidden=8)
    agent = DQNAgent(DQNConfig(n_step=3, prioritized=True, gamma=0.5), net)
    base = _batch(2, [0, 1], [3.0, 2.0], [False, False])
    batch = Batch(**{**base.__dict__, "discount": np.array([0.125, 0.25], np.float32),
                     "weights": np.array([1.0, 0.5], np.float32)})  # fmt: skip
    with torch.no_grad():
        s = torch.from_numpy(batch.obs)
        q_t = agent.target(s).max(dim=1).values  # [2]
        y = torch.tensor([3.0, 2.0]) + torch.tensor([0.125, 0.25]) * q_t  # G + γ^m Q
        q_taken = agent.online(s).gather(1, torch.tensor([[0], [1]])).squeeze(1)
        expect = td_loss(q_taken, y, "huber", torch.tensor([1.0, 0.5]))
    st = agent.update(batch)
    assert st.loss == pytest.approx(expect.item(), rel=1e-5)
    assert np.allclose(st.td_abs, (y - q_taken).abs().numpy(), rtol=1e-5)


def test_recipe_config_is_validated_and_passed_to_the_replay():
    for bad in (dict(n_step=0), dict(per_alpha=1.5), dict(demo_fraction=1.0),
                dict(augment_pad=-1), dict(net_input="tiny"), dict(per_beta_updates=0),
                dict(frame_scale="sqrt")):  # fmt: skip
        with pytest.raises(ValueError):
            DQNConfig(**bad)
    opts = DQNConfig(n_step=3, prioritized=True, demo_capacity=100).replay_options()
    assert (opts["n_step"], opts["alpha"], opts["beta0"], opts["demo_capacity"]) == (
        3,
        0.6,
        0.4,
        100,
    )


def test_the_log_frame_scale_reaches_the_agents_net_and_survives_a_resume():
    from common.net_config import uav_net_config

    cfg = DQNConfig(frame_scale="log", net_input="small")
    agent = DQNAgent(cfg, uav_net_config())
    assert agent.net_config.frame_scale == "log" and agent.net_config.downsample == 2
    assert DQNConfig.from_saved(cfg.to_json()) == cfg
    old = {k: v for k, v in cfg.to_json().items() if k != "frame_scale"}  # saved before it
    assert DQNConfig.from_saved(old).frame_scale == "linear"


def test_compiled_updates_match_eager_ones_and_leave_the_weights_plain():
    """`--compile`: the same updates as eager (to float rounding), θ⁻ syncs through the
    compiled target, and the saved state has the plain module's keys."""
    net = generic_net_config((2,), "float32", n_actions=2, stack=1, hidden=8)
    batch = _batch(8, [0, 1] * 4, [1.0, 2.0, 3.0, 4.0] * 2, [False] * 8)
    losses = {}
    agents = {}
    for compiled in (False, True):
        cfg = DQNConfig(algo="double", gamma=0.5, lr=1e-2, target_sync_every=3, compile=compiled)
        agent = DQNAgent(cfg, net)
        losses[compiled] = [agent.update(batch).loss for _ in range(7)]
        agents[compiled] = agent
    assert losses[True] == pytest.approx(losses[False], rel=1e-4)
    assert losses[True][3] != pytest.approx(losses[True][2], rel=1e-3)  # it did learn
    eager, comp = agents[False].online.state_dict(), agents[True].online.state_dict()
    assert list(comp) == list(eager)  # no `_orig_mod.` prefix in weights or checkpoints
    for k in eager:
        torch.testing.assert_close(comp[k], eager[k], rtol=1e-4, atol=1e-5)
    for k, v in agents[True].target.state_dict().items():  # synced at update 6
        torch.testing.assert_close(v, agents[False].target.state_dict()[k], rtol=1e-4, atol=1e-5)
