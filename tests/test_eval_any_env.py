"""`oda eval` on an env other than oda/UavNav-v0 (CartPole-v1): a run's policy flown
greedily, mean ± s.d. return checked against the same episodes flown by hand."""

from __future__ import annotations

import json

import gymnasium as gym
import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from actors.eval.gym_eval import targets_env
from common.app.cli import app
from common.net_config import generic_net_config
from common.qnet import build_qnet
from common.weights import net_to_bytes

torch.set_num_threads(1)
SEEDS = 1_000_000_000


def always_right_run(tmp_path, env_id="CartPole-v1"):
    """A run folder whose Q-network always picks action 1 (its last layer: bias only)."""
    cfg = generic_net_config((4,), "float32", n_actions=2, stack=1)
    net = build_qnet(cfg)
    with torch.no_grad():
        net.q_head[2].weight.zero_()
        net.q_head[2].bias.copy_(torch.tensor([0.0, 1.0]))
    run = tmp_path / "cp"
    run.mkdir()
    meta = {"net": json.dumps(cfg.to_json()), "algo": "dqn"}
    (run / "model.safetensors").write_bytes(net_to_bytes(net, meta))
    (run / "learner_config.json").write_text(json.dumps({"env_id": env_id}))
    return run


def returns_by_hand(episodes: int, action) -> list[float]:
    env = gym.make("CartPole-v1")
    out = []
    for i in range(episodes):
        env.reset(seed=SEEDS + i)
        ret, done = 0.0, False
        while not done:
            _, r, term, trunc, _ = env.step(action(i))
            ret, done = ret + r, term or trunc
        out.append(ret)
    env.close()
    return out


def test_a_cartpole_run_is_flown_greedily_and_reported_as_mean_and_sd(tmp_path):
    run = always_right_run(tmp_path)
    out = tmp_path / "eval"
    result = CliRunner().invoke(app, ["eval", str(run), "--flights", "4", "--out", str(out)])
    assert result.exit_code == 0, result.output
    doc = json.loads((out / "results.json").read_text())
    assert doc["env"] == "CartPole-v1" and [r["policy"] for r in doc["rows"]] == ["cp", "random"]
    mine = doc["rows"][0]
    want = returns_by_hand(4, lambda _i: 1)
    assert mine["returns"] == want and mine["episodes"] == 4
    assert mine["mean"] == pytest.approx(np.mean(want)) and mine["sd"] == pytest.approx(
        np.std(want)
    )
    assert f"{np.mean(want):.2f} ± {np.std(want):.2f}" in result.output  # the printed table
    assert "| random | 4 |" in (out / "results.md").read_text()


def test_the_env_comes_from_the_run_and_a_mismatch_is_a_clear_error(tmp_path):
    run = always_right_run(tmp_path)
    assert targets_env([str(run)], None) == "CartPole-v1"
    assert targets_env([str(run / "model.safetensors")], None) == "CartPole-v1"
    assert targets_env(["apf"], None) == "oda/UavNav-v0"  # no run: the UAV env
    wrong = CliRunner().invoke(app, ["eval", str(run), "--env", "Acrobot-v1", "--flights", "1",
                                     "--out", str(tmp_path / "e")])  # fmt: skip
    assert wrong.exit_code == 2 and "(4,)" in wrong.output and "(6,)" in wrong.output
    uav = CliRunner().invoke(app, ["eval", str(run), "--shield", "--scenes", "random"])
    assert uav.exit_code == 2 and "--scenes, --shield: only for oda/UavNav-v0" in uav.output
    (tmp_path / "b").mkdir()
    other = always_right_run(tmp_path / "b", env_id="Acrobot-v1")
    mixed = CliRunner().invoke(app, ["eval", str(run), str(other)])
    assert mixed.exit_code == 2 and "different envs" in mixed.output
