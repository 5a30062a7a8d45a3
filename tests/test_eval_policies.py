import json

import numpy as np
import pytest
import torch

from actors.policies import PolicyError, load_qnet_policy
from common.net_config import uav_net_config
from common.qnet import build_qnet
from common.weights import net_to_bytes

torch.set_num_threads(1)


def _obs(seed=0):
    rng = np.random.default_rng(seed)
    return {
        "depth": rng.integers(0, 256, (4, 120, 160), dtype=np.uint8),
        "goal": np.array([0.5, 0.0, 20.0, 0.3], dtype=np.float32),
    }


def test_qnet_policy_from_metadata_matches_the_network(tmp_path):
    torch.manual_seed(0)
    config = uav_net_config(dueling=True)
    net = build_qnet(config)
    path = tmp_path / "w.safetensors"
    path.write_bytes(net_to_bytes(net, {"net": json.dumps(config.to_json()), "algo": "dueling"}))
    policy = load_qnet_policy(path)
    assert policy.name == "dueling"
    obs = [_obs(0), _obs(1)]
    q = policy.q_values(obs)  # [2, 5]
    with torch.no_grad():
        frames = torch.from_numpy(np.stack([o["depth"] for o in obs]))
        expected = net(frames, torch.from_numpy(np.stack([o["goal"] for o in obs]))).numpy()
    np.testing.assert_allclose(q, expected, rtol=1e-5, atol=1e-6)
    assert policy.act(obs[1]) == int(np.argmax(expected[1]))


def test_qnet_policy_from_sidecar_json(tmp_path):
    config = uav_net_config()
    path = tmp_path / "step100.safetensors"
    path.write_bytes(net_to_bytes(build_qnet(config)))
    (tmp_path / "step100.json").write_text(json.dumps({"net": config.to_json()}))
    assert load_qnet_policy(path, name="dqn").act(_obs()) in range(5)


def test_weights_without_config_or_garbage_are_named(tmp_path):
    path = tmp_path / "lonely.safetensors"
    path.write_bytes(net_to_bytes(build_qnet(uav_net_config())))
    with pytest.raises(PolicyError, match=r"lonely\.safetensors.*net config"):
        load_qnet_policy(path)
    junk = tmp_path / "junk.safetensors"
    junk.write_bytes(b"not safetensors at all")
    with pytest.raises(PolicyError, match="junk"):
        load_qnet_policy(junk)


def test_a_learner_checkpoint_folder_is_a_target(tmp_path):
    """The run folder layout the learner writes (learner/checkpoint.py), read by oda eval."""
    from actors.eval.targets import find_run_weights, resolve_target
    from learner.checkpoint import take_snapshot, write_checkpoint
    from learner.dqn import DQNAgent, DQNConfig

    agent = DQNAgent(DQNConfig(algo="double-dueling"), uav_net_config())
    run = tmp_path / "myrun"
    for updates in (100, 200):
        agent.updates = updates
        snap = take_snapshot(agent, {"step": updates * 4, "version": 1, "updates": updates}, None)
        write_checkpoint(run / "checkpoints", snap, None)
    newest = run / "checkpoints" / "ckpt-000000200" / "model.safetensors"
    assert find_run_weights(run) == newest
    policy = resolve_target(str(run))
    assert policy.name == "myrun (double-dueling, step 800)"
    assert policy.net.dueling  # the net config travelled in the metadata
    assert resolve_target(str(newest.parent)).name == "myrun (double-dueling, step 800)"
    assert resolve_target(str(newest)).name == "myrun (double-dueling, step 800)"
    shipped = tmp_path / "dd-ce64.safetensors"  # a weights file: its name, then its algo
    shipped.write_bytes(newest.read_bytes())
    assert resolve_target(str(shipped)).name == "dd-ce64 (double-dueling, step 800)"
    (run / "best.safetensors").write_bytes(newest.read_bytes())  # learner/best.py's file
    assert (
        resolve_target(str(run / "best.safetensors")).name
        == "myrun best (double-dueling, step 800)"
    )
    with pytest.raises(PolicyError, match="no Q-network weights"):
        find_run_weights(tmp_path)


def test_a_network_for_another_env_is_refused(tmp_path):
    from common.net_config import generic_net_config

    config = generic_net_config((4,), "float32", n_actions=2, stack=1)  # CartPole-like
    path = tmp_path / "cartpole.safetensors"
    path.write_bytes(net_to_bytes(build_qnet(config), {"net": json.dumps(config.to_json())}))
    with pytest.raises(PolicyError, match="not built for oda/UavNav-v0"):
        load_qnet_policy(path)
