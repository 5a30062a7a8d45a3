"""Validation flights on the real env (few flights, few steps: this file runs in seconds)."""

import json

import gymnasium as gym
import numpy as np
import pytest
import torch
from typer.testing import CliRunner

import actors.sim  # noqa: F401  (registers oda/UavNav-v0)
from actors.avoid.escape import EscapeConfig
from actors.eval.depth import simulator_depth_from_rgb
from actors.eval.flights import (
    EVAL_SEED_BASE,
    EvalConfig,
    evaluate_cell,
    fly,
    make_eval_env,
    retarget,
)
from actors.sim.baselines import ApfPolicy, RandomPolicy
from actors.sim.spec import ENV_ID, goal_vector
from common.app.cli import app

torch.set_num_threads(1)


@pytest.fixture(scope="module")
def env():
    e = make_eval_env("random", EvalConfig(max_steps=6))
    yield e
    e.close()


def test_goal_vector_agrees_with_the_env(env):
    obs, info = env.reset(seed=EVAL_SEED_BASE)
    for action in (4, 4, 0):
        obs, _, terminated, truncated, info = env.step(action)
        assert not (terminated or truncated)
        ours = goal_vector(obs["goal"][0], obs["goal"][1], info["pose"], env.unwrapped.goal)
        np.testing.assert_allclose(ours, obs["goal"], rtol=1e-5, atol=1e-5)
    # retargeting at the real goal changes nothing; elsewhere it moves d and θ only
    assert np.allclose(retarget(obs, info["pose"], env.unwrapped.goal)["goal"], obs["goal"])
    moved = retarget(obs, info["pose"], (info["pose"][0], info["pose"][1] + 3.0))["goal"]
    assert moved[2] == pytest.approx(3.0) and moved[:2].tolist() == obs["goal"][:2].tolist()


def test_flights_are_reproducible_and_end_with_a_known_event(env):
    a = fly(env, ApfPolicy(), EVAL_SEED_BASE + 1)
    b = fly(env, ApfPolicy(), EVAL_SEED_BASE + 1)
    assert a.event in ("goal", "collision", "out_of_bounds", "timeout")
    assert a.steps <= 6 and (a.event != "timeout" or a.steps == 6)
    assert (a.event, a.steps, a.ret) == (b.event, b.steps, b.ret)
    np.testing.assert_array_equal(a.xy, b.xy)
    assert a.xy.shape[1] == 2 and len(a.xy) > a.steps  # the env's 5 cm path
    assert a.decide_s > 0 and a.wall_s > a.decide_s


def test_escape_sets_temporary_goals_when_judged_trapped():
    # a trap radius of 100 m makes every 3-step history a "trap": the escape must engage
    cfg = EvalConfig(scenes=("horizontal",), flights=2, max_steps=8, escape=True)
    trap_everywhere = EscapeConfig(window=3, trap_radius_m=100.0, min_progress_m=100.0)
    cell = evaluate_cell(
        make_eval_env, RandomPolicy(), "horizontal", cfg, escape_cfg=trap_everywhere
    )
    flights_long_enough = [f for f in cell.flights if f.steps >= 3]
    assert flights_long_enough and all(f.escapes >= 1 for f in flights_long_enough)
    assert cell.summary.escape and cell.summary.escapes_per_flight >= 0.5
    assert cell.layout is not None and cell.summary.mean_columns > 0


def test_rgb_path_rebuilds_the_depth_observation_exactly():
    depth_env = gym.make(ENV_ID, scene="crowded")
    rgb_env = gym.make(ENV_ID, scene="crowded", obs_mode="rgb")
    hooks = simulator_depth_from_rgb()
    try:
        want, _ = depth_env.reset(seed=EVAL_SEED_BASE + 2)
        raw, info = rgb_env.reset(seed=EVAL_SEED_BASE + 2)
        got = hooks.reset(raw, info)
        for action in (3, 1):
            np.testing.assert_array_equal(got["depth"], want["depth"])
            np.testing.assert_array_equal(got["goal"], want["goal"])
            want = depth_env.step(action)[0]
            raw, _, _, _, info = rgb_env.step(action)
            got = hooks.step(raw, info)
        np.testing.assert_array_equal(got["depth"], want["depth"])
    finally:
        depth_env.close()
        rgb_env.close()


runner = CliRunner()


def test_oda_eval_writes_tables_with_baselines_on_identical_seeds(tmp_path):
    out = tmp_path / "ev"
    result = runner.invoke(
        app, ["eval", "--flights", "2", "--max-steps", "4", "--scenes", "random", "--out", str(out)]
    )
    assert result.exit_code == 0, result.output
    doc = json.loads((out / "results.json").read_text())
    assert [r["policy"] for r in doc["rows"]] == ["random", "apf"]
    assert all(r["flights"] == 2 and r["max_steps"] == 4 for r in doc["rows"])
    assert "1000000000 + i" in doc["meta"]["seeds"]
    assert len(doc["meta"]["code"]["commit"]) == 40  # which env code flew these flights
    per_seed = [(f["policy"], f["seed"]) for f in doc["flights"]]
    assert per_seed == [(p, 1_000_000_000 + i) for p in ("random", "apf") for i in range(2)]
    md = (out / "results.md").read_text()
    assert md.startswith("Validation flights: `oda eval")  # the default base
    assert "**scene-random**" in md and "step limit 4" in md and "| apf |" in md
    assert (out / "traj_random.png").read_bytes()[:4] == b"\x89PNG"

    compare_out = tmp_path / "cmp"
    (out / "episodes.jsonl").write_text(
        "".join(json.dumps({"return": float(r), "kind": "episode"}) + "\n" for r in range(50))
    )
    result = runner.invoke(app, ["compare", str(out / "results.json"), "--out", str(compare_out)])
    assert result.exit_code == 0, result.output
    table = (compare_out / "compare.md").read_text()
    assert "| random |" in table and "| apf |" in table
    assert "episodes.jsonl" in table  # the reward curves came from the run's log
    assert (compare_out / "compare.png").stat().st_size > 10_000


def test_density_sweep_asks_the_env_for_column_counts(tmp_path):
    out = tmp_path / "sweep"
    result = runner.invoke(
        app,
        [
            "eval",
            "apf",
            "--no-baselines",
            "--density-sweep",
            "--flights",
            "1",
            "--max-steps",
            "2",
            "--out",
            str(out),
        ],
    )
    assert result.exit_code == 0, result.output
    rows = json.loads((out / "results.json").read_text())["rows"]
    assert [r["density"] for r in rows] == [10, 20, 30, 40]
    placed = [r["mean_columns"] for r in rows]
    assert placed == sorted(placed) and placed[0] <= 10 and placed[-1] > 20
    assert (out / "density_sweep.png").is_file()
    assert "thesis" not in (out / "results.md").read_text()  # no thesis rows: it has no sweep


def test_escape_campaign_flies_off_and_each_reading_on_the_same_seeds(tmp_path):
    out = tmp_path / "esc"
    result = runner.invoke(
        app,
        [
            "eval",
            "apf",
            "--no-baselines",
            "--escape",
            "--escape-reading",
            "goal-line,perpendicular",
            "--scenes",
            "horizontal",
            "--flights",
            "1",
            "--max-steps",
            "3",
            "--out",
            str(out),
        ],
    )
    assert result.exit_code == 0, result.output
    rows = json.loads((out / "results.json").read_text())["rows"]
    assert [(r["escape"], r["escape_reading"]) for r in rows] == [
        (False, None),
        (True, "goal-line"),
        (True, "perpendicular"),
    ]
    readings = [
        f["escape_reading"] for f in json.loads((out / "results.json").read_text())["flights"]
    ]
    assert readings == [None, "goal-line", "perpendicular"]
    md = (out / "results.md").read_text()
    assert "| apf + escape |" in md and "| apf + escape (perpendicular) |" in md


def test_a_seed_base_flies_fresh_layouts_and_says_so(tmp_path):
    out = tmp_path / "fresh"
    args = ["eval", "apf", "--no-baselines", "--flights", "2", "--max-steps", "3"]
    result = runner.invoke(
        app, [*args, "--scenes", "random", "--seed-base", "2000000000", "--out", str(out)]
    )
    assert result.exit_code == 0, result.output
    doc = json.loads((out / "results.json").read_text())
    assert [f["seed"] for f in doc["flights"]] == [2_000_000_000, 2_000_000_001]
    assert doc["meta"]["seeds"].startswith("2000000000 + i")
    assert "--seed-base 2000000000" in doc["meta"]["command"]
    assert (out / "results.md").read_text().startswith("Held-out flights (seeds 2000000000 + i): `oda eval apf")  # fmt: skip


@pytest.mark.parametrize(
    ("args", "named"),
    [
        (["--scenes", "random,nowhere"], "nowhere"),
        (["no/such/run"], "no/such/run"),
        (["--depth", "lidar"], "lidar"),
        (["--escape", "--escape-reading", "diagonal"], "diagonal"),
        (["--seed-base", "12"], "--seed-base"),  # below 10⁹: could be a training seed
    ],
)
def test_bad_input_is_a_clear_error_naming_it(args, named, tmp_path):
    result = runner.invoke(app, ["eval", *args, "--flights", "1", "--out", str(tmp_path)])
    assert result.exit_code == 2
    assert named in result.output
    assert "Traceback" not in result.output
