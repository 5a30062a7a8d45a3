"""`oda imitate` end to end on real PyBullet and real cloning, at a tiny size: the
planner's file, the first clone, a DAgger round flown by it and labelled by the planner,
the clone of both; a second run keeps every step; seeds are checked before anything."""

from __future__ import annotations

import json

from typer.testing import CliRunner

from common.app.cli import app
from common.app.imitate import ImitateConfig, plan
from common.demos import read_demos

runner = CliRunner()


def test_the_plan_gives_each_step_its_own_block_of_seeds(tmp_path):
    steps = plan(ImitateConfig(tmp_path, flights=10, rounds=2, round_flights=4, seed_base=100,
                               td=("double",)))  # fmt: skip
    assert [(s.kind, s.out.name, s.seed_base, s.flights) for s in steps] == [
        ("record", "planner.safetensors", 100, 10),
        ("clone", "clone-0.safetensors", 0, 0),
        ("record", "dagger-1.safetensors", 110, 4),
        ("clone", "clone-1.safetensors", 0, 0),
        ("record", "dagger-2.safetensors", 114, 4),
        ("clone", "clone-2.safetensors", 0, 0),
        ("td", "td-double.safetensors", 0, 0),
    ]
    assert steps[2].flown_by.name == "clone-0.safetensors"
    assert [p.name for p in steps[5].inputs] == [
        "planner.safetensors", "dagger-1.safetensors", "dagger-2.safetensors"
    ]  # fmt: skip
    assert steps[6].inputs == steps[5].inputs and steps[6].algo == "double"


def test_imitate_runs_a_dagger_round_and_resumes_by_keeping_what_is_done(tmp_path):
    out = tmp_path / "im"
    args = ["imitate", str(out), "--flights", "3", "--rounds", "1", "--round-flights", "2",
            "--epochs", "1", "--val-flights", "1", "--seed-base", "40"]  # fmt: skip
    res = runner.invoke(app, args)
    assert res.exit_code == 0, res.output
    planner, dagger = (
        read_demos(out / "planner.safetensors"),
        read_demos(out / "dagger-1.safetensors"),
    )
    assert planner.meta["seeds"] == "40..42" and "flown_by" not in planner.meta
    assert dagger.meta["seeds"] == "43..44" and dagger.meta["flown_by"] == "dqn"
    assert "expert" in dagger.arrays  # the planner's labels of the student's states
    side = json.loads((out / "clone-1.json").read_text())
    assert side["demos"] == [str(out / "planner.safetensors"), str(out / "dagger-1.safetensors")]
    assert side["transitions"] == planner.transitions + dagger.transitions
    assert f"policy: {out / 'clone-1.safetensors'}" in res.output
    summary = json.loads((out / "imitate.json").read_text())
    assert [s["file"] for s in summary["steps"]][-1] == str(out / "clone-1.safetensors")
    stamp = (out / "clone-1.safetensors").stat().st_mtime_ns
    again = runner.invoke(app, args)
    assert again.exit_code == 0, again.output
    assert again.output.count("kept") == 4  # nothing flown or cloned twice
    assert (out / "clone-1.safetensors").stat().st_mtime_ns == stamp


def test_imitate_with_memory_records_it_and_its_clones_and_students_have_it(tmp_path):
    """--memory 16: every file's vectors carry the 16 sectors, the round's student (a
    clone with memory) flies with it, and the final clone's net config has it."""
    from actors.policies import load_qnet_policy

    out = tmp_path / "im"
    res = runner.invoke(app, ["imitate", str(out), "--flights", "3", "--rounds", "1",
                              "--round-flights", "1", "--epochs", "1", "--val-flights", "1",
                              "--seed-base", "60", "--memory", "16",
                              "--td", "dqn", "--td-updates", "2"])  # fmt: skip
    assert res.exit_code == 0, res.output
    for name in ("planner", "dagger-1"):
        demos = read_demos(out / f"{name}.safetensors")
        assert demos.meta["memory"] == "16" and demos.arrays["vecs"].shape[1] == 4 + 16
    for name in ("clone-1", "td-dqn"):
        assert load_qnet_policy(out / f"{name}.safetensors").memory_sectors == 16


def test_imitate_td_trains_each_algorithm_offline_on_every_file(tmp_path):
    """--td dqn,dueling: after the clones, one offline TD run per algorithm on all the
    files, its weights a policy with its own head; kept on a second run."""
    from actors.policies import load_qnet_policy

    out = tmp_path / "im"
    args = ["imitate", str(out), "--flights", "3", "--rounds", "0", "--epochs", "1",
            "--val-flights", "1", "--seed-base", "80", "--td", "dqn, dueling",
            "--td-updates", "3", "--td-weight", "16"]  # fmt: skip
    res = runner.invoke(app, args)
    assert res.exit_code == 0, res.output
    records = len(read_demos(out / "planner.safetensors"))
    for algo, dueling in (("dqn", False), ("dueling", True)):
        side = json.loads((out / f"td-{algo}.json").read_text())
        assert side["records"] == records and side["updates"] == 3
        assert side["demos"] == [str(out / "planner.safetensors")]
        assert side["dqn"]["algo"] == algo and side["dqn"]["demo_weight"] == 16.0
        assert side["dqn"]["demo_loss"] == "ce" and side["dqn"]["n_step"] == 3
        policy = load_qnet_policy(out / f"td-{algo}.safetensors")
        assert policy.net.net_config.dueling is dueling and policy.name == algo
        assert f"{algo}: {out / f'td-{algo}.safetensors'}" in res.output
    again = runner.invoke(app, args)
    assert again.exit_code == 0 and again.output.count("kept") == 4, again.output


def test_imitate_refuses_evaluation_seeds_and_unknown_depth(tmp_path):
    res = runner.invoke(app, ["imitate", str(tmp_path), "--seed-base", "999999000"])
    assert res.exit_code != 0 and "training seeds only" in " ".join(res.output.split())
    res = runner.invoke(app, ["imitate", str(tmp_path), "--depth", "lidar"])
    assert res.exit_code != 0 and "gt or svc" in res.output
    for bad, why in (("dqn,sarsa", "unknown sarsa"), ("dqn,dqn", "named twice")):
        res = runner.invoke(app, ["imitate", str(tmp_path), "--td", bad], env={"COLUMNS": "300"})
        assert res.exit_code != 0 and why in res.output
    assert not any(tmp_path.iterdir())  # nothing written
    res = runner.invoke(app, ["imitate", str(tmp_path / "few"), "--flights", "1", "--rounds", "0",
                              "--seed-base", "40"], env={"COLUMNS": "300"})  # fmt: skip
    assert res.exit_code != 0 and "fewer than a batch of 64: give more --flights" in res.output


def test_imitate_with_the_depth_service_records_and_clones_its_frames(tmp_path):
    import numpy as np
    from depthsvc_support import loopback_sessions
    from test_demo_files import ConstantDepth

    from common.depth_codec import quantize
    from depthsvc.service import DepthService, ServiceConfig

    out = tmp_path / "svc"
    with (
        loopback_sessions(1) as (endpoint, (svc_session,)),
        DepthService(svc_session, ConstantDepth(), ServiceConfig(run="im")),
    ):
        res = runner.invoke(app, ["imitate", str(out), "--flights", "3", "--rounds", "1",
                                  "--round-flights", "1", "--epochs", "1", "--val-flights", "1",
                                  "--seed-base", "7", "--depth", "svc", "--run", "im",
                                  "--connect", endpoint])  # fmt: skip
        assert res.exit_code == 0, res.output
    for name in ("planner", "dagger-1"):
        demos = read_demos(out / f"{name}.safetensors")
        assert demos.meta["depth"] == "svc"
        assert np.all(demos.arrays["frames"] == quantize(np.array([3.0]))[0])  # the service's
    assert "--depth svc" in res.output and (out / "clone-1.safetensors").is_file()
