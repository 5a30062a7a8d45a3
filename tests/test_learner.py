"""The learner process on real Zenoh sessions (loopback, multicast off): chunks from a
synthetic publisher are ingested, acked and trained on; malformed messages are rejected
and counted while training goes on; weights are broadcast and answered by a queryable;
`resume` continues with the buffer."""

from __future__ import annotations

import dataclasses
import json
import threading
from contextlib import contextmanager

import msgpack
import numpy as np
import pytest
import torch
import zenoh
from waiting import wait_for

from common import keys, wire
from common import zenoh_setup as zs
from common.metrics import collect_metrics
from common.net_config import NetConfig
from common.qnet import build_qnet
from common.weights import load_net_bytes, read_metadata
from learner.dqn import DQNConfig
from learner.learner import Learner, LearnerConfig, LearnerError

torch.set_num_threads(1)
RUN = "t"
DQN = DQNConfig(
    algo="double", batch_size=16, min_fill=40, replay_ratio=4.0, weights_every=5, capacity=5000
)


def chunk(actor: str, seq: int, n: int = 10, start_first: bool = True) -> wire.ExpChunk:
    rng = np.random.default_rng(seq)
    first = np.zeros(n, bool)
    first[0] = start_first and seq % 3 == 0
    return wire.ExpChunk(
        actor=actor,
        seq=seq,
        policy_version=0,
        # CartPole-shaped observations whose content is the record's index in the stream
        frames=np.repeat(np.arange(seq * n, seq * n + n, dtype=np.float32)[:, None], 4, axis=1),
        vecs=np.zeros((n, 0), np.float32),
        first=first,
        actions=rng.integers(0, 2, n),
        rewards=np.ones(n, np.float32),
        terminated=np.zeros(n, bool),
        truncated=np.zeros(n, bool),
    )


@contextmanager
def running_learner(tmp_path, port, **overrides):
    settings = {"run": RUN, "env_id": "CartPole-v1", "dqn": DQN, "metrics_every_s": 0.1}
    cfg = LearnerConfig(runs_dir=tmp_path, **{**settings, **overrides})
    stop = threading.Event()
    with (
        zs.open_session(zs.ZenohOptions(listen=(zs.loopback(port),))) as session,
        Learner(cfg, session) as learner,
    ):
        thread = threading.Thread(target=learner.run, args=(stop,), daemon=True)
        thread.start()
        try:
            yield learner
        finally:
            stop.set()
            thread.join(30)


@contextmanager
def client(port):
    with zs.open_session(zs.ZenohOptions(connect=(zs.loopback(port),), connect_timeout_s=10)) as s:
        yield s


def fly_into(learner, session, cfg, timeout_s: float = 180.0):
    """A real actor made from `cfg` flies into the running learner until its budget is
    spent; returns the actor (closed)."""
    from actors.actor import Actor

    wait_for(lambda: learner_metrics(session).get("charts/updates") is not None, 30, "learner")
    actor = Actor(cfg, session)
    wait_for(lambda: actor.sender._pub.matching_status.matching, 10)
    t = threading.Thread(target=actor.run)
    t.start()
    t.join(timeout_s)
    assert not t.is_alive()
    return actor


def learner_metrics(session):
    found = [c.values for c in collect_metrics(session, RUN, timeout_s=2.0) if c.role == "learner"]
    return found[0] if found else {}


def test_ingest_ack_train_reject_and_weights(tmp_path):
    port = zs.free_port()
    with running_learner(tmp_path, port), client(port) as s:
        acks = []
        ack_sub = s.declare_subscriber(
            keys.ack(RUN, "syn"),
            lambda smp: acks.append(wire.decode(smp.payload.to_bytes(), wire.Ack).seq),
        )
        pub = s.declare_publisher(
            keys.exp(RUN, "syn"), congestion_control=zenoh.CongestionControl.BLOCK
        )
        wait_for(lambda: learner_metrics(s).get("charts/updates") == 0, what="learner metrics")
        good = wire.encode(chunk("syn", 0))
        bad = {
            "not_msgpack": b"\xc1garbage",
            "truncated": good[: len(good) // 2],
            "bad_version": msgpack.packb({**msgpack.unpackb(good), "v": 2}),
            "bad_shape": wire.encode(
                dataclasses.replace(chunk("syn", 1), frames=np.zeros((10, 5), np.float32))
            ),
        }
        for seq in range(20):
            pub.put(wire.encode(chunk("syn", seq)))
            if seq == 10:
                for payload in bad.values():
                    pub.put(payload)
                s.put(keys.episodes(RUN, "syn"), b"\x00\x01")  # garbage on the episodes key
        ep = wire.Episode("syn", 0, 12.5, 10, "goal", True, 0, 1.0, "train", 10)
        s.put(keys.episodes(RUN, "syn"), wire.encode(ep))

        want = sum(len(chunk("syn", q)) - chunk("syn", q).first.sum() for q in range(20))

        def settled():
            # received chunks wait (acked) in staging until the replay ratio lets them in
            m = learner_metrics(s)
            done = (
                m.get("delivery/chunks_received", 0) >= 20
                and m.get("charts/updates", 0) > 5
                and m.get("charts/episodes") == 1
            )
            done = done and m.get("replay/inserts") == want and m.get("delivery/staged") == 0
            return m if done and m.get("rejected") == 5 else None

        m = wait_for(settled, what="ingest + training + rejections counted")
        assert (
            m["replay/lost_chunks"] == 0
            and m["charts/episodes"] == 1
            and m["charts/success_rate"] == 1.0
        )
        rejected = {k.split("/", 1)[1]: v for k, v in m.items() if k.startswith("rejected/")}
        assert (
            rejected["not_msgpack"] >= 2
            and rejected["bad_version"] == 1
            and rejected["bad_shape"] == 1
        )
        assert sum(rejected.values()) == 5  # four bad chunks + the episode garbage
        wait_for(lambda: acks and acks[-1] == 19, what="ack of the last seq")
        # a lost chunk (seq 20 never sent) is counted, training goes on
        pub.put(wire.encode(chunk("syn", 21)))
        wait_for(
            lambda: learner_metrics(s).get("replay/lost_chunks") == 1, what="lost chunk counted"
        )
        # "syn" restarted under its name: seq from 0, a new incarnation → stored, not duplicates
        before = learner_metrics(s)
        reborn = [dataclasses.replace(chunk("syn", q), incarnation=5) for q in range(3)]
        for c in [*reborn, reborn[1]]:  # the last one a resend within the new incarnation
            pub.put(wire.encode(c))
        grown = before["replay/inserts"] + sum(len(c) - c.first.sum() for c in reborn)
        m = wait_for(
            lambda: (
                (m := learner_metrics(s)).get("delivery/chunks_received")
                == before["delivery/chunks_received"] + 4
                and m.get("replay/inserts") == grown
                and m
            ),
            what="the restarted actor's chunks",
        )
        assert (
            m["delivery/duplicates"] == before["delivery/duplicates"] + 1
            and m["replay/lost_chunks"] == 1
        )
        wait_for(lambda: acks[-1] == 2, what="ack of the new incarnation's seq")
        # the weights queryable answers the latest version, loadable into a fresh net
        replies = [r.ok for r in s.get(keys.weights(RUN), timeout=5.0) if r.ok is not None]
        msg = wire.decode(replies[0].payload.to_bytes(), wire.Weights)
        assert msg.version >= 1 and msg.algo == "double" and msg.net["trunk"] == "mlp"
        load_net_bytes(build_qnet(NetConfig.from_json(msg.net)), msg.data)
        ack_sub.undeclare()
        pub.undeclare()


def test_best_training_window_keeps_its_weights(tmp_path):
    port = zs.free_port()
    with running_learner(tmp_path, port, best_by="success") as learner, client(port) as s:
        wait_for(lambda: learner_metrics(s).get("charts/episodes") == 0, what="learner metrics")
        for i in range(150):  # 50 failures, then 100 successes: the second full window wins
            ok = i >= 50
            ep = wire.Episode("syn", i, 1.0, 10, "goal" if ok else "collision", ok, 0, 1.0, "t", i)
            s.put(keys.episodes(RUN, "syn"), wire.encode(ep))
        m = wait_for(
            lambda: (m := learner_metrics(s)).get("best/window_success") == 1.0 and m,
            what="a best window of 100 successes",
        )
        assert m["charts/episodes"] == 150
        best = tmp_path / RUN / "best.safetensors"
        meta = read_metadata(best.read_bytes())
        assert meta["window_success"] == "1.0000" and meta["window_episodes"] == "100"
        assert meta["algo"] == "double" and int(meta["episodes"]) == 150
        net = build_qnet(NetConfig.from_json(json.loads(meta["net"])))
        load_net_bytes(net, best.read_bytes())  # the online net's weights, loadable
        assert learner.best.saved >= 2  # the window improved as failures left it


def test_without_a_success_flag_the_best_window_is_the_best_mean_return(tmp_path):
    """CartPole-v1 reports no success: the best window is chosen by mean return (a
    success-rate choice would keep the weights of update 0 for ever)."""
    port = zs.free_port()
    with running_learner(tmp_path, port), client(port) as s:
        wait_for(lambda: learner_metrics(s).get("charts/episodes") == 0, what="learner metrics")
        for i in range(150):  # 50 short episodes, then 100 of return 500
            ret = 500.0 if i >= 50 else 12.0
            ep = wire.Episode("syn", i, ret, int(ret), "timeout", False, 0, 1.0, "CartPole-v1", i)
            s.put(keys.episodes(RUN, "syn"), wire.encode(ep))
        m = wait_for(
            lambda: (m := learner_metrics(s)).get("best/window_return") == 500.0 and m,
            what="a best window of mean return 500",
        )
        assert m["best/window_success"] is None
    meta = read_metadata((tmp_path / RUN / "best.safetensors").read_bytes())
    assert meta["window_return"] == "500.0000" and "window_success" not in meta


def test_a_teachers_episodes_stay_out_of_the_charts(tmp_path):
    port = zs.free_port()
    with running_learner(tmp_path, port), client(port) as s:
        wait_for(lambda: learner_metrics(s).get("charts/episodes") == 0, what="learner metrics")
        demo = dataclasses.replace(chunk("t0", 0), demo=True)
        s.put(keys.exp(RUN, "t0"), wire.encode(demo))  # t0 is a teacher: its chunks are demos
        wait_for(lambda: learner_metrics(s).get("delivery/chunks_received") == 1, what="chunk")
        for i in range(3):  # three teacher successes, one student failure
            ep = wire.Episode("t0", i, 900.0, 30, "goal", True, 0, 0.0, "t", i)
            s.put(keys.episodes(RUN, "t0"), wire.encode(ep))
        ep = wire.Episode("a0", 0, -100.0, 5, "collision", False, 0, 1.0, "t", 5)
        s.put(keys.episodes(RUN, "a0"), wire.encode(ep))
        m = wait_for(
            lambda: (
                (m := learner_metrics(s)).get("teacher/episodes") == 3
                and m.get("charts/episodes") == 1
                and m
            ),
            what="3 teacher episodes and 1 student episode",
        )
        assert m["charts/success_rate"] == 0.0 and m["charts/episodic_return"] == -100.0
    lines = (tmp_path / RUN / "learner_episodes.jsonl").read_text().splitlines()
    assert [json.loads(x)["teacher"] for x in lines] == [True, True, True, False]


def test_a_best_file_that_cannot_be_written_is_reported_and_training_goes_on(tmp_path):
    (tmp_path / RUN / "best.safetensors").mkdir(parents=True)  # os.replace onto it fails
    port = zs.free_port()
    with running_learner(tmp_path, port), client(port) as s:
        wait_for(lambda: learner_metrics(s).get("charts/episodes") == 0, what="learner metrics")
        for i in range(101):
            ep = wire.Episode("syn", i, 1.0, 10, "goal", True, 0, 1.0, "t", i)
            s.put(keys.episodes(RUN, "syn"), wire.encode(ep))
        m = wait_for(
            lambda: (
                (m := learner_metrics(s)).get("charts/episodes") == 101
                and m.get("best/error")
                and m
            ),
            what="the failed save in the metrics",
        )
        assert "IsADirectoryError" in m["best/error"] or "Errno" in m["best/error"]
        s.put(keys.episodes(RUN, "syn"), wire.encode(ep))  # the learner is still taking input
        wait_for(lambda: learner_metrics(s).get("charts/episodes") == 102, what="a later episode")


def test_weights_broadcast_reaches_subscriber(tmp_path):
    port = zs.free_port()
    with running_learner(tmp_path, port) as learner, client(port) as s:
        versions = []
        sub = s.declare_subscriber(
            keys.weights(RUN),
            lambda smp: versions.append(wire.decode(smp.payload.to_bytes(), wire.Weights).version),
        )
        wait_for(lambda: learner_metrics(s).get("charts/updates") == 0, what="learner up")
        pub = s.declare_publisher(
            keys.exp(RUN, "w"), congestion_control=zenoh.CongestionControl.BLOCK
        )
        for seq in range(30):
            pub.put(wire.encode(chunk("w", seq)))
        wait_for(lambda: len(versions) >= 2, what="two broadcasts")
        assert versions == sorted(versions) and learner.version >= versions[-1]
        sub.undeclare()
        pub.undeclare()


def test_resume_continues_with_buffer(tmp_path):
    port = zs.free_port()
    with running_learner(tmp_path, port, checkpoint_every_s=0) as learner, client(port) as s:
        wait_for(lambda: learner_metrics(s).get("charts/updates") == 0, what="learner up")
        pub = s.declare_publisher(
            keys.exp(RUN, "r"), congestion_control=zenoh.CongestionControl.BLOCK
        )
        for seq in range(15):
            pub.put(wire.encode(chunk("r", seq)))
        wait_for(lambda: learner.stats.chunks == 15 and learner.agent.updates > 3, what="ingest")
        pub.undeclare()
    before_total, before_updates = learner.replay.total, learner.agent.updates
    with running_learner(tmp_path, port, resume=True) as again, client(port) as s:
        assert again.replay.total == before_total and again.agent.updates >= before_updates
        assert again.resumed_from is not None
        pub = s.declare_publisher(
            keys.exp(RUN, "r"), congestion_control=zenoh.CongestionControl.BLOCK
        )
        wait_for(
            lambda: learner_metrics(s).get("replay/size") == before_total, what="resumed metrics"
        )
        for seq in range(15, 25):  # the actor carries on with its seq
            pub.put(wire.encode(chunk("r", seq)))
        wait_for(lambda: again.stats.chunks == 10, what="ingest after resume")
        # staged (acked) chunks go in as the replay ratio allows
        wait_for(lambda: again.replay.total == before_total + 100, what="staged chunks inserted")
        assert again.replay.lost_by_actor == {}
        pub.undeclare()
    # what went through Zenoh, both learners and the checkpoint: s' is the record after s
    batch = again.replay.sample(256)
    assert np.array_equal(batch.next_obs[:, 0, 0], batch.obs[:, 0, 0] + 1)
    assert batch.next_obs[:, 0, 0].max() >= 150  # records from after the resume are sampled


def test_resume_without_checkpoint_is_a_clear_error(tmp_path):
    with (
        zs.open_session(zs.ZenohOptions(listen=(zs.loopback(zs.free_port()),))) as session,
        pytest.raises(LearnerError, match="no checkpoint"),
    ):
        Learner(
            LearnerConfig(run="nothing", env_id="CartPole-v1", runs_dir=tmp_path, resume=True),
            session,
        )
