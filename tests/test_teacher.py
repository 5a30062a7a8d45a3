"""Teachers and the training shield (actors/teacher.py): the schedule and the penalty on
hand-computed numbers, teacher actors' chunks marked demo through a real Zenoh session on
loopback (real PyBullet), and that no evaluation flight touches privileged information."""

from __future__ import annotations

import threading

import numpy as np
import pytest
import torch
from test_shield import floor_only, obs_of, wall
from typer.testing import CliRunner
from waiting import wait_until

from actors.actor import Actor, ActorConfig
from actors.avoid.guide import GuidedPolicy
from actors.avoid.shield import ShieldedPolicy
from actors.eval.flights import EvalConfig, evaluate_cell, make_eval_env
from actors.eval.targets import resolve_target
from actors.policies import PolicyError
from actors.sim.planner import LayoutPlanner, Obstacles
from actors.sim.scenes import Layout
from actors.sim.world import World
from actors.teacher import (
    PlannerTeacher,
    PrivilegedError,
    TrainingShield,
    TrainingShieldConfig,
    check_training_seed,
    penalised,
    shield_probability,
    teacher_flight,
)
from common import keys, wire
from common.app.cli import app

torch.set_num_threads(1)
RUN = "t-teacher"
STRAIGHT = 2


# ---------------------------------------------------------------- schedule and penalty


def test_the_shield_is_annealed_linearly_from_one_to_zero_on_the_learners_step():
    assert shield_probability(0, 20_000) == 1.0
    assert shield_probability(5_000, 20_000) == pytest.approx(0.75)
    assert shield_probability(15_000, 20_000) == pytest.approx(0.25)
    assert shield_probability(20_000, 20_000) == 0.0
    assert shield_probability(50_000, 20_000) == 0.0  # stays off


def test_a_vetoed_step_is_stored_with_the_penalty_off_its_reward():
    assert penalised(3.2, True, 10.0) == pytest.approx(-6.8)
    assert penalised(3.2, False, 10.0) == pytest.approx(3.2)
    assert penalised(-100.0, True, 10.0) == pytest.approx(-110.0)


def test_episodes_are_shielded_with_the_annealed_probability():
    shield = TrainingShield(TrainingShieldConfig(anneal_steps=1000), lambda b: None, np.random.default_rng(0))  # fmt: skip
    assert all(shield.start_episode(0) for _ in range(50))  # p = 1
    assert not any(shield.start_episode(1000) for _ in range(50))  # p = 0
    shielded = sum(shield.start_episode(500) for _ in range(2000))  # p = 0.5
    assert shielded / 2000 == pytest.approx(0.5, abs=0.04)
    assert shield.snapshot()["shield/p"] == 0.5


def test_the_training_shield_vetoes_an_unsafe_proposal_and_counts_it():
    shield = TrainingShield(TrainingShieldConfig(), lambda b: None, np.random.default_rng(0))
    assert shield.start_episode(0)
    action, vetoed = shield.filter(obs_of(floor_only()), STRAIGHT)  # nothing in view
    assert (action, vetoed) == (STRAIGHT, False)
    shield.start_episode(0)
    action, vetoed = shield.filter(obs_of(wall(1.2)), STRAIGHT)  # a wall 1.2 m ahead
    assert vetoed and action != STRAIGHT
    assert shield.snapshot()["shield/vetoes"] == 1 == shield.snapshot()["shield/episode_vetoes"]
    shield.start_episode(10**9)  # annealed off: the proposal flies as it is
    assert shield.filter(obs_of(wall(1.2)), STRAIGHT) == (STRAIGHT, False)


# ---------------------------------------------------------------- actors on a real session


class Receiver:
    """A real subscriber that decodes and acks chunks and keeps the episode summaries."""

    def __init__(self, session) -> None:
        self.session, self.chunks, self.episodes = session, [], []
        self.lock = threading.Lock()
        self.subs = [
            session.declare_subscriber(keys.exp_all(RUN), self._on_exp),
            session.declare_subscriber(keys.episodes_all(RUN), self._on_episode),
        ]

    def _on_exp(self, sample) -> None:
        c = wire.decode(sample.payload.to_bytes(), wire.ExpChunk)
        with self.lock:
            self.chunks.append(c)
        self.session.put(keys.ack(RUN, c.actor), wire.encode(wire.Ack(c.actor, c.seq)))

    def _on_episode(self, sample) -> None:
        self.episodes.append(wire.decode(sample.payload.to_bytes(), wire.Episode))

    def close(self) -> None:
        for s in self.subs:
            s.undeclare()


def run_actor(pair, **cfg) -> tuple[dict, Receiver, Actor]:
    learner, actor_session = pair
    receiver = Receiver(learner)
    actor = Actor(ActorConfig(run=RUN, chunk_steps=16, **cfg), actor_session)
    assert wait_until(lambda: actor.sender._pub.matching_status.matching)
    result = {}
    t = threading.Thread(target=lambda: result.update(actor.run()))
    t.start()
    t.join(120)
    assert not t.is_alive()
    assert wait_until(lambda: len(receiver.episodes) >= result["charts/episodes"], 5)
    receiver.close()
    return result, receiver, actor


@pytest.mark.slow
def test_a_planner_teachers_chunks_are_demonstrations_end_to_end(pair):
    result, got, actor = run_actor(pair, teacher="planner", seed=3, max_episodes=2)
    assert actor.name.startswith("t0-")  # a teacher's name: its episodes are told apart
    assert result["teacher/name"] == "planner" and result["charts/epsilon"] == 0.0
    assert got.chunks and all(c.demo for c in got.chunks)  # decoded from the wire
    assert result["delivery/chunks_acked"] == result["delivery/chunks_submitted"] == len(got.chunks)
    assert [e.event for e in got.episodes] == ["goal", "goal"]  # it sees the true layout
    assert result["charts/success_rate"] == 1.0


@pytest.mark.slow
def test_a_guide_teacher_without_weights_flies_apf_under_the_guide_and_its_chunks_are_demos(pair):
    result, got, _ = run_actor(pair, teacher="guide", seed=4, max_env_steps=24)
    assert result["teacher/name"] == "guide" and result["teacher/base"] == "apf"
    assert got.chunks and all(c.demo for c in got.chunks)


@pytest.mark.slow
def test_a_student_inside_the_training_shield_stores_penalised_vetoes_and_no_demos(pair):
    result, got, _ = run_actor(
        pair, train_shield=True, seed=5, max_episodes=2, shield=TrainingShieldConfig(veto_penalty=7.0)
    )  # fmt: skip
    assert not any(c.demo for c in got.chunks)
    vetoes = result["shield/vetoes"]
    assert vetoes > 0 and result["shield/episodes"] == 2  # p = 1 before any weights
    stored = sum(float(c.rewards[~c.first].sum()) for c in got.chunks)
    env_return = sum(e.return_ for e in got.episodes)  # the summaries keep the env's reward
    assert stored == pytest.approx(env_return - 7.0 * vetoes, abs=1e-3)


def test_teachers_and_the_training_shield_are_for_uavnav_students_only(pair):
    from actors.actor import ActorSetupError

    _, session = pair
    with pytest.raises(ActorSetupError, match="oda/UavNav-v0"):
        Actor(ActorConfig(run=RUN, env_id="CartPole-v1", teacher="guide"), session)
    with pytest.raises(ActorSetupError, match="drop --train-shield"):
        Actor(ActorConfig(run=RUN, teacher="planner", train_shield=True), session)
    with pytest.raises(ActorSetupError, match="never a validation seed"):
        Actor(ActorConfig(run=RUN, teacher="planner", seed=1_000_000_000), session)


# ---------------------------------------------------------------- no privileged evaluation


def test_evaluation_cannot_name_the_planner():
    with pytest.raises(PolicyError, match="'planner' is neither a baseline"):
        resolve_target("planner")
    help_text = CliRunner().invoke(app, ["eval", "--help"]).output.lower()
    assert "planner" not in help_text and "teacher" not in help_text
    result = CliRunner().invoke(app, ["eval", "planner", "--flights", "1"])
    assert result.exit_code == 2 and "planner" in result.output


def test_the_planner_refuses_validation_and_held_out_seeds():
    check_training_seed(None)
    check_training_seed(999_999_999)
    check_training_seed(1_500_000_007, measuring=True)  # tuning seeds, to measure it
    for seed in (1_000_000_000, 1_500_000_007, 2_000_000_000):
        with pytest.raises(PrivilegedError, match="never a validation seed"):
            check_training_seed(seed)
    with pytest.raises(PrivilegedError):
        check_training_seed(2_000_000_000, measuring=True)  # held out: never


@pytest.mark.slow
def test_an_evaluation_flight_cannot_fly_the_planner(tmp_path):
    env = make_eval_env("random", EvalConfig())
    try:
        with pytest.raises(PrivilegedError, match="never a validation seed"):
            evaluate_cell(make_eval_env, PlannerTeacher(env), "random", EvalConfig(flights=1))
    finally:
        env.close()


class Recording:
    """A policy that records what an evaluation flight hands it."""

    name = "recording"

    def __init__(self) -> None:
        self.seen: list[dict] = []

    def reset(self, seed: int) -> None:
        pass

    def act(self, obs) -> int:
        self.seen.append(obs)
        return STRAIGHT

    def q_values(self, batch):
        return None


PRIVILEGED = (World, Layout, Obstacles, LayoutPlanner, PlannerTeacher)


def reachable(root, depth: int = 6) -> list:
    """Every object reachable from `root` through attributes and containers (bounded)."""
    seen, out, todo = set(), [], [(root, 0)]
    while todo:
        obj, d = todo.pop()
        if id(obj) in seen or d > depth or isinstance(obj, (str, bytes, int, float, np.ndarray)):
            continue
        seen.add(id(obj))
        out.append(obj)
        if isinstance(obj, dict):
            todo += [(v, d + 1) for v in obj.values()]
        elif isinstance(obj, (list, tuple, set)):
            todo += [(v, d + 1) for v in obj]
        elif hasattr(obj, "__dict__"):
            todo += [(v, d + 1) for v in vars(obj).values()]
    return out


@pytest.mark.slow
def test_an_evaluation_flights_policies_get_only_the_observation():
    import gymnasium as gym

    inner = Recording()
    layers = ShieldedPolicy(GuidedPolicy(inner))
    cfg = EvalConfig(flights=2, max_steps=15)
    evaluate_cell(make_eval_env, layers, "random", cfg)
    assert len(inner.seen) > 10
    for obs in inner.seen:
        assert set(obs) == {"depth", "goal"}
        assert obs["depth"].shape == (4, 120, 160) and obs["depth"].dtype == np.uint8
        assert obs["goal"].shape == (4,) and obs["goal"].dtype == np.float32
    found = [o for o in reachable(layers) if isinstance(o, (gym.Env, *PRIVILEGED))]
    assert found == []  # nothing of the simulator is reachable from the layers


@pytest.mark.slow
def test_the_planner_teacher_flies_a_training_episode_on_the_env():
    import gymnasium as gym

    import actors.sim  # noqa: F401

    env = gym.make("oda/UavNav-v0", scene="train")
    try:
        assert teacher_flight(env, PlannerTeacher(env), seed=11) == "goal"
        with pytest.raises(PrivilegedError):
            teacher_flight(env, PlannerTeacher(env), seed=1_500_000_000)  # not measuring
    finally:
        env.close()


# ---------------------------------------------------------------- oda up


def test_oda_up_starts_teacher_actors_after_the_students_and_shields_the_students(monkeypatch):
    import common.app.run_cli as run_cli
    from common.app.up import actors_command, teachers_command

    got = {}
    monkeypatch.setattr(run_cli, "_run_live", lambda cfg: got.update(cfg=cfg))
    args = ["up", "--actors", "2", "--teachers", "1", "--teacher", "planner", "--train-shield"]
    result = CliRunner().invoke(app, [*args, "--depth", "gt", "--run", "r1"])
    assert result.exit_code == 0, result.output
    cfg = got["cfg"]
    teachers = teachers_command(cfg, "tcp/127.0.0.1:1")
    flag = {teachers[i]: teachers[i + 1] for i in range(3, len(teachers) - 1)}
    assert (flag["--count"], flag["--teacher"], flag["--index"], flag["--of"]) == ("1", "planner", "2", "3")  # fmt: skip
    assert "--train-shield" not in teachers  # a teacher flies its teacher
    assert "--train-shield" in actors_command(cfg, "tcp/127.0.0.1:1")
    bad = CliRunner().invoke(app, ["up", "--teachers", "1", "--teacher", "oracle"])
    assert bad.exit_code == 2 and "oracle" in bad.output
