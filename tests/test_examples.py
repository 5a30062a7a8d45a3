"""examples/: the scripts that use oda as a library run as a user runs them (tiny budgets)."""

from __future__ import annotations

import runpy
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def run_example(capsys, monkeypatch, name: str, *args: str) -> str:
    """The script as `python examples/NAME ARGS` runs it (as __main__, its own argv), in
    this process: no second interpreter start (torch, PyBullet) to pay for."""
    script = ROOT / "examples" / name
    monkeypatch.setattr(sys, "argv", [str(script), *args])
    capsys.readouterr()
    runpy.run_path(str(script), run_name="__main__")
    return capsys.readouterr().out


def test_fly_a_shipped_policy_through_actors_eval(capsys, monkeypatch):
    out = run_example(
        capsys,
        monkeypatch,
        "fly_policy.py",
        "--scene",
        "random",
        "--flights",
        "2",
        "--max-steps",
        "4",
    )
    lines = out.strip().splitlines()
    assert len(lines) == 2 and lines[0].startswith("dqn") and lines[1].startswith("apf")
    # two flights each, on the validation seeds, ended by the 4-step limit or earlier
    assert all("1000000000: " in line and "1000000001: " in line for line in lines)
    assert all("of 2," in line for line in lines)


def test_train_sb3_on_the_oda_env_then_fly_it(tmp_path, capsys, monkeypatch):
    pytest.importorskip("stable_baselines3", reason="the [bench] extra is not installed")
    model = tmp_path / "sb3.zip"
    args = ["--timesteps", "120", "--buffer", "200", "--flights", "1", "--max-steps", "3"]
    out = run_example(capsys, monkeypatch, "train_sb3.py", *args, "--save", str(model))
    assert "trained SB3 DQN for 120 env steps" in out
    assert "scene-random, 1 flights: success" in out and model.stat().st_size > 0
