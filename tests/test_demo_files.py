"""Recorded demonstrations and DQfD's pre-training (issue 17, part 4): the file format and
its checks, the planner's flights recorded on real PyBullet and replayed to the same
rewards, and a learner on real Zenoh that pre-trains on a file before online data, with
the replay ratio counted on online updates alone."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from typer.testing import CliRunner
from waiting import wait_for

from common import keys, wire
from common import zenoh_setup as zs
from common.app.cli import app
from common.demos import DemoFileError, Demos, read_demos, write_demos
from common.net_config import generic_net_config
from learner.dqn import DQNAgent, DQNConfig, imitation_loss, updates_due
from learner.learner import LearnerError
from learner.replay import ReplayBuffer
from tests.test_learner import RUN, client, running_learner

torch.set_num_threads(1)
runner = CliRunner()


def cartpole_records(episodes: int = 3, length: int = 6) -> dict[str, np.ndarray]:
    """`episodes` episodes of `length` records (a reset, then transitions); frame = index."""
    n = episodes * length
    first = np.arange(n) % length == 0
    end = np.arange(n) % length == length - 1
    return {
        "frames": np.repeat(np.arange(n, dtype=np.float32)[:, None], 4, axis=1),
        "vecs": np.zeros((n, 0), np.float32),
        "first": first,
        "actions": np.where(first, 0, 1).astype(np.int64),
        "rewards": np.where(first, 0.0, 1.0).astype(np.float32),
        "terminated": end,
        "truncated": np.zeros(n, bool),
    }


def test_a_file_round_trips_and_its_chunks_fill_the_partition(tmp_path):
    path = write_demos(tmp_path / "d.safetensors", cartpole_records(), {"teacher": "test"})
    demos = read_demos(path)
    assert len(demos) == 18 and demos.transitions == 15 and demos.meta["teacher"] == "test"
    assert demos.meta["format"] == "oda-demos/1" and demos.name == "d"
    chunks = list(demos.chunks(actor="demos:0:d", chunk_steps=4))
    assert [len(c) for c in chunks] == [4, 4, 4, 4, 2] and [c.seq for c in chunks] == [0, 1, 2, 3, 4]  # fmt: skip
    assert all(c.demo and c.actor == "demos:0:d" for c in chunks)
    assert len({c.incarnation for c in chunks}) == 1  # one stream: chains cross the chunks
    buf = ReplayBuffer(capacity=10, frame_shape=(4,), frame_dtype="float32", vec_dim=0,
                       stack=1, demo_capacity=32)  # fmt: skip
    for c in chunks:
        buf.add_chunk(c)
    assert buf.demos.transitions_added == 15 and buf.total == 0
    b = buf.sample(64, demos_only=True)
    assert b.is_demo.all()
    # s′ is the record after s, across chunk boundaries too; never a reset record
    assert np.array_equal(b.next_obs[:, 0, 0], b.obs[:, 0, 0] + 1)
    assert not np.isin(b.next_obs[:, 0, 0], [0, 6, 12]).any()


def test_a_dagger_file_labels_its_records_with_the_planner_not_the_flown_actions(tmp_path):
    """`expert` travels with the chunks into the demonstration partition, where batches
    carry it as the label (a plain file labels each record with its own action)."""
    records = cartpole_records()
    records["expert"] = np.where(records["first"], -1, 0).astype(np.int64)  # flown 1, told 0
    chunks = list(read_demos(write_demos(tmp_path / "d.safetensors", records, {})).chunks("x", 4))
    assert np.array_equal(np.concatenate([c.expert for c in chunks]), records["expert"])
    buf = ReplayBuffer(capacity=10, frame_shape=(4,), frame_dtype="float32", vec_dim=0,
                       stack=1, demo_capacity=32)  # fmt: skip
    for c in chunks:
        buf.add_chunk(c)
    b = buf.sample(64, demos_only=True)
    assert (b.actions == 1).all() and (b.expert == 0).all()  # TD flies 1, cloning learns 0
    plain = ReplayBuffer(capacity=10, frame_shape=(4,), frame_dtype="float32", vec_dim=0,
                         stack=1, demo_capacity=32)  # fmt: skip
    for c in read_demos(write_demos(tmp_path / "p.safetensors", cartpole_records(), {})).chunks(
        "y"
    ):
        plain.add_chunk(c)
    assert (plain.sample(64, demos_only=True).expert == 1).all()
    records["expert"] = records["expert"].astype(np.int32)
    with pytest.raises(DemoFileError, match="'expert' is int32"):
        write_demos(tmp_path / "bad.safetensors", records, {})


def test_dagger_recording_flies_the_student_and_keeps_the_planner_labels(tmp_path):
    """`--flown-by`: the records are the student's flights (replayed from their seeds they
    give the same frames) and `expert` is what the planner does in each visited state."""
    import gymnasium as gym

    import actors.sim  # noqa: F401
    from actors.teacher import PlannerTeacher

    out = tmp_path / "dag.safetensors"
    demos = record_cli(out, "--flights", "2", "--flown-by", "docs/policies/bc-planner.safetensors")
    a = demos.arrays
    assert demos.meta["flown_by"] and 0 < float(demos.meta["agreement"]) <= 1
    assert (a["expert"][a["first"]] == -1).all() and (a["expert"][~a["first"]] >= 0).all()
    starts = [*np.flatnonzero(a["first"]).tolist(), len(demos)]
    env = gym.make("oda/UavNav-v0", scene="train")
    planner = PlannerTeacher(env)
    try:
        for k, seed in enumerate((7, 8)):
            obs, _ = env.reset(seed=seed)
            planner.reset(seed)
            for i in range(starts[k] + 1, starts[k + 1]):
                assert planner.act(obs) == a["expert"][i]  # the label of the state flown from
                obs, *_ = env.step(int(a["actions"][i]))  # the student's action
                assert np.array_equal(obs["depth"][-1], a["frames"][i])
    finally:
        env.close()
    res = runner.invoke(app, ["demos", "record", str(out), "--flights", "1", "--memory", "16",
                              "--flown-by", "docs/policies/bc-planner.safetensors"])  # fmt: skip
    assert res.exit_code == 2 and "give --memory 0" in res.output


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (lambda a: a.pop("rewards"), "missing arrays \\['rewards'\\]"),
        (lambda a: a.update(extra=np.zeros(18)), "unknown arrays \\['extra'\\]"),
        (lambda a: a.update(actions=a["actions"].astype(np.int32)), "'actions' is int32"),
        (lambda a: a.update(first=np.zeros(18, bool)), "first record must be a reset"),
        (lambda a: a.update(rewards=np.full(18, np.nan, np.float32)), "non-finite"),
        (lambda a: a.update(truncated=np.zeros(5, bool)), "'truncated' has \\(5,\\) records"),
        (lambda a: a.update(frames=np.zeros((18, 4), np.int16)), "uint8 or float32"),
    ],
)
def test_a_bad_file_is_refused_naming_what_is_wrong(tmp_path, change, message):
    arrays = cartpole_records()
    change(arrays)
    with pytest.raises(DemoFileError, match=message):
        write_demos(tmp_path / "bad.safetensors", arrays, {})
    assert not (tmp_path / "bad.safetensors").exists()  # nothing half-written


def test_read_refuses_foreign_and_missing_files(tmp_path):
    with pytest.raises(DemoFileError, match="does not exist"):
        read_demos(tmp_path / "none.safetensors")
    junk = tmp_path / "junk.safetensors"
    junk.write_bytes(b"\x00" * 40)
    with pytest.raises(DemoFileError, match="not a safetensors file"):
        read_demos(junk)
    from safetensors.numpy import save_file

    save_file({"w": np.zeros(3, np.float32)}, str(tmp_path / "weights.safetensors"))
    with pytest.raises(DemoFileError, match="format None"):
        read_demos(tmp_path / "weights.safetensors")


def test_check_for_names_a_mismatch_with_the_run():
    demos = Demos(cartpole_records(), name="d")
    demos.check_for((4,), "float32", 0, 2)
    with pytest.raises(DemoFileError, match="frames float32\\[4\\], the run expects uint8"):
        demos.check_for((120, 160), "uint8", 4, 5)
    with pytest.raises(DemoFileError, match=r"action outside 0\.\.0"):
        demos.check_for((4,), "float32", 0, 1)


# ---- recording: the planner on real PyBullet ---------------------------------------------


def test_recorded_flights_replay_to_the_same_rewards(tmp_path):
    """The file holds exactly what flying its actions again from the same seeds pays."""
    import gymnasium as gym

    import actors.sim  # noqa: F401
    from actors.demos import record_demos

    meta = record_demos(tmp_path / "p.safetensors", flights=2, seed_base=7)
    demos = read_demos(tmp_path / "p.safetensors")
    a = demos.arrays
    assert meta["seeds"] == "7..8" and int(meta["records"]) == len(demos)
    assert a["frames"].dtype == np.uint8 and a["frames"].shape[1:] == (120, 160)
    assert a["vecs"].shape[1] == 4 and int(a["first"].sum()) == 2
    starts = [*np.flatnonzero(a["first"]).tolist(), len(demos)]
    env = gym.make("oda/UavNav-v0", scene="train")
    try:
        for k, seed in enumerate((7, 8)):
            lo, hi = starts[k], starts[k + 1]
            obs, _ = env.reset(seed=seed)
            assert np.array_equal(obs["depth"][-1], a["frames"][lo])
            for i in range(lo + 1, hi):
                obs, r, term, trunc, _ = env.step(int(a["actions"][i]))
                assert r == pytest.approx(float(a["rewards"][i]), abs=1e-4)
                assert (term, trunc) == (bool(a["terminated"][i]), bool(a["truncated"][i]))
                assert np.array_equal(obs["depth"][-1], a["frames"][i])
            assert term or trunc  # each flight ends where the file says it does
    finally:
        env.close()
    assert int(meta["successes"]) == int((a["rewards"] > 500).sum())  # the goal pays 1000


class ConstantDepth:
    """A stand-in depth model: every pixel 3 m away."""

    version = "constant-3m"

    def predict(self, frames: np.ndarray) -> np.ndarray:  # [B,120,160,3] → [B,120,160]
        return np.full(frames.shape[:3], 3.0, dtype=np.float32)


def test_recording_with_the_depth_service_stores_its_frames(tmp_path):
    """`--depth svc`: the frames are the service's answers, the flights the planner's."""
    from depthsvc_support import loopback_sessions

    from common.depth_codec import quantize
    from depthsvc.service import DepthService, ServiceConfig

    out = tmp_path / "svc.safetensors"
    with (
        loopback_sessions(1) as (endpoint, (svc_session,)),
        DepthService(svc_session, ConstantDepth(), ServiceConfig(run="rec")),
    ):
        res = runner.invoke(app, ["demos", "record", str(out), "--flights", "1", "--seed-base", "7",
                                  "--depth", "svc", "--run", "rec", "--connect", endpoint])  # fmt: skip
        assert res.exit_code == 0, res.output
        dagger = tmp_path / "svc-dagger.safetensors"  # DAgger through the service too
        res = runner.invoke(app, ["demos", "record", str(dagger), "--flights", "1", "--depth", "svc",
                                  "--run", "rec", "--connect", endpoint,
                                  "--flown-by", "docs/policies/bc-planner-svc.safetensors"])  # fmt: skip
        assert res.exit_code == 0, res.output
    flown = read_demos(dagger)
    assert flown.meta["flown_by"] and "expert" in flown.arrays
    assert np.all(flown.arrays["frames"] == quantize(np.array([3.0]))[0])
    demos = read_demos(out)
    assert demos.meta["depth"] == "svc" and demos.meta["successes"] == "1"
    assert np.all(demos.arrays["frames"] == quantize(np.array([3.0]))[0])  # every record
    gt = read_demos(record_gt(tmp_path, seed=7))  # the same flight on the simulator's depth
    assert np.array_equal(demos.arrays["actions"], gt.arrays["actions"])


def record_cli(out, *args: str):
    """`oda demos record OUT --seed-base 7 ARGS…`, which must succeed; the file it wrote."""
    res = runner.invoke(app, ["demos", "record", str(out), "--seed-base", "7", *args])
    assert res.exit_code == 0, res.output
    return read_demos(out)


def record_gt(tmp_path, seed: int):
    from actors.demos import record_demos

    record_demos(tmp_path / "gt.safetensors", flights=1, seed_base=seed)
    return tmp_path / "gt.safetensors"


def test_recording_with_map_memory_stores_what_a_memory_actor_would_feed_its_net(tmp_path):
    """`--memory 16`: each vector is the goal and then the map memory, rebuilt here from
    the file's own frames and goals exactly as a `--memory` actor builds it; the same
    flight's frames and actions as without memory; a run without memory refuses it."""
    from actors.map_memory import MapMemory

    demos = record_cli(tmp_path / "mem.safetensors", "--flights", "1", "--memory", "16")
    a = demos.arrays
    assert demos.meta["memory"] == "16" and a["vecs"].shape[1] == 4 + 16
    memory = MapMemory(16)
    memory.reset()
    rebuilt = np.stack(
        [memory.observe(f, v[:4]) for f, v in zip(a["frames"], a["vecs"], strict=True)]
    )
    assert np.array_equal(a["vecs"][:, 4:], rebuilt) and (rebuilt < 1).any()  # walls seen
    plain = read_demos(record_gt(tmp_path, seed=7)).arrays
    assert np.array_equal(a["frames"], plain["frames"]) and np.array_equal(a["vecs"][:, :4], plain["vecs"])  # fmt: skip
    with pytest.raises(DemoFileError, match="vecs width 20, the run expects 4"):
        demos.check_for((120, 160), "uint8", 4, 5)


def test_remember_adds_the_memory_a_memory_recording_of_the_same_flights_stores(tmp_path):
    """`oda demos remember`: two flights recorded without memory, given 16 sectors after
    the fact, hold exactly the vectors a `--memory 16` recording of them stores (the
    memory forgets at the second flight's reset); the rest of the file is unchanged, and
    a file that has memory already, another env's file, or the source as --out is refused."""
    plain = record_cli(tmp_path / "plain.safetensors", "--flights", "2")
    remembered = tmp_path / "remembered.safetensors"
    res = runner.invoke(app, ["demos", "remember", str(tmp_path / "plain.safetensors"),
                              "--out", str(remembered), "--memory", "16"])  # fmt: skip
    assert res.exit_code == 0, res.output
    got = read_demos(remembered)
    want = record_cli(tmp_path / "mem.safetensors", "--flights", "2", "--memory", "16")
    assert plain.arrays["first"].sum() == 2 and got.meta["memory"] == "16"
    assert np.array_equal(got.arrays["vecs"], want.arrays["vecs"])
    for name in ("frames", "first", "actions", "rewards", "terminated", "truncated"):
        assert np.array_equal(got.arrays[name], plain.arrays[name]), name
    res = runner.invoke(app, ["demos", "remember", str(remembered), "--out", str(tmp_path / "again.safetensors")])  # fmt: skip
    assert res.exit_code == 2 and "already recorded with --memory 16" in res.output
    res = runner.invoke(app, ["demos", "remember", str(remembered), "--out", str(remembered)])
    assert res.exit_code == 2 and "the source is kept" in res.output
    write_demos(tmp_path / "cartpole.safetensors", cartpole_records(), {"env": "CartPole-v1"})
    res = runner.invoke(app, ["demos", "remember", str(tmp_path / "cartpole.safetensors"),
                              "--out", str(tmp_path / "c.safetensors")], env={"COLUMNS": "300"})  # fmt: skip
    assert res.exit_code == 2 and "needs oda/UavNav-v0 records" in res.output


def test_recording_refuses_validation_seeds(tmp_path):
    res = runner.invoke(app, ["demos", "record", str(tmp_path / "x.safetensors"),
                              "--flights", "2", "--seed-base", "999999999"])  # fmt: skip
    assert res.exit_code == 2 and "training seeds only" in res.output
    assert not (tmp_path / "x.safetensors").exists()
    res = runner.invoke(app, ["demos", "record", str(tmp_path / "x.npz")])
    assert res.exit_code == 2 and "*.safetensors" in res.output


def test_demos_info_tells_what_a_file_holds(tmp_path):
    write_demos(tmp_path / "d.safetensors", cartpole_records(), {"teacher": "test"})
    res = runner.invoke(app, ["demos", "info", str(tmp_path / "d.safetensors")])
    assert res.exit_code == 0, res.output
    assert "episodes   3, transitions 15" in res.output and "1:15" in res.output
    res = runner.invoke(app, ["demos", "info", str(tmp_path / "none.safetensors")])
    assert res.exit_code == 2 and "does not exist" in res.output


# ---- behaviour cloning: the "bc" pre-training loss ------------------------------------------


def test_imitation_loss_hand_computed():
    q = torch.tensor([[1.0, 2.0, 0.0], [5.0, 0.0, 0.0]])
    # −log(e² / (e + e² + 1)) = log(1 + e⁻¹ + e⁻²) = 0.40761; the unlabelled row is ignored
    loss = imitation_loss(q, torch.tensor([1, 2]), torch.tensor([True, False]))
    assert float(loss) == pytest.approx(0.40761, abs=1e-5)
    assert float(imitation_loss(q, torch.tensor([1, 2]), torch.tensor([False, False]))) == 0.0


def test_imitate_makes_the_demonstrators_action_the_greedy_one():
    arrays = cartpole_records(episodes=4)
    arrays["actions"] = np.where(arrays["first"], 0, 2).astype(np.int64)  # a_E = 2 always
    buf = ReplayBuffer(capacity=10, frame_shape=(4,), frame_dtype="float32", vec_dim=0,
                       stack=1, demo_capacity=32, prioritized=True)  # fmt: skip
    for c in Demos(arrays, name="d").chunks(actor="demos:0:d"):
        buf.add_chunk(c)
    agent = DQNAgent(DQNConfig(batch_size=16, lr=1e-2), generic_net_config((4,), "float32", 3, 1))
    priorities = buf.demos.tree.get(np.arange(24)).copy()
    for _ in range(60):
        st = agent.imitate(buf.sample(16, demos_only=True))
        assert st.td_abs is None  # nothing bootstrapped: no new priorities
    b = buf.sample(16, demos_only=True)
    with torch.no_grad():
        q = agent.online(torch.from_numpy(b.obs), torch.from_numpy(b.obs_vec))
    assert (q.argmax(1) == 2).all() and agent.updates == 60
    assert np.array_equal(buf.demos.tree.get(np.arange(24)), priorities)


# ---- the learner: pre-training, then the replay ratio on online updates -----------------

QUIET = {"tensorboard": False}
DQN = DQNConfig(batch_size=8, min_fill=20, replay_ratio=4.0, weights_every=5, capacity=500,
                demo_capacity=64, pretrain_updates=12, n_step=2)  # fmt: skip


def online_chunk(seq: int, n: int = 10) -> wire.ExpChunk:
    first = np.arange(n) == 0
    return wire.ExpChunk(
        actor="a0", seq=seq, policy_version=0,
        frames=np.full((n, 4), 1000.0 + seq, np.float32), vecs=np.zeros((n, 0), np.float32),
        first=first & (seq == 0), actions=np.ones(n, np.int64), rewards=np.ones(n, np.float32),
        terminated=np.zeros(n, bool), truncated=np.zeros(n, bool),
    )  # fmt: skip


@pytest.mark.parametrize("loss", ["dqfd", "bc"])
def test_learner_pretrains_on_a_file_then_counts_only_online_updates(tmp_path, loss):
    path = write_demos(tmp_path / "d.safetensors", cartpole_records(), {})
    port = zs.free_port()
    dqn = DQNConfig(**{**DQN.to_json(), "pretrain_loss": loss})
    with (
        running_learner(tmp_path, port, demo_files=(path,), dqn=dqn, **QUIET) as learner,
        client(port) as session,
    ):
        assert learner.demo_file_records == 18 and learner.replay.demos.transitions_added == 15
        wait_for(lambda: learner.pretrained == 12, 60, "12 pre-training updates")
        assert learner.agent.updates == 12 and learner.stats.inserted == 0
        assert learner._due() == 0  # no online data yet: the replay ratio owes nothing
        pub = session.declare_publisher(keys.exp(RUN, "a0"))
        for seq in range(4):  # 40 online transitions (the first record is a reset)
            pub.put(wire.encode(online_chunk(seq)))
        wait_for(lambda: learner.stats.inserted == 39, 30, "online chunks inserted")
        # ⌊(39 − 20) · 4 / 8⌋ = 9 online updates, on top of the 12 of pre-training
        wait_for(lambda: learner.agent.updates == 21, 60, "9 online updates")
        assert updates_due(39, learner.agent.updates - learner.pretrained, dqn) == 0
        pub.undeclare()
        # the metrics snapshot is refreshed by the learner's loop: wait for one taken after
        wait_for(lambda: learner.stats.frozen.get("teacher/pretrain_updates") == 12, 30, "metrics")
        assert learner.stats.frozen["teacher/demo_file_records"] == 18
    # the resumed run neither reloads the file nor pre-trains again
    with running_learner(tmp_path, port, demo_files=(path,), dqn=dqn, resume=True) as again:
        assert again.pretrained == 12 and again.demo_file_records == 0
        assert again.replay.demos.transitions_added == 15 and again._due() == 0


def test_learner_refuses_demonstrations_it_cannot_hold(tmp_path):
    path = write_demos(tmp_path / "d.safetensors", cartpole_records(episodes=20), {})  # 120
    port = zs.free_port()
    uav = write_demos(tmp_path / "u.safetensors", {**cartpole_records(),
                      "frames": np.zeros((18, 3, 3), np.uint8)}, {})  # fmt: skip
    no_demos = DQNConfig(**{**DQN.to_json(), "demo_capacity": 0})
    for overrides, message in (
        ({"demo_files": (path,)}, "120 records do not fit --demo-capacity 64"),
        ({"demo_files": (uav,)}, r"the run expects float32\[4\]"),
        ({"dqn": no_demos}, "no demonstrations to pre-train on"),
    ):
        with pytest.raises(LearnerError, match=message), running_learner(tmp_path, port, **{"dqn": DQN, **overrides}):  # fmt: skip
            pass


def test_learner_cli_checks_demos_before_starting(tmp_path):
    res = runner.invoke(app, ["learner", "--pretrain-updates", "10"])
    assert res.exit_code == 2 and "give --demos FILE" in res.output
    res = runner.invoke(app, ["learner", "--demos", str(tmp_path / "none.safetensors")])
    assert res.exit_code == 2 and "does not exist" in res.output
    path = write_demos(tmp_path / "d.safetensors", cartpole_records(), {})
    res = runner.invoke(app, ["learner", "--demos", str(path)])
    assert res.exit_code == 2 and "--demo-capacity" in res.output


def test_offline_training_is_the_learners_pre_training_update_for_update(tmp_path):
    """learner/offline.py runs what the learner process runs before any online data: the
    same buffer, the same batches, the same loss: the weights agree exactly."""
    from learner.offline import train_offline

    path = write_demos(tmp_path / "d.safetensors", cartpole_records(), {})
    dqn = DQNConfig(**{**DQN.to_json(), "demo_loss": "ce", "demo_weight": 4.0})
    with running_learner(tmp_path, zs.free_port(), demo_files=(path,), dqn=dqn, **QUIET) as learner:
        wait_for(lambda: learner.pretrained == 12, 60, "12 pre-training updates")
        expected = {k: v.clone() for k, v in learner.agent.online.state_dict().items()}
    seen = []
    result = train_offline([path], dqn, 12, "CartPole-v1", lambda i, st: seen.append(i))
    assert result.records == 18 and result.agent.updates == 12 and seen == list(range(1, 13))
    got = result.agent.online.state_dict()
    assert all(torch.equal(got[k], v) for k, v in expected.items())
    with pytest.raises(DemoFileError, match="the run expects float32"):
        uav = {**cartpole_records(), "frames": np.zeros((18, 3, 3), np.uint8)}
        train_offline([write_demos(tmp_path / "u.safetensors", uav, {})], dqn, 1, "CartPole-v1")
