"""TensorBoard event files: written by the real learner and the real writer, read back
with TensorBoard's own reader (EventAccumulator), values checked."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator
from test_learner import RUN, chunk, client, learner_metrics, running_learner
from waiting import wait_for

from common import keys, wire
from common import metric_names as M
from common import zenoh_setup as zs
from common.metrics import ComponentMetrics, serve_metrics
from learner.tensorboard import EPISODIC_RETURN_WINDOW, SUCCESS, TensorBoardLog, fleet_scalars

torch.set_num_threads(1)


def read_scalars(log_dir: Path) -> dict[str, list[tuple[int, float]]]:
    acc = EventAccumulator(str(log_dir), size_guidance={"scalars": 0})  # 0: keep every point
    acc.Reload()
    return {tag: [(e.step, e.value) for e in acc.Scalars(tag)] for tag in acc.Tags()["scalars"]}


def test_episodes_and_metrics_read_back_under_cleanrls_names(tmp_path):
    with TensorBoardLog(tmp_path, every_s=3600) as tb:
        tb.episode(ret=12.5, length=10, success=True, step=100)
        tb.episode(ret=-3.0, length=4, success=False, step=140)
        snap = {M.TD_LOSS: 0.25, M.Q_VALUES: 7.5, M.INSERTS_PER_S: 820.0, M.REPLAY_FILL: 0.5,
                M.EPISODIC_RETURN: 4.75, M.POLICY_LAG: None, M.UPDATES: 3}  # fmt: skip
        assert tb.scalars(snap, step=140)
        assert not tb.scalars({**snap, M.TD_LOSS: 9.0}, step=150)  # throttled: not written
        assert tb.scalars({**snap, M.TD_LOSS: 0.125}, step=160, force=True)
    got = read_scalars(tmp_path)
    assert got[M.EPISODIC_RETURN] == [(100, 12.5), (140, -3.0)]
    assert got[M.EPISODIC_LENGTH] == [(100, 10.0), (140, 4.0)]
    assert got[SUCCESS] == [(100, 1.0), (140, 0.0)]
    assert got["losses/td_loss"] == [(140, 0.25), (160, 0.125)]
    assert got["charts/SPS"] == [(140, 820.0), (160, 820.0)]  # the learner's inserts/s
    assert got[EPISODIC_RETURN_WINDOW][0] == (140, 4.75)  # the window, apart from episodes
    assert M.POLICY_LAG not in got  # no value yet: no point


def test_fleet_figures_are_hand_computed_from_the_components():
    comps = [
        ComponentMetrics("actor", "a0", {M.DEPTH_RTT_MS_P50: 4.0, M.DEPTH_RTT_MS_P99: 9.0,
                                         M.EPSILON: 0.5, M.ENV_STEPS_PER_S: 30.0}),
        ComponentMetrics("actor", "a1", {M.DEPTH_RTT_MS_P50: 6.0, M.DEPTH_RTT_MS_P99: 20.0,
                                         M.EPSILON: 0.3, M.ENV_STEPS_PER_S: 10.0}),
        ComponentMetrics("depthsvc", "up-0", {M.SVC_INFER_MS_P99: 3.5}),
        ComponentMetrics("learner", "main", {M.DEPTH_RTT_MS_P50: 99.0}),  # not an actor's
    ]  # fmt: skip
    assert fleet_scalars(comps) == {
        M.DEPTH_RTT_MS_P50: 5.0,  # mean
        M.DEPTH_RTT_MS_P99: 20.0,  # worst
        M.SVC_INFER_MS_P99: 3.5,
        M.EPSILON: pytest.approx(0.4),
        M.ENV_STEPS_PER_S: 40.0,  # sum
    }
    assert fleet_scalars([ComponentMetrics("actor", "a", {M.DEPTH_RTT_MS_P50: "x"})]) == {}


def test_the_depth_latency_of_an_actor_over_zenoh_reaches_the_event_file(pair, tmp_path):
    learner_side, actor_side = pair
    figures = {M.DEPTH_RTT_MS_P50: 7.25, M.DEPTH_RTT_MS_P99: 31.0}
    with (
        serve_metrics(actor_side, "tb", "actor", "a0", lambda: figures),
        TensorBoardLog(tmp_path, learner_side, "tb", fleet_every_s=0.1) as tb,
    ):

        def written():
            tb.flush()
            return M.DEPTH_RTT_MS_P99 in read_scalars(tmp_path)

        wait_for(written, timeout_s=15, what="the actor's depth latency in the event file")
    got = read_scalars(tmp_path)
    assert got[M.DEPTH_RTT_MS_P50][0][1] == 7.25 and got[M.DEPTH_RTT_MS_P99][0][1] == 31.0


def test_the_learner_writes_a_runs_event_file(tmp_path):
    port = zs.free_port()
    with running_learner(tmp_path, port), client(port) as s:
        pub = s.declare_publisher(keys.exp(RUN, "syn"))
        wait_for(lambda: learner_metrics(s).get("charts/updates") == 0, what="learner metrics")
        for seq in range(12):
            pub.put(wire.encode(chunk("syn", seq)))
        for i, ret in enumerate((20.0, 35.0)):
            ep = wire.Episode(
                "syn", i, ret, int(ret), "terminated", False, 0, 1.0, "CartPole-v1", 9
            )
            s.put(keys.episodes(RUN, "syn"), wire.encode(ep))
        wait_for(
            lambda: (
                (m := learner_metrics(s)).get("charts/episodes") == 2
                and m.get("charts/updates", 0) > 0
            ),
            what="episodes and updates",
        )
        pub.undeclare()
    got = read_scalars(tmp_path / RUN / "tensorboard")  # closed: everything flushed
    assert [v for _, v in got[M.EPISODIC_RETURN]] == [20.0, 35.0]
    assert [v for _, v in got[M.EPISODIC_LENGTH]] == [20.0, 35.0]
    last_step, last_loss = got[M.TD_LOSS][-1]
    assert last_step == 12 * 10 - sum(chunk("syn", q).first.sum() for q in range(12))
    assert last_loss >= 0.0 and M.REPLAY_FILL in got and "charts/SPS" in got
