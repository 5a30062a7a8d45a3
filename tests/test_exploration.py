"""ε for the actors: the thesis's linear schedule (eq. 4.12) and Ape-X's fixed per-actor ε."""

import pytest

from actors.exploration import Exploration, apex_epsilon, linear_epsilon


def test_epsilon_schedule_eq_4_12():
    assert linear_epsilon(0) == 1.0
    assert linear_epsilon(5_000) == pytest.approx(0.55)
    assert linear_epsilon(10_000) == pytest.approx(0.1)
    assert linear_epsilon(50_000) == pytest.approx(0.1)


def test_apex_spreads_epsilon_from_0_4_to_0_4_to_the_8th():
    assert apex_epsilon(0, 1) == 0.4
    assert apex_epsilon(0, 8) == pytest.approx(0.4)
    assert apex_epsilon(7, 8) == pytest.approx(0.4**8)
    assert Exploration(mode="apex", index=7, count=8).epsilon(123) == pytest.approx(0.4**8)
    assert Exploration(decay_steps=100).epsilon(50) == pytest.approx(0.55)


def test_a_retired_learner_epsilon_field_is_set_aside_on_resume():
    from learner.dqn import DQNConfig

    saved = {**DQNConfig(gamma=0.9).to_json(), "eps_start": 1.0, "eps_decay_steps": 7}
    assert DQNConfig.from_saved(saved) == DQNConfig(gamma=0.9)
