"""oda/UavNav-v0: the Gymnasium contract other parts code against."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import actors.sim  # noqa: F401  (registers oda/UavNav-v0)
from actors.sim.env import UavNavEnv
from actors.sim.spec import ENV_ID
from common.depth_codec import quantize


@pytest.fixture(scope="module")
def env():
    e = gym.make(ENV_ID, scene="random")
    yield e
    e.close()


@pytest.mark.parametrize(("scene", "mode"), [("random", "depth"), ("dynamic", "rgb")])
def test_check_env_passes(scene, mode):
    e = UavNavEnv(scene=scene, obs_mode=mode)
    check_env(e, skip_render_check=True)
    e.close()


def test_observation_contract(env):
    obs, info = env.reset(seed=0)
    assert obs["depth"].shape == (4, 120, 160) and obs["depth"].dtype == np.uint8
    assert obs["goal"].shape == (4,) and obs["goal"].dtype == np.float32
    assert np.all(obs["depth"] == obs["depth"][0])  # first frame repeated 4×
    assert env.observation_space.contains(obs)
    assert info["event"] is None and len(info["pose"]) == 3
    k = env.unwrapped.intrinsics
    assert k.shape == (3, 3) and k[2, 2] == 1.0
    assert np.all(np.isfinite(env.observation_space["goal"].low))
    assert np.all(np.isfinite(env.observation_space["goal"].high))


def test_stack_oldest_to_newest_and_fresh_arrays(env):
    obs0, _ = env.reset(seed=1)
    obs1, *_ = env.step(2)
    obs2, *_ = env.step(2)
    assert np.array_equal(obs2["depth"][2], obs1["depth"][3])  # shifted one back
    assert np.array_equal(obs1["depth"][:3], np.repeat(obs0["depth"][:1], 3, axis=0))
    assert not np.shares_memory(obs1["depth"], obs2["depth"])
    before = obs2["depth"].copy()
    env.step(2)
    assert np.array_equal(before, obs2["depth"])  # a returned obs never changes later


def test_rgb_mode_gives_depth_in_info():
    e = UavNavEnv(scene="random", obs_mode="rgb")
    obs, info = e.reset(seed=0)
    assert obs["rgb"].shape == (120, 160, 3) and obs["rgb"].dtype == np.uint8
    assert info["depth_m"].shape == (120, 160) and info["depth_m"].dtype == np.float32
    d = UavNavEnv(scene="random")
    dobs, _ = d.reset(seed=0)
    assert np.array_equal(dobs["depth"][-1], quantize(info["depth_m"]))  # same world, same frame
    e.close()
    d.close()


def test_deterministic_for_a_seed():
    a, b = UavNavEnv(scene="dynamic"), UavNavEnv(scene="dynamic")
    for e in (a, b):
        e.reset(seed=42)
    for action in [0, 4, 2, 1, 3, 2, 2]:
        oa, ra, *_, ia = a.step(action)
        ob, rb, *_, ib = b.step(action)
        assert np.array_equal(oa["depth"], ob["depth"]) and ra == rb and ia["pose"] == ib["pose"]
    a.close()
    b.close()


def test_time_limit_truncates_at_80(env):
    env.reset(seed=0)
    u = env.unwrapped
    u._cols = u._cols[:0]  # an empty arena: circling never ends the episode early
    for t in range(80):
        _, _, terminated, truncated, info = env.step(4)
        assert not terminated
        assert truncated == (t == 79)
    assert info["event"] == "timeout"


@pytest.mark.parametrize("bad", [7, -1, 2.0, "2", True, None])
def test_out_of_range_action_names_the_value(env, bad):
    env.reset(seed=0)
    with pytest.raises(ValueError, match=f"action {bad!r} is out of range"):
        env.step(bad)


def test_numpy_integer_actions_are_accepted(env):
    env.reset(seed=0)
    _, _, _, _, a = env.step(np.int64(3))
    env.reset(seed=0)
    _, _, _, _, b = env.step(np.array(3))
    assert a["pose"] == b["pose"] and a["pose"][2] != env.unwrapped.layout.start[2]


def test_goal_vector_geometry(env):
    obs, _ = env.reset(seed=0)
    u = env.unwrapped
    gx, gy = u.goal
    d = math.hypot(gx - u.x, gy - u.y)
    theta = math.atan2(gy - u.y, gx - u.x) - u.yaw
    assert obs["goal"][2] == pytest.approx(d, abs=1e-4)
    assert obs["goal"][3] == pytest.approx(theta, abs=1e-5)


def test_module_form_id_for_worker_processes():
    e = gym.make("actors.sim.env:oda/UavNav-v0", scene="crowded")
    obs, _ = e.reset(seed=0)
    assert obs["depth"].shape == (4, 120, 160)
    assert e.spec.max_episode_steps == 80
    e.close()


def test_top_view_render_shows_obstacles_goal_and_trajectory():
    e = UavNavEnv(scene="random", render_mode="rgb_array")
    e.reset(seed=0)
    first = e.render()
    for _ in range(5):
        e.step(2)
    later = e.render()
    assert first.shape == later.shape and first.dtype == np.uint8 and first.ndim == 3
    from actors.sim.topview import COLUMN, GOAL, PATH

    for colour in (COLUMN, GOAL):
        assert np.all(first == colour, axis=-1).any()
    assert np.all(later == PATH, axis=-1).sum() > np.all(first == PATH, axis=-1).sum()
    e.close()
    check_env(gym.make(ENV_ID, scene="crowded", render_mode="rgb_array").unwrapped)


def test_reset_reuses_pooled_bodies():
    e = UavNavEnv(scene="train")
    for seed in range(30):
        e.reset(seed=seed)
    bodies = e.world.body_count
    assert bodies < 90  # ≤ ~50 columns, 4 walls a layout: reused, not one set per reset
    for seed in range(30):
        e.reset(seed=seed)
    assert e.world.body_count == bodies  # layouts seen before need no new body
    e.close()


def test_appearance_is_random_per_episode_and_reproducible():
    e = UavNavEnv(scene="random", obs_mode="rgb")
    a, _ = e.reset(seed=5)
    b, _ = e.reset(seed=6)
    c, _ = e.reset(seed=5)
    assert np.array_equal(a["rgb"], c["rgb"]) and not np.array_equal(a["rgb"], b["rgb"])
    e.close()
    f = UavNavEnv(scene="random", obs_mode="rgb", texture_seed=1)
    d, _ = f.reset(seed=5)
    assert not np.array_equal(a["rgb"], d["rgb"])  # another texture bank, same layout
    f.close()


def test_bad_constructor_arguments_name_the_value():
    with pytest.raises(ValueError, match="'lidar'"):
        UavNavEnv(obs_mode="lidar")
    with pytest.raises(ValueError, match="'human'"):
        UavNavEnv(render_mode="human")
    with pytest.raises(ValueError, match="density 40"):
        UavNavEnv(density=40)
    with pytest.raises(ValueError, match="max_steps 0"):
        UavNavEnv(max_steps=0)
