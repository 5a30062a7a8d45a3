"""Baselines (random, APF) and `oda sim fly` / `oda sim show`."""

from __future__ import annotations

import numpy as np
import pytest
from typer.testing import CliRunner

from actors.sim.baselines import ApfConfig, ApfPolicy, RandomPolicy, make_policy
from actors.sim.fly import fly
from common.app.cli import app
from common.depth_codec import quantize


def observation(depth_m: np.ndarray, theta: float) -> dict:
    frame = quantize(depth_m)
    return {
        "depth": np.repeat(frame[None], 4, axis=0),
        "goal": np.array([0.5, 0.0, 20.0, theta], np.float32),
    }


def test_apf_in_free_space_turns_towards_the_goal():
    apf = ApfPolicy()
    far = np.full((120, 160), 50.0, np.float32)
    assert apf.act(observation(far, 0.0)) == 2  # straight on
    assert apf.act(observation(far, 0.3)) == 3  # π/8 ≈ 0.39: the closest turn to the left
    assert apf.act(observation(far, 1.5)) == 4  # far left: hardest left turn
    assert apf.act(observation(far, -1.5)) == 0


def test_apf_steers_away_from_a_near_obstacle_on_the_left():
    depth = np.full((120, 160), 50.0, np.float32)
    depth[:60, 50:80] = 1.2  # a column just left of centre, 1.2 m away
    _, fy = ApfPolicy().force(observation(depth, 0.0))
    assert fy < 0  # pushed to the right
    assert ApfPolicy().act(observation(depth, 0.0)) in (0, 1)


def test_apf_ignores_sky_that_learned_depth_reads_near():
    depth = np.full((120, 160), 50.0, np.float32)
    depth[:45, :80] = 1.0  # the top rows of sky read 1 m away, on the left half
    assert ApfPolicy().act(observation(depth, 0.0)) == 2  # still straight on
    high = ApfPolicy(ApfConfig(rows=(20, 60)))  # the rows it used to read
    assert high.act(observation(depth, 0.0)) in (0, 1)  # pushed right by the sky


def test_apf_ignores_the_floor_below_the_horizon():
    depth = np.full((120, 160), 50.0, np.float32)
    depth[60:] = 1.5  # the floor is near but is no obstacle
    assert ApfPolicy().act(observation(depth, 0.0)) == 2


def test_random_policy_is_reproducible_and_uses_all_actions():
    a, b = RandomPolicy(), RandomPolicy()
    a.reset(3)
    b.reset(3)
    acts = [a.act({}) for _ in range(200)]
    assert acts == [b.act({}) for _ in range(200)]
    assert set(acts) == {0, 1, 2, 3, 4}


def test_unknown_policy_names_the_value():
    with pytest.raises(ValueError, match="'dwa'"):
        make_policy("dwa")


def test_apf_beats_random_on_scene_random():
    apf = fly("random", "apf", episodes=4, seed=100)
    rnd = fly("random", "random", episodes=4, seed=100)
    assert apf.rate("goal") >= 0.5
    assert apf.rate("goal") > rnd.rate("goal")
    assert sum(apf.rate(e) for e in ("goal", "collision", "out_of_bounds", "timeout")) == 1.0


def test_oda_sim_fly_prints_rates_and_saves_png(tmp_path):
    out = tmp_path / "fly.png"
    args = ["sim", "fly", "--scene", "crowded", "--policy", "apf", "--episodes", "2"]
    result = CliRunner().invoke(app, [*args, "--out", str(out)])
    assert result.exit_code == 0, result.output
    for word in ("goal", "collision", "out_of_bounds", "timeout"):
        assert word in result.output
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_oda_sim_show_saves_png(tmp_path):
    out = tmp_path / "scene.png"
    result = CliRunner().invoke(app, ["sim", "show", "--scene", "horizontal", "--out", str(out)])
    assert result.exit_code == 0, result.output
    assert out.stat().st_size > 10_000


@pytest.mark.parametrize(
    ("args", "named"),
    [(["--scene", "forest"], "forest"), (["--policy", "dwa"], "dwa"), (["--density", "40"], "40")],
)
def test_oda_sim_fly_bad_input_is_a_clear_error(args, named):
    result = CliRunner().invoke(app, ["sim", "fly", *args])
    assert result.exit_code == 2
    assert named in result.output
