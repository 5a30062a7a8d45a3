"""Behaviour cloning of demonstration files (learner/clone.py, `oda demos clone`): the
states built from the records, DAgger labels taught instead of the flown actions, a
policy that loads and flies, and the errors a user meets."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from actors.policies import load_qnet_policy
from common.app.cli import app
from common.demos import write_demos
from common.net_config import FRAME_SHAPE, GOAL_DIM
from learner.clone import CloneConfig, CloneError, _Records, clone

torch.set_num_threads(1)
runner = CliRunner()


def uav_file(path, flights: int = 20, length: int = 10, seed: int = 0, memory: int = 0):
    """A DAgger-shaped file: the flown actions are random, the planner's label is 0 when
    the goal is to the left (vec[1] > 0) and 2 otherwise; the frames are blank, so only
    the goal vector can tell the label. Record i holds the action taken in the state that
    ends with record i − 1, so the label follows the previous record's goal."""
    rng = np.random.default_rng(seed)
    n = flights * length
    first = np.arange(n) % length == 0
    vecs = rng.uniform(-1, 1, (n, GOAL_DIM + memory)).astype(np.float32)
    arrays = {
        "frames": np.zeros((n, *FRAME_SHAPE), np.uint8),
        "vecs": vecs,
        "first": first,
        "actions": rng.integers(0, 5, n).astype(np.int64),
        "expert": np.roll(np.where(vecs[:, 1] > 0, 0, 2), 1).astype(np.int64),
        "rewards": np.zeros(n, np.float32),
        "terminated": np.arange(n) % length == length - 1,
        "truncated": np.zeros(n, bool),
    }
    return write_demos(path, arrays, {"memory": memory, "flown_by": "test"})


def test_each_transition_is_stacked_from_the_four_records_before_it_within_its_flight(tmp_path):
    """Two flights of 3 records (0–2 and 3–5): transitions are records 1, 2, 4, 5, and a
    stack repeats its flight's first record where the flight is younger than 4."""
    path = write_demos(
        tmp_path / "d.safetensors",
        {
            "frames": np.arange(6, dtype=np.uint8)[:, None, None] * np.ones((1, *FRAME_SHAPE), np.uint8),
            "vecs": np.zeros((6, GOAL_DIM), np.float32),
            "first": np.array([1, 0, 0, 1, 0, 0], bool),
            "actions": np.array([0, 1, 2, 0, 3, 4]),
            "rewards": np.zeros(6, np.float32),
            "terminated": np.array([0, 0, 1, 0, 0, 1], bool),
            "truncated": np.zeros(6, bool),
        },
        {},
    )  # fmt: skip
    r = _Records([path])
    assert r.idx.tolist() == [1, 2, 4, 5]
    assert r.stacks.tolist() == [[0, 0, 0, 0], [0, 0, 0, 1], [3, 3, 3, 3], [3, 3, 3, 4]]
    frames, _, labels = r.batch(np.array([1, 3]))
    assert frames[:, :, 0, 0].tolist() == [[0, 0, 0, 1], [3, 3, 3, 4]]
    assert labels.tolist() == [2, 4]  # no expert array: the demonstrator's own actions


def test_a_clone_learns_the_dagger_labels_not_the_flown_actions_and_flies(tmp_path):
    path = uav_file(tmp_path / "dagger.safetensors")
    result = clone([path], CloneConfig(epochs=25, lr=3e-3, val_flights=5))
    assert result.records == 200 and result.transitions == 180
    assert result.epochs[-1]["val_accuracy"] >= 0.9  # the label's rule, learnt
    assert result.epochs[-1]["loss"] < result.epochs[0]["loss"]
    out = tmp_path / "clone.safetensors"
    result.save(out, "dqn", [str(path)])
    policy = load_qnet_policy(out)  # what `oda eval` and the actors load
    frames = torch.zeros((2, 4, *FRAME_SHAPE), dtype=torch.uint8)
    vecs = torch.zeros((2, GOAL_DIM))
    vecs[:, 1] = torch.tensor([0.8, -0.8])
    with torch.no_grad():
        assert policy.net(frames, vecs).argmax(1).tolist() == [0, 2]
    side = json.loads(out.with_suffix(".json").read_text())
    assert side["transitions"] == 180 and len(side["epochs"]) == 25


def test_files_of_different_memory_or_too_few_records_are_refused(tmp_path):
    a = uav_file(tmp_path / "a.safetensors", flights=2)
    b = uav_file(tmp_path / "b.safetensors", flights=2, memory=16)
    with pytest.raises(CloneError, match="different --memory"):
        clone([a, b])
    with pytest.raises(CloneError, match="fewer than a batch"):
        clone([a], CloneConfig(val_flights=1))
    with pytest.raises(CloneError, match="algo"):
        clone([a], CloneConfig(algo="double"))  # the TD target plays no part in cloning


def test_demos_clone_cli_writes_a_policy_and_names_what_is_wrong(tmp_path):
    path = uav_file(tmp_path / "d.safetensors")
    out = tmp_path / "p.safetensors"
    res = runner.invoke(app, ["demos", "clone", str(path), "--out", str(out), "--epochs", "1",
                              "--val-flights", "5"])  # fmt: skip
    assert res.exit_code == 0, res.output
    assert "cloned 180 transitions" in res.output and f"oda eval {out}" in res.output
    assert "epoch 0: loss" in res.output and "held-out accuracy" in res.output
    assert load_qnet_policy(out).net is not None
    res = runner.invoke(app, ["demos", "clone", str(path), "--out", str(tmp_path / "p.pt")])
    assert res.exit_code != 0 and "*.safetensors" in res.output
    junk = tmp_path / "junk.safetensors"
    junk.write_bytes(b"not a file")
    res = runner.invoke(
        app, ["demos", "clone", str(junk), "--out", str(out)], env={"COLUMNS": "300"}
    )
    assert res.exit_code != 0 and "junk.safetensors' is not a safetensors file" in res.output


def test_a_files_metadata_reads_alone_and_a_foreign_file_is_named(tmp_path):
    from safetensors.numpy import save_file

    from common.demos import DemoFileError, read_demos, read_meta

    path = uav_file(tmp_path / "d.safetensors", flights=2)
    assert read_meta(path) == read_demos(path).meta and read_meta(path)["flown_by"] == "test"
    other = tmp_path / "weights.safetensors"
    save_file({"w": np.zeros(2, np.float32)}, str(other), metadata={"algo": "dqn"})
    with pytest.raises(DemoFileError, match=r"weights\.safetensors.*format None.*oda demos record"):
        read_meta(other)
