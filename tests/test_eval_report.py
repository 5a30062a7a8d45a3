import json
import math

import numpy as np
import pytest

from actors.eval.report import (
    FlightResult,
    markdown_tables,
    results_json,
    summaries_from_json,
    summarize,
)


def _flights():
    # 2 successes (40 and 60 steps), 1 collision (10), 1 timeout (160): 270 steps in all
    return [
        FlightResult(seed=1, event="goal", steps=40, ret=900.0, decide_s=0.4, wall_s=2.0),
        FlightResult(seed=2, event="goal", steps=60, ret=880.0, decide_s=0.6, wall_s=3.0),
        FlightResult(seed=3, event="collision", steps=10, ret=-120.0, decide_s=0.1, wall_s=0.5),
        FlightResult(
            seed=4, event="timeout", steps=160, ret=-20.0, decide_s=1.6, wall_s=8.0, escapes=2
        ),
    ]


def test_summary_hand_computed():
    s = summarize(_flights(), scene="random", policy="apf", max_steps=160, depth="gt")
    assert s.flights == 4
    assert (s.success_pct, s.collision_pct, s.out_of_bounds_pct, s.timeout_pct) == (
        50.0,
        25.0,
        0.0,
        25.0,
    )
    assert s.mean_steps == 50.0  # successful flights only: (40 + 60) / 2
    assert s.mean_steps_all == 67.5  # 270 / 4
    assert s.decision_hz == pytest.approx(270 / 2.7)  # 100 Hz
    assert s.loop_hz == pytest.approx(270 / 13.5)  # 20 Hz
    assert s.mean_return == pytest.approx((900 + 880 - 120 - 20) / 4)
    assert s.escapes_per_flight == 0.5


def test_summary_rejects_unknown_event_and_empty():
    bad = [FlightResult(seed=1, event="crash", steps=1, ret=0.0, decide_s=0.1, wall_s=0.1)]
    with pytest.raises(ValueError, match="crash"):
        summarize(bad, scene="random", policy="x", max_steps=1, depth="gt")
    with pytest.raises(ValueError):
        summarize([], scene="random", policy="x", max_steps=1, depth="gt")


def test_markdown_has_our_rows_and_thesis_rows():
    fail = [FlightResult(seed=1, event="collision", steps=3, ret=-100.0, decide_s=0.0, wall_s=0.1)]
    rows = [
        summarize(_flights(), scene="random", policy="apf", max_steps=160, depth="gt"),
        summarize(fail, scene="random", policy="random", max_steps=160, depth="gt"),
    ]
    md = markdown_tables(rows)
    assert "**scene-random**" in md and "step limit 160" in md
    assert "| apf | 50 | 100 | 50 | 25 | 0 | 25 | 410.0 |" in md
    assert "| random | 0 | – | – | 100 |" in md  # no success → mean steps "–"; no time → "–"
    assert "*thesis Dueling DQN* | *82* | *31* | *64*" in md


def test_json_round_trip_without_nan():
    fail = [FlightResult(seed=1, event="collision", steps=3, ret=-100.0, decide_s=0.1, wall_s=0.1)]
    rows = [
        summarize(fail, scene="crowded", policy="random", max_steps=160, depth="gt", density=20)
    ]
    doc = results_json(rows, meta={"seeds": [1]})
    text = json.dumps(doc, allow_nan=False)  # raises if a NaN slipped through
    back = summaries_from_json(json.loads(text))
    assert back[0].density == 20 and math.isnan(back[0].mean_steps)
    assert back[0].success_pct == 0.0 and back[0].collision_pct == 100.0


def test_flight_xy_is_not_part_of_equality():
    a = FlightResult(
        seed=1, event="goal", steps=1, ret=0.0, decide_s=0.0, wall_s=0.0, xy=np.zeros((2, 2))
    )
    b = FlightResult(seed=1, event="goal", steps=1, ret=0.0, decide_s=0.0, wall_s=0.0)
    assert a == b


def test_compare_table_lists_a_shared_baseline_once():
    from actors.eval.compare import compare_table

    def row(policy, scene, flights):
        return summarize(flights, scene=scene, policy=policy, max_steps=160, depth="gt")

    good, bad = _flights()[:2], _flights()[2:3]  # 100 % and 0 % success
    run_a = [row("dqn", "random", good), row("apf", "random", bad), row("dqn", "crowded", bad)]
    run_b = [row("dueling", "random", good), row("apf", "random", good)]
    table, success = compare_table([("a", run_a), ("b", run_b)])
    assert table.count("| apf |") == 1  # the first run's apf row only
    assert success == {
        "a: dqn": {"random": 100.0, "crowded": 0.0},
        "apf": {"random": 0.0},
        "b: dueling": {"random": 100.0},
    }
    assert "| b: dueling | 100 / 50 / 100 | – |" in table  # success / steps / Hz; no crowded


def test_compare_joins_an_evaluation_split_by_scene_into_one_row_per_policy():
    from actors.eval.compare import compare_table

    good, bad = _flights()[:2], _flights()[2:3]

    def row(policy, scene, flights):
        return summarize(flights, scene=scene, policy=policy, max_steps=160, depth="gt")

    by_scene = [("ev-random", [row("dqn", "random", good), row("apf", "random", bad)])]
    by_scene.append(("ev-crowded", [row("dqn", "crowded", bad), row("apf", "crowded", good)]))
    _, success = compare_table(by_scene)
    assert success == {
        "dqn": {"random": 100.0, "crowded": 0.0},
        "apf": {"random": 0.0, "crowded": 100.0},
    }
    # the same policy twice on one scene stays two rows, each under its results' label
    _, success = compare_table([*by_scene, ("again", [row("dqn", "random", bad)])])
    assert success["ev-random: dqn"] == {"random": 100.0} and success["again: dqn"] == {
        "random": 0.0
    }


def test_compare_keeps_baselines_of_different_depth_sources_apart():
    from actors.eval.compare import compare_table

    good, bad = _flights()[:2], _flights()[2:3]
    gt = [summarize(good, scene="random", policy="apf", max_steps=160, depth="gt")]
    svc = [summarize(bad, scene="random", policy="apf", max_steps=160, depth="svc")]
    _, success = compare_table([("a", gt), ("b", svc)])
    assert success == {"apf (gt depth)": {"random": 100.0}, "apf (svc depth)": {"random": 0.0}}


def test_compare_finds_each_runs_episode_log_through_the_eval_sources(tmp_path):
    from actors.eval.compare import load_run
    from actors.eval.report import results_json

    runs = {}
    for name in ("dqn-x", "dueling-x"):
        (tmp_path / name).mkdir()
        runs[name] = tmp_path / name / "episodes.jsonl"
        runs[name].write_text('{"return": 1.0}\n')
    rows = [
        summarize(_flights()[:2], scene="random", policy=p, max_steps=160, depth="svc")
        for p in ("dqn-x (dqn, step 9)", "dueling-x (dueling, step 9)", "apf")
    ]
    meta = {
        "policies": [r.policy for r in rows],
        "sources": {"dqn-x (dqn, step 9)": str(tmp_path / "dqn-x")},  # dueling-x: by its name
    }
    (tmp_path / "eval-x").mkdir()
    results = tmp_path / "eval-x" / "results.json"
    results.write_text(json.dumps(results_json(rows, meta)))
    label, loaded, logs = load_run(results)
    assert label == "eval-x" and [r.policy for r in loaded] == meta["policies"]
    assert logs == {
        "dqn-x (dqn, step 9)": runs["dqn-x"],
        "dueling-x (dueling, step 9)": runs["dueling-x"],
    }


def test_compare_draws_one_reward_curve_for_a_run_flown_bare_and_shielded(tmp_path):
    from actors.eval.compare import compare_runs
    from actors.eval.report import results_json

    (tmp_path / "dqn-x").mkdir()
    (tmp_path / "dqn-x" / "episodes.jsonl").write_text('{"return": 1.0}\n{"return": 2.0}\n')
    names = ("dqn-x (dqn, step 9)", "dqn-x (dqn, step 9) + shield")
    rows = [
        summarize(_flights()[:2], scene="random", policy=p, max_steps=200, depth="gt")
        for p in names
    ]
    meta = {"policies": list(names), "sources": dict.fromkeys(names, str(tmp_path / "dqn-x"))}
    (tmp_path / "eval-x").mkdir()
    results = tmp_path / "eval-x" / "results.json"
    results.write_text(json.dumps(results_json(rows, meta)))
    out = compare_runs([results], tmp_path / "cmp", window=1)
    md = out["md"].read_text()
    assert f"Reward curves from: {names[0]}: {tmp_path / 'dqn-x' / 'episodes.jsonl'}\n" in md
    assert "+ shield |" in md  # the shielded row is still in the table
