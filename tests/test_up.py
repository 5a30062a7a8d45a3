"""`oda metrics` and the pieces of `oda up` that need no processes: the progress row, the
metrics table, bad options, and `run_up` when a child process dies. (The end-to-end
`oda up` is in test_pipeline.py.)"""

from __future__ import annotations

import json
import sys

import pytest
from rich.console import Console
from typer.testing import CliRunner

from common import wire
from common import zenoh_setup as zs
from common.app.cli import app
from common.app.progress import (
    EpisodeTally,
    fmt,
    metrics_table,
    progress_table,
    status_line,
    summarize,
)
from common.app.up import UpConfig, actors_command, learner_command, run_up
from common.metrics import ComponentMetrics, collect_metrics, serve_metrics
from common.restarts import RestartPolicy
from depthsvc.service_stats import ServiceStats

runner = CliRunner()


def test_summarize_adds_actor_rates_and_reads_the_learner():
    tally = EpisodeTally()
    for ret, ok in [(10.0, True), (-100.0, False), (700.0, True), (-2.0, False)]:
        tally.add(ret, ok)
    comps = [
        ComponentMetrics(
            "actor",
            "a0",
            {"perf/env_steps_per_s": 40.0, "charts/env_steps": 100, "charts/epsilon": 0.5},
        ),
        ComponentMetrics(
            "actor",
            "a1",
            {"perf/env_steps_per_s": 60.0, "charts/env_steps": 300, "charts/epsilon": 0.3},
        ),
        ComponentMetrics(
            "learner",
            "main",
            {"perf/updates_per_s": 12.5, "replay/fill": 0.25, "policy_version": 7},
        ),
    ]
    row = summarize(comps, tally)
    assert row["charts/episodes"] == 4 and row["charts/success_rate"] == 0.5
    assert row["charts/episodic_return"] == (10 - 100 + 700 - 2) / 4
    assert row["perf/env_steps_per_s"] == 100.0 and row["charts/env_steps"] == 400
    assert row["charts/epsilon"] == 0.4 and row["actors"] == 2
    assert (row["perf/updates_per_s"], row["replay/fill"], row["policy_version"]) == (12.5, 0.25, 7)


def _replica_stats(sizes: list[int], queue_ms: float, infer_ms: float) -> ServiceStats:
    stats = ServiceStats()
    for n in sizes:
        for _ in range(n):
            stats.request_arrived()
        stats.batch_done([queue_ms] * n, infer_ms)
    return stats


def test_summarize_reads_the_depth_service_replicas_over_zenoh():
    """Two replicas' real ServiceStats on their metrics queryables: batches of 2 and 4
    (mean 3) and one of 6 → (3·2 + 6·1) / 3 = 4 frames per batch; p99 = the worst
    replica's queue + forward = 3 + 30 = 33 ms (constant samples: p99 = the value)."""
    a, b = _replica_stats([2, 4], 5.0, 20.0), _replica_stats([6], 3.0, 30.0)
    port = zs.free_port()
    with (
        zs.open_session(zs.ZenohOptions(listen=(zs.loopback(port),))) as s,
        serve_metrics(s, "d", "depthsvc", "r0", lambda: a.snapshot(0)),
        serve_metrics(s, "d", "depthsvc", "r1", lambda: b.snapshot(0)),
    ):
        comps = collect_metrics(s, "d", timeout_s=1.0)
    row = summarize(comps, EpisodeTally())
    assert row["depthsvc/replicas"] == 2 and row["depthsvc/batch_size_mean"] == 4.0
    assert row["depthsvc/p99_ms"] == 33.0
    rates = [c.values["depthsvc/requests_per_s"] for c in comps]
    assert len(rates) == 2 and row["depthsvc/requests_per_s"] == sum(rates) > 0
    assert summarize([], EpisodeTally())["depthsvc/replicas"] == 0


def test_progress_table_fits_80_columns_and_shows_the_depth_service_only_when_it_runs():
    row = {"charts/episodes": 12345, "charts/success_rate": 0.55, "actors": 4}
    row |= {"charts/episodic_return": -123.4}
    row |= {"perf/env_steps_per_s": 123.4, "perf/updates_per_s": 45.6, "replay/fill": 0.99}
    row |= {"policy_version": 12345, "charts/epsilon": 0.123, "losses/td_loss": 0.0123}
    svc = {"depthsvc/replicas": 2, "depthsvc/requests_per_s": 140.2}
    svc |= {"depthsvc/batch_size_mean": 3.5}
    texts = []
    for r in (row | {"depthsvc/replicas": 0}, row | svc | {"depthsvc/p99_ms": 33.0}):
        console = Console(width=80, record=True)
        console.print(progress_table(r, "run"))
        texts.append(console.export_text())
    for text in texts:
        assert max(len(line.rstrip()) for line in text.splitlines()) <= 80
        assert " loss" in text and "0.0123" in text  # the last column is not cut off
    assert "requests/s" not in texts[0]
    svc_line = texts[1].splitlines()[-2].split()  # the depth row, above the caption
    assert "requests/s" in texts[1] and svc_line == ["2", "140", "3.5", "33"]


def test_metrics_table_one_column_per_component_nested_counters_flattened():
    comps = [
        ComponentMetrics(
            "actor", "a0", {"delivery/chunks_acked": 3, "weights/rejected": {"bad_version": 2}}
        ),
        ComponentMetrics(
            "learner", "main", {"losses/td_loss": 0.01234, "charts/updates": 1500, "env": "e"}
        ),
    ]
    console = Console(width=120, record=True)
    console.print(metrics_table(comps, "t"))
    text = console.export_text()
    assert "actor/a0" in text and "learner/main" in text
    assert "weights/rejected/bad_version" in text and "1,500" in text and "0.0123" in text
    # rows grouped by namespace: identity first, then charts/, losses/, ..., weights/
    rows = [line.split("│")[1].strip() for line in text.splitlines() if line.startswith("│")]
    want = ["env", "charts/updates", "losses/td_loss", "delivery/chunks_acked"]
    want.append("weights/rejected/bad_version")
    assert [r for r in rows if r in want] == want
    assert fmt(None) == "–" and fmt(3090.2) == "3,090" and fmt(0.23) == "0.23"


def test_oda_metrics_prints_every_component():
    port = zs.free_port()
    with (
        zs.open_session(zs.ZenohOptions(listen=(zs.loopback(port),))) as s,
        serve_metrics(s, "m", "learner", "main", lambda: {"charts/updates": 42}),
        serve_metrics(s, "m", "actor", "a7", lambda: {"charts/env_steps": 9}),
    ):
        result = runner.invoke(app, ["metrics", "--run", "m", "--connect", zs.loopback(port)])
    assert result.exit_code == 0, result.output
    assert "learner/main" in result.output and "actor/a7" in result.output
    assert "42" in result.output


def test_oda_metrics_without_a_peer_is_a_clear_error():
    port = zs.free_port()
    result = runner.invoke(
        app, ["metrics", "--connect", zs.loopback(port), "--connect-timeout", "0.5"]
    )
    assert result.exit_code == 2 and f"tcp/127.0.0.1:{port}" in result.output


def test_oda_up_rejects_bad_options_by_name(tmp_path):
    bad_depth = runner.invoke(app, ["up", "--depth", "lidar"])
    assert bad_depth.exit_code == 2 and "lidar" in bad_depth.output
    no_run = runner.invoke(app, ["up", "--resume"])
    assert no_run.exit_code == 2 and "--resume needs --run" in no_run.output
    bad_listen = runner.invoke(app, ["up", "--listen", "0.0.0.0:7447"])
    assert bad_listen.exit_code == 2 and "0.0.0.0:7447" in bad_listen.output
    missing = runner.invoke(app, ["up", "--resume", "--run", "nope", "--runs-dir", str(tmp_path)])
    assert missing.exit_code == 2 and "nope" in missing.output


def test_up_wires_learner_and_actors_to_one_loopback_endpoint():
    cfg = UpConfig(
        run="r", actors=3, env="CartPole-v1", resume=True, learner_args=("--algo=double",),
        extra_listen=("tcp/0.0.0.0:7447",),
    )  # fmt: skip
    ep = "tcp/127.0.0.1:7000"
    learner = learner_command(cfg, ep)
    actors = actors_command(cfg, ep)
    listens = [learner[i + 1] for i, a in enumerate(learner) if a == "--listen"]
    assert listens == [ep, "tcp/0.0.0.0:7447"] and learner[-1] == "--algo=double"
    assert learner[learner.index("--resume") + 1] == "r"
    assert (
        actors[actors.index("--connect") + 1] == ep and actors[actors.index("--count") + 1] == "3"
    )
    assert actors[actors.index("--torch-threads") + 1] == "1"
    # the actor tree restarts its own actors with the run's policy (5 in 10 min by default)
    assert actors[actors.index("--max-restarts") + 1] == "5"
    assert actors[actors.index("--restart-window") + 1] == "10.0"


def _dies_on(marker) -> list[str]:
    """A stand-in depth service: a real process that exits (code 3) once `marker` exists."""
    script = "import pathlib, sys, time\n"
    script += f"while not pathlib.Path({str(marker)!r}).exists(): time.sleep(0.05)\n"
    return [sys.executable, "-c", script + "sys.exit(3)"]


@pytest.mark.slow
def test_up_stops_everything_in_order_when_the_depth_service_dies_for_good(tmp_path):
    """Learner and actor are the real processes (CartPole); the service dies once the actor
    reports and may not restart (--max-restarts 0): up names it and its log, stops the rest
    (the learner checkpoints), fails. (Restarts: test_supervision.py.)"""
    marker = tmp_path / "die"
    cfg = UpConfig(
        run="died", actors=1, minutes=1.5, env="CartPole-v1", runs_dir=tmp_path,
        learner_args=("--min-fill=64", "--capacity=2000"),
        services=(("depthsvc", lambda run, endpoint: _dies_on(marker)),),
        restart=RestartPolicy(max_crashes=0),
    )  # fmt: skip

    def tick(row: dict, _elapsed: float) -> None:
        if row["actors"] >= 1:  # everything runs: now the service goes away
            marker.touch()

    result = run_up(cfg, tick)
    log = tmp_path / "died" / "logs" / "depthsvc.log"
    assert result.failed and result.elapsed_s < 60, result
    assert result.reason == (
        f"depthsvc exited unexpectedly (code 3): more than 0 crashes in 10 min; see {log}"
    )
    assert list(result.exit_codes) == ["actors", "depthsvc", "learner"]  # the stop order
    assert result.exit_codes["depthsvc"] == 3 and result.exit_codes["learner"] == 0
    assert any((tmp_path / "died" / "checkpoints").iterdir())  # written on SIGTERM


def test_oda_up_flies_the_monocular_pipeline_by_default_on_uavnav(monkeypatch):
    import common.app.run_cli as run_cli

    seen = []
    monkeypatch.setattr(run_cli, "_run_live", seen.append)
    assert runner.invoke(app, ["up"]).exit_code == 0
    assert runner.invoke(app, ["up", "--env", "CartPole-v1"]).exit_code == 0
    assert runner.invoke(app, ["up", "--depth", "gt"]).exit_code == 0
    uav, cartpole, gt = seen
    assert uav.depth == "svc" and [name for name, _ in uav.services] == ["depthsvc"]
    assert cartpole.depth == "gt" and cartpole.services == ()
    assert gt.depth == "gt" and gt.services == ()


def test_a_recipe_is_data_and_explicit_flags_win(monkeypatch):
    import common.app.run_cli as run_cli

    seen = []
    monkeypatch.setattr(run_cli, "_run_live", seen.append)
    assert runner.invoke(app, ["up", "--depth", "gt"]).exit_code == 0
    assert runner.invoke(app, ["up", "--depth", "gt", "--recipe", "fast"]).exit_code == 0
    args = ["up", "--depth", "gt", "--recipe", "fast", "--teachers", "0", "--no-train-shield"]
    assert runner.invoke(app, [*args, "--learner-arg=--n-step=5"]).exit_code == 0
    assert runner.invoke(app, ["up", "--depth", "gt", "--recipe", "fast-small"]).exit_code == 0
    thesis, fast, mine, small = seen
    assert small.learner_args == (*fast.learner_args, "--net-input=small")
    assert (small.teachers, small.train_shield) == (fast.teachers, fast.train_shield)
    assert (thesis.learner_args, thesis.teachers, thesis.train_shield) == ((), 0, False)
    assert "--n-step=3" in fast.learner_args and "--per" in fast.learner_args
    assert (fast.teachers, fast.teacher, fast.train_shield) == (1, "planner", True)
    assert mine.learner_args[-1] == "--n-step=5"  # after the recipe's --n-step=3: it wins
    assert (mine.teachers, mine.train_shield) == (0, False)
    bad = runner.invoke(app, ["up", "--recipe", "magic"])
    assert bad.exit_code == 2 and "--recipe" in bad.output


def test_oda_metrics_finds_a_local_run_through_its_up_json(tmp_path):
    """`oda metrics --run R` without --connect reads the endpoint `oda up` wrote."""
    port = zs.free_port()
    (tmp_path / "r9").mkdir()
    (tmp_path / "r9" / "up.json").write_text(json.dumps({"endpoint": zs.loopback(port)}))
    with (
        zs.open_session(zs.ZenohOptions(listen=(zs.loopback(port),))) as s,
        serve_metrics(s, "r9", "learner", "main", lambda: {"charts/updates": 4242}),
    ):
        result = runner.invoke(app, ["metrics", "--run", "r9", "--runs-dir", str(tmp_path)])
    assert result.exit_code == 0, result.output
    assert "learner/main" in result.output and "4,242" in result.output


def test_status_line_is_one_plain_line_of_the_progress_row():
    row = {"charts/episodes": 340, "charts/success_rate": 0.41}
    row |= {"perf/env_steps_per_s": 123.4, "replay/fill": 0.5}
    line = status_line(row, 738.0)
    assert line.startswith("[12.3 min] episodes 340 · success 41% · ")
    assert "steps/s 123 · " in line and "replay 50%" in line and "loss –" in line
    assert "\n" not in line and "requests/s" not in line
    assert "requests/s 140" in status_line(
        row | {"depthsvc/replicas": 1, "depthsvc/requests_per_s": 140.2}, 0
    )


def test_episode_log_lines_carry_cleanrl_names_beside_the_wire_fields():
    from common import metric_names as names

    ep = wire.Episode("a1", 3, 12.5, 40, "goal", True, 2, 0.1, "train", 400)
    line = names.episode_log_line(ep.as_json())
    assert line["charts/episodic_return"] == line["return"] == 12.5
    assert line["charts/episodic_length"] == line["length"] == 40
    assert wire.Episode.from_wire(line) == ep  # the wire fields are all still there
    assert names.by("rejected", {"b": 1, "a": 2}) == {"rejected/a": 2, "rejected/b": 1}
    assert names.group_of("perf/update_ms") == "perf" and names.group_of("env") == ""


def test_the_live_tally_and_the_reward_curve_leave_teacher_flights_out(pair, tmp_path):
    from waiting import wait_for

    from common import keys
    from common.app.up import EpisodeLog
    from common.plots import read_episode_log

    learner_side, actor_side = pair
    log = EpisodeLog(learner_side, "t-demo", tmp_path / "episodes.jsonl")
    student = wire.Episode("a0", 0, 10.0, 40, "goal", True, 2, 0.1, "train", 40)
    teacher = wire.Episode("t1", 0, 90.0, 30, "goal", True, 2, 0.0, "train", 30, demo=True)
    assert wire.Episode.from_wire(teacher.to_wire()).demo
    assert "demo" not in student.to_wire()  # absent on the wire: today's messages unchanged
    pubs = {n: actor_side.declare_publisher(keys.episodes("t-demo", n)) for n in ("a0", "t1")}
    wait_for(lambda: all(p.matching_status.matching for p in pubs.values()), 10, "subscriber")
    for ep in (student, teacher, student):
        pubs[ep.actor].put(wire.encode(ep))
    wait_for(lambda: (log.flush(), log.tally.count + log.teacher_episodes)[1] == 3, 10, "episodes")
    assert (log.tally.count, log.teacher_episodes) == (2, 1)
    assert log.tally.mean_return() == 10.0  # the teacher's 90 does not lift the students' row
    log.close()
    lines = read_episode_log(tmp_path / "episodes.jsonl")
    assert [e.get("demo", False) for e in lines] == [False, True, False]  # all are logged


def test_a_preset_names_the_env_and_its_settings_and_explicit_flags_win(monkeypatch):
    import common.app.run_cli as run_cli
    from common.app.presets import PRESETS

    seen = []
    monkeypatch.setattr(run_cli, "_run_live", seen.append)
    assert runner.invoke(app, ["up", "--preset", "cartpole"]).exit_code == 0
    args = ["up", "--preset", "cartpole", "--actors", "4", "--learner-arg=--lr=1e-3"]
    assert runner.invoke(app, [*args, "--env", "CartPole-v1"]).exit_code == 0
    preset, mine = seen
    p = PRESETS["cartpole"]
    assert (preset.env, preset.depth, preset.services) == ("CartPole-v1", "gt", ())
    assert (preset.actors, preset.minutes, preset.eps_decay_steps) == (2, 8.0, 20_000)
    assert preset.learner_args == p.learner_args and preset.actor_args == ("--eps-end=0.05",)
    assert mine.actors == 4 and mine.learner_args[-1] == "--lr=1e-3"  # after the preset's
    other = runner.invoke(app, ["up", "--preset", "cartpole", "--env", "Acrobot-v1"])
    assert (
        other.exit_code == 2 and "is for CartPole-v1" in other.output and "Acrobot" in other.output
    )
    unknown = runner.invoke(app, ["up", "--preset", "atari"])
    assert unknown.exit_code == 2 and "one of cartpole" in unknown.output
