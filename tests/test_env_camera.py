"""actors.sim.camera.Camera on its own: what the depth data set renders with."""

from __future__ import annotations

import math

import numpy as np
import pytest

from actors.sim.camera import Camera
from actors.sim.env import UavNavEnv


@pytest.fixture(scope="module")
def cam():
    c = Camera(scene="random", seed=3)
    yield c
    c.close()


def test_render_at_any_pose(cam):
    rgb, depth = cam.render(12.0, -3.0, 2.0)
    assert rgb.shape == (120, 160, 3) and rgb.dtype == np.uint8
    assert depth.shape == (120, 160) and depth.dtype == np.float32
    assert np.all(depth > 0) and np.all(np.isfinite(depth))
    assert rgb.std() > 10  # textured, not a flat fill
    again, _ = cam.render(12.0, -3.0, 2.0)
    assert np.array_equal(rgb, again) and not np.shares_memory(rgb, again)


def test_intrinsics_are_a_pinhole_matrix(cam):
    k = cam.intrinsics
    fy = 60.0 / math.tan(math.radians(30.0))
    assert k == pytest.approx(np.array([[fy, 0, 80.0], [0, fy, 59.0], [0, 0, 1]]))


def test_same_seed_gives_the_env_layout_and_look():
    c = Camera(scene="crowded", seed=11, texture_seed=2)
    env = UavNavEnv(scene="crowded", obs_mode="rgb", texture_seed=2)
    obs, info = env.reset(seed=11)
    assert c.layout == env.layout
    rgb, depth = c.render(*info["pose"])
    assert np.array_equal(rgb, obs["rgb"]) and np.array_equal(depth, info["depth_m"])
    other = c.reset(seed=12)
    assert other != env.layout
    c.close()
    env.close()
    with pytest.raises(RuntimeError, match="shared world"):
        env.camera.reset(seed=1)
