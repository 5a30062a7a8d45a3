"""The route-progress reward (actors/route_reward.py): route lengths on hand-built layouts,
the reward on a real PyBullet flight against hand-computed numbers, its refusal of
validation seeds, and a real planner teacher's chunks carrying it over Zenoh."""

from __future__ import annotations

import itertools
import math

import gymnasium as gym
import numpy as np
import pytest
from test_planner import arena
from test_teacher import run_actor

import actors.sim  # noqa: F401  (registers oda/UavNav-v0)
from actors.actor import Actor, ActorConfig, ActorSetupError
from actors.route_reward import RouteLength, RouteProgressReward
from actors.sim.spec import PROGRESS_GAIN, REWARD_COLLISION, STEP_PENALTY
from actors.teacher import PrivilegedError
from common.app.up import UpConfig, actors_command, teachers_command

STRAIGHT = 2


def test_in_an_empty_arena_the_route_is_the_straight_line_at_any_heading():
    route = RouteLength(arena(), (28.0, 0.0))
    # cell centres on the goal's row: 130 cells of 0.2 m, exactly 26 m (as the planner's)
    assert route(2.1, 0.0) == pytest.approx(26.0)
    # off the axis, the 16 moves' lengths: exact on the axes, the diagonals and the
    # knight's 26.6°, at most 3.5 % long between them (the worst near 14°)
    for x, y in ((10.1, 3.3), (6.0, -5.0), (20.0, 4.0), (22.0, 6.0)):  # 10° 13° 27° 45°
        assert route(x, y) == pytest.approx(math.hypot(28.0 - x, y), rel=0.035)
    assert route(20.1, 4.0) == pytest.approx(math.hypot(8.0, 4.0))  # cell centres, 2:1


def test_a_wall_across_the_arena_lengthens_the_route_to_the_way_round():
    # a wall at x = 10 from the right side wall to y = 4: the way is the gap at y ∈ (4, 7.5),
    # round the point 0.5 m past the wall's end: (10, 4.5)
    wall = np.array([[10.0, -7.5, 10.0, 4.0, 0.2]])
    route = RouteLength(arena(walls=(wall,)), (28.0, 0.0))
    corner = (10.0, 4.5)
    via_gap = math.hypot(corner[0] - 2.1, corner[1]) + math.hypot(28.0 - corner[0], corner[1])
    assert via_gap == pytest.approx(27.65, abs=0.01)
    assert route(2.1, 0.0) == pytest.approx(via_gap, rel=0.035)  # the 16 moves, as above
    # just before the wall's middle the way is up along it and round its end: never
    # shorter than that (26.15 m), 7 m more than the straight line says
    round_it = math.hypot(corner[0] - 9.0, corner[1] + 3.0) + math.hypot(
        28.0 - corner[0], corner[1]
    )
    assert round_it <= route(9.0, -3.0) <= 1.05 * round_it
    assert route(9.0, -3.0) > math.hypot(19.0, 3.0) + 7.0


def test_a_uav_whose_cell_centre_is_too_near_a_column_still_has_a_route():
    route = RouteLength(arena((10.1, 0.0, 0.5)), (28.0, 0.0))
    x, y = 10.1, -1.05  # 0.55 m clear, a legal pose; its cell's centre (10.1, −1.0) 0.5 m
    assert np.isinf(route.planner.cost[int(x // 0.2), int((y + 7.5) // 0.2)])  # its cell: none
    assert math.isfinite(route(x, y)) and route(x, y) > 28.0 - 10.0


def _wrapped(scene: str = "horizontal") -> RouteProgressReward:
    return RouteProgressReward(gym.make("oda/UavNav-v0", scene=scene, obs_mode="depth"))


def test_each_step_earns_ten_times_the_route_flown_less_the_step_penalty():
    env = _wrapped()
    _, info = env.reset(seed=5)
    assert info["reward"] == "route"
    u = env.unwrapped
    route = RouteLength(*_layout(u))
    rewards, lefts = [], [route(u.x, u.y)]
    while True:
        _, r, terminated, truncated, info = env.step(STRAIGHT)
        rewards.append(r)
        if terminated or truncated:
            break
        lefts.append(route(u.x, u.y))
    # straight at the goal flies into scene-horizontal's recess and meets its wall
    assert info["event"] == "collision" and rewards[-1] == REWARD_COLLISION
    expected = [PROGRESS_GAIN * (a - b) - STEP_PENALTY for a, b in itertools.pairwise(lefts)]
    assert rewards[:-1] == pytest.approx(expected)
    # inside the recess the route lengthens (its way out is behind): less than on the way
    # there, and less than the thesis's straight-line progress (4.8 a step) would pay
    assert rewards[-2] < rewards[0] - 0.5 and rewards[-2] < 4.8 - 0.5
    env.close()


def _layout(u):
    from actors.sim.planner import env_obstacles

    return env_obstacles(u), u.goal


def test_the_route_reward_refuses_a_validation_seed():
    env = _wrapped("random")
    with pytest.raises(PrivilegedError, match="never a validation seed"):
        env.reset(seed=1_000_000_000)
    env.close()


def test_an_actor_on_the_route_reward_needs_uavnav_and_training_seeds(pair):
    _, session = pair
    with pytest.raises(ActorSetupError, match="never a validation seed"):
        Actor(ActorConfig(run="rr", reward="route", seed=2_000_000_000), session)
    with pytest.raises(ActorSetupError, match="oda/UavNav-v0"):
        Actor(ActorConfig(run="rr", env_id="CartPole-v1", reward="route"), session)
    with pytest.raises(ActorSetupError, match="reward must be one of"):
        Actor(ActorConfig(run="rr", reward="geodesic"), session)


def test_oda_up_gives_the_route_reward_to_students_and_teachers_alike():
    cfg = UpConfig(run="r", teachers=1, teacher="planner", reward="route")
    for cmd in (actors_command(cfg, "tcp/127.0.0.1:1"), teachers_command(cfg, "tcp/127.0.0.1:1")):
        assert cmd[cmd.index("--reward") + 1] == "route"


@pytest.mark.slow
def test_a_teachers_chunks_carry_the_route_reward_over_zenoh(pair):
    _, got, actor = run_actor(pair, teacher="planner", reward="route", seed=3, max_episodes=1)
    assert isinstance(actor.env, RouteProgressReward)
    records = [r for c in got.chunks for r in zip(c.first, c.actions, c.rewards, strict=True)]
    assert records[0][0] and not any(f for f, _, _ in records[1:])
    # the same seed and actions flown here, on the wrapped env, pay the same rewards
    env = _wrapped("train")
    env.reset(seed=3)
    replay = [env.step(int(a))[1] for _, a, _ in records[1:]]
    assert [float(r) for _, _, r in records[1:]] == pytest.approx(replay, abs=1e-4)
    assert got.episodes[0].event == "goal" and replay[-1] == 1000.0
    env.close()


def test_oda_up_names_a_bad_reward_and_a_route_reward_on_another_env():
    from typer.testing import CliRunner

    from common.app.cli import app

    bad = CliRunner().invoke(app, ["up", "--reward", "geodesic"])
    assert bad.exit_code == 2 and "geodesic" in bad.output
    other = CliRunner().invoke(app, ["up", "--env", "CartPole-v1", "--reward", "route"])
    assert other.exit_code == 2 and "CartPole-v1" in other.output
