"""An actor's command line is derived from its config (actors/argv.py): every field that
has a flag goes through `oda actor`'s own parser and comes back unchanged; `--count N`
children and `oda up`'s actors get theirs the same way."""

from __future__ import annotations

import dataclasses
import re
import tempfile
from pathlib import Path

import pytest
from typer.testing import CliRunner

import actors.spawn
from actors.actor import ActorConfig
from actors.argv import NO_FLAG, ActorProcess, actor_argv, actor_command
from actors.exploration import Exploration
from actors.spawn import child_config
from actors.teacher import TrainingShieldConfig
from common import signing
from common.app.cli import app
from common.app.up import UpConfig, actors_command, teachers_command
from common.zenoh_setup import ZenohOptions

ACTOR = ("python", "-m", "common.app.cli", "actor")


def _parse(cmd: list[str], monkeypatch) -> tuple[ActorConfig, ActorProcess, int]:
    """What `oda actor` would run for `cmd` (its parser, its checks; nothing started)."""
    seen = []
    monkeypatch.setattr(
        actors.spawn, "run_actors", lambda *a: seen.append(a[:3]) or 0
    )  # not the policy
    assert cmd[1:4] == list(ACTOR[1:]), cmd
    result = CliRunner().invoke(app, cmd[3:])
    assert result.exit_code == 0 and len(seen) == 1, result.output
    return seen[0]


def _config(index: int, count: int, **kw) -> ActorConfig:
    explore = Exploration(mode="apex", start=0.9, end=0.05, decay_steps=1234, index=index, count=count)  # fmt: skip
    return ActorConfig(
        run="r2", index=index, count=count, depth="svc", depth_outage_s=7.25,
        exploration=explore, chunk_steps=16, window=3, backlog=40, seed=77,
        max_env_steps=900, max_episodes=12, teacher_base="qnet", teacher_epsilon=0.05,
        shield=TrainingShieldConfig(anneal_steps=777, veto_penalty=2.5), **kw,
    )  # fmt: skip


KEY_DIR = Path(tempfile.mkdtemp(prefix="oda-argv-"))  # a real key: the CLI reads it
PUBLIC_KEY = str(signing.run_key(KEY_DIR)[1])

CONFIGS = {  # between them, every field with a flag off its default
    "student": _config(
        3, 7, name="s9", env_id="CartPole-v1", scene="random", envs=3, weights_key=PUBLIC_KEY
    ),
    "shielded": _config(
        0,
        2,
        scene="crowded",
        train_shield=True,
        depth_jpeg_quality=0,
        memory=16,
        dagger_every=3,
        reward="route",
    ),
    "teacher": _config(5, 9, name="t-x", teacher="planner", exp_png=False),
}


@pytest.fixture
def process(tmp_path) -> ActorProcess:
    zenoh_file = tmp_path / "zenoh.json5"
    zenoh_file.write_text("{}")
    zenoh = ZenohOptions(
        config_file=zenoh_file, connect=("tcp/127.0.0.1:7001", "tcp/127.0.0.1:7002"),
        listen=("tcp/127.0.0.1:7003",), mode="client", connect_timeout_s=4.5,
    )  # fmt: skip
    return ActorProcess(zenoh, torch_threads=3)


def test_the_configs_leave_no_flagged_field_at_its_default():
    default = ActorConfig()
    for f in dataclasses.fields(ActorConfig):
        if f.name not in NO_FLAG:
            assert any(getattr(c, f.name) != getattr(default, f.name) for c in CONFIGS.values()), f
    for sub, obj in (("exploration", default.exploration), ("shield", default.shield)):
        for f in dataclasses.fields(obj):
            values = {getattr(getattr(c, sub), f.name) for c in CONFIGS.values()}
            assert getattr(obj, f.name) not in values or f.name in ("index", "count"), (sub, f)


@pytest.mark.parametrize("which", list(CONFIGS))
def test_config_to_argv_and_back_is_the_same_config(which, process, monkeypatch):
    cfg = CONFIGS[which]
    count = 1 if cfg.name else 2
    got_cfg, got_process, got_count = _parse(actor_command(cfg, process, count), monkeypatch)
    assert (got_cfg, got_process, got_count) == (cfg, process, count)


def test_a_field_without_a_flag_is_refused_off_its_default():
    with pytest.raises(ValueError, match="drain_s"):
        actor_argv(dataclasses.replace(ActorConfig(), drain_s=9.0))
    with pytest.raises(ValueError, match="exploration index"):
        actor_argv(ActorConfig(index=2, count=3))  # its Exploration says 0 of 1


def test_count_children_get_index_of_name_and_seed_from_the_parents_config(monkeypatch):
    parent = _config(4, 10, env_id="CartPole-v1")
    for i in range(3):
        child = child_config(parent, i)
        cmd = actor_command(child, ActorProcess())
        flag = {cmd[k]: cmd[k + 1] for k in range(4, len(cmd) - 1)}
        assert (flag["--count"], flag["--index"], flag["--of"]) == ("1", str(4 + i), "10")
        assert flag["--seed"] == str(77 + 1000 * i) and re.fullmatch(r"a\d-[0-9a-f]{4}", child.name)
        got, _, _ = _parse(cmd, monkeypatch)
        assert got == child and got.exploration.index == 4 + i
    assert child_config(CONFIGS["teacher"], 1).name.startswith("t6-")


def test_up_builds_its_actor_commands_from_a_config(monkeypatch, tmp_path):
    cfg = UpConfig(
        run="u", actors=3, teachers=2, teacher="guide", env="oda/UavNav-v0", scene="crowded",
        depth="svc", eps_decay_steps=555, train_shield=True, actor_args=("--window=5",),
        runs_dir=tmp_path,
    )  # fmt: skip
    _, public = signing.run_key(cfg.run_dir)  # what run_up makes before it starts them
    ep = "tcp/127.0.0.1:7100"
    students, process, count = _parse(actors_command(cfg, ep), monkeypatch)
    assert count == 3 and (students.index, students.count, students.window) == (0, 3, 5)
    assert (students.scene, students.depth, students.train_shield) == ("crowded", "svc", True)
    assert students.exploration.decay_steps == 555 and students.teacher == "none"
    assert process.zenoh.connect == (ep,) and process.torch_threads == 1
    assert students.weights_key == str(public)  # they load only what the run's key signed
    teachers, _, count = _parse(teachers_command(cfg, ep), monkeypatch)
    assert count == 2 and (teachers.index, teachers.count, teachers.teacher) == (3, 5, "guide")
    assert not teachers.train_shield and teachers.exploration.decay_steps == 555


def test_up_passes_envs_to_its_students_only(monkeypatch, tmp_path):
    cfg = UpConfig(run="u", actors=2, teachers=1, envs=4, runs_dir=tmp_path)
    signing.run_key(cfg.run_dir)
    ep = "tcp/127.0.0.1:7100"
    students, _, count = _parse(actors_command(cfg, ep), monkeypatch)
    assert (count, students.envs) == (2, 4)
    teachers, _, _ = _parse(teachers_command(cfg, ep), monkeypatch)
    assert teachers.envs == 1
