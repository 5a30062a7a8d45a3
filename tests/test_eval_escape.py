import math

import numpy as np
import pytest

from actors.avoid.escape import (
    EscapeConfig,
    TemporaryGoalEscape,
    area_extent,
    candidate_goals,
    escape_duration,
    is_trapped,
)

CFG = EscapeConfig(window=8, trap_radius_m=1.5, min_progress_m=1.0)


def _circle(n, radius=1.0, centre=(0.0, 0.0)):
    a = np.linspace(0, 2 * math.pi, n, endpoint=False)
    return np.stack([centre[0] + radius * np.cos(a), centre[1] + radius * np.sin(a)], axis=1)


def test_circling_in_place_is_a_trap():
    assert is_trapped(_circle(8), goal_xy=(0.0, 10.0), cfg=CFG)


def test_short_history_is_not_judged():
    assert not is_trapped(_circle(7), goal_xy=(0.0, 10.0), cfg=CFG)


def test_flying_straight_is_not_a_trap():
    line = np.stack([np.zeros(8), np.arange(8) * 0.5], axis=1)  # 3.5 m forward
    assert not is_trapped(line, goal_xy=(0.0, 10.0), cfg=CFG)


def test_slow_progress_inside_radius_is_still_a_trap_but_enough_progress_is_not():
    creep = np.stack([np.zeros(8), np.linspace(0, 0.9, 8)], axis=1)  # 0.9 m < 1.0 m
    assert is_trapped(creep, goal_xy=(0.0, 10.0), cfg=CFG)
    sidestep = np.stack([np.zeros(8), np.linspace(0, 1.2, 8)], axis=1)  # within 1.5 m, 1.2 m
    assert not is_trapped(sidestep, goal_xy=(0.0, 10.0), cfg=CFG)


def test_candidates_hand_computed():
    # UAV at origin, goal straight up (+y, bearing 90°); extent 1 → L = 2·1 + 2 = 4 m.
    cfg = EscapeConfig(angles_deg=(60.0, 90.0))
    c = candidate_goals((0.0, 0.0), (0.0, 10.0), extent=1.0, cfg=cfg)
    expected = [
        (4 * math.cos(math.radians(150)), 4 * math.sin(math.radians(150))),  # 60° left
        (4 * math.cos(math.radians(30)), 4 * math.sin(math.radians(30))),  # 60° right
        (-4.0, 0.0),  # 90° left: along the perpendicular
        (4.0, 0.0),  # 90° right
    ]
    np.testing.assert_allclose(c, expected, atol=1e-9)
    # every candidate lies 60–90° off the goal bearing, i.e. never behind the perpendicular
    for x, y in c:
        angle = math.degrees(math.acos(y / math.hypot(x, y)))
        assert 60.0 - 1e-9 <= angle <= 90.0 + 1e-9


def test_duration_scales_with_distance():
    cfg = EscapeConfig(duration_range=(1.5, 1.5), step_m=0.5)
    rng = np.random.default_rng(0)
    assert escape_duration(4.0, cfg, rng) == 12  # 1.5 · 4 m / 0.5 m
    assert escape_duration(8.0, cfg, rng) == 24
    assert area_extent(_circle(8, radius=1.25)) == pytest.approx(1.25)


def _retarget(obs, pose, goal_xy):
    # a retarget that writes the goal's coordinates into the goal vector, to observe it
    return {"goal": np.array([0.0, 0.0, goal_xy[0], goal_xy[1]], dtype=np.float32)}


def test_state_machine_picks_highest_valued_candidate_then_restores():
    cfg = EscapeConfig(window=8, angles_deg=(60.0, 90.0), duration_range=(1.0, 1.0))
    esc = TemporaryGoalEscape(cfg, _retarget)
    esc.reset(np.random.default_rng(1))
    real = {"goal": np.array([0.0, 0.0, 0.0, 10.0], dtype=np.float32)}
    seen_values = []

    def q_values(batch):
        seen_values.append(len(batch))
        q = np.zeros((len(batch), 5))
        q[3, 2] = 5.0  # the policy likes candidate 3: 90° right, (x+4, y)
        return q

    outs = []
    for x, y in _circle(8, radius=0.0):  # hovering on the spot at the origin
        outs.append(esc.observation(real, (x, y, 0.0), (0.0, 10.0), q_values))
    assert all(o is real for o in outs[:7])  # not judged before the window is full
    assert esc.active and esc.escapes == 1 and seen_values == [4]
    # hover extent 0 → L = 2 m, to (2, 0); T = 1.0 · 2 m / 0.5 m = 4 decisions
    np.testing.assert_allclose(outs[7]["goal"][2:], [2.0, 0.0])
    for _ in range(3):
        o = esc.observation(real, (0.0, 0.0, 0.0), (0.0, 10.0), q_values)
        np.testing.assert_allclose(o["goal"][2:], [2.0, 0.0])
    assert esc.observation(real, (0.0, 0.0, 0.0), (0.0, 10.0), q_values) is real
    assert not esc.active


def test_without_action_values_a_seeded_random_candidate_is_used():
    cfg = EscapeConfig(window=4)
    picks = []
    for _ in range(2):
        esc = TemporaryGoalEscape(cfg, _retarget)
        esc.reset(np.random.default_rng(7))
        real = {"goal": np.zeros(4, dtype=np.float32)}
        for _ in range(4):
            o = esc.observation(real, (0.0, 0.0, 0.0), (0.0, 10.0), lambda batch: None)
        picks.append(tuple(o["goal"][2:]))
    assert picks[0] == picks[1]  # same seed, same choice: flights are reproducible


def test_perpendicular_reading_offsets_hand_computed():
    from actors.avoid.escape import candidate_offsets_deg

    # φ = 60° from the left perpendicular (+90°): towards the goal +30°, away +150°
    cfg = EscapeConfig(angles_deg=(60.0, 90.0), reading="perpendicular")
    assert candidate_offsets_deg(cfg) == [30.0, 150.0, -30.0, -150.0, 0.0, 180.0]
    c = candidate_goals((0.0, 0.0), (10.0, 0.0), extent=0.0, cfg=cfg)  # L = 2 m, goal at +x
    np.testing.assert_allclose(c[5], [-2.0, 0.0], atol=1e-9)  # straight back, out of a recess
    np.testing.assert_allclose(c[1], [2 * math.cos(math.radians(150)), 1.0], atol=1e-9)
    with pytest.raises(ValueError, match="sideways"):
        candidate_offsets_deg(EscapeConfig(reading="sideways"))
