"""Checkpoints: a restored learner continues exactly (weights, target, Adam, counters,
RNG, replay), writes are atomic and in the background, nothing needs pickle."""

import hashlib
import json

import numpy as np
import torch

from common.net_config import NetConfig, generic_net_config
from learner import manifest
from learner.checkpoint import (
    CheckpointWriter,
    latest_checkpoint,
    load_checkpoint,
    load_sound_checkpoint,
    restore_agent,
    take_snapshot,
    write_checkpoint,
)
from learner.dqn import DQNAgent, DQNConfig
from learner.replay import ReplayBuffer
from tests.replay_support import chunk

torch.set_num_threads(1)
NET = generic_net_config((3,), "float32", n_actions=2, stack=2, hidden=16)


def _filled_replay(n=200, seed=0):
    buf = ReplayBuffer(
        capacity=150, frame_shape=(3,), frame_dtype="float32", vec_dim=0, stack=2, seed=seed
    )
    rng = np.random.default_rng(seed)
    first = rng.random(n) < 0.1
    first[0] = True
    frames = rng.normal(size=(n, 3)).astype(np.float32)
    actions, rewards = rng.integers(0, 2, n), rng.normal(size=n).astype(np.float32)
    z, no_vec = np.zeros(n, bool), np.zeros((n, 0), np.float32)
    for seq, i in enumerate(range(0, n, 50)):
        j = slice(i, i + 50)
        buf.add_chunk(
            chunk("a", seq, frames[j], no_vec[j], first[j], actions[j], rewards[j], z[j], z[j])
        )
    return buf


def _trained_agent(buf, updates=5):
    agent = DQNAgent(
        DQNConfig(algo="double-dueling", batch_size=16, lr=1e-2, target_sync_every=3), NET
    )
    for _ in range(updates):
        agent.update(buf.sample(16))
    return agent


def test_restore_continues_exactly(tmp_path):
    buf = _filled_replay()
    agent = _trained_agent(buf)
    counters = {"updates": agent.updates, "step": 1234, "version": 7}
    path = write_checkpoint(tmp_path, take_snapshot(agent, counters, buf), buf)
    assert latest_checkpoint(tmp_path) == path
    assert {p.suffix for p in path.rglob("*") if p.is_file()} == {".safetensors", ".json", ".npy"}

    loaded = load_checkpoint(path)
    fresh = DQNAgent(
        DQNConfig(**loaded.state["dqn_config"]), NetConfig.from_json(loaded.state["net_config"])
    )
    restore_agent(fresh, loaded)
    assert loaded.state["counters"]["step"] == 1234 and fresh.updates == agent.updates
    # same next batch, same next update, same RNG draws afterwards
    b1, b2 = buf.sample(16), loaded.replay.sample(16)
    assert np.array_equal(b1.obs, b2.obs) and np.array_equal(b1.actions, b2.actions)
    s1, s2 = agent.update(b1), fresh.update(b2)
    assert s1.loss == s2.loss
    for a, b in zip(agent.online.parameters(), fresh.online.parameters(), strict=True):
        assert torch.equal(a, b)
    torch.set_rng_state(loaded.torch_rng)
    x = torch.rand(3)
    torch.set_rng_state(loaded.torch_rng)
    assert torch.equal(x, torch.rand(3))


def test_model_file_carries_net_config(tmp_path):
    buf = _filled_replay()
    agent = _trained_agent(buf, 1)
    path = write_checkpoint(tmp_path, take_snapshot(agent, {"updates": 1}, buf), buf)
    from common.weights import read_metadata

    meta = read_metadata((path / "model.safetensors").read_bytes())
    assert json.loads(meta["net"])["dueling"] is True and meta["algo"] == "double-dueling"


def test_background_writer_atomic_and_pruned(tmp_path):
    buf = _filled_replay()
    agent = _trained_agent(buf, 1)
    writer = CheckpointWriter(tmp_path, keep=2)
    (tmp_path / ".tmp-ckpt-999999999").mkdir()  # a crashed write: never picked
    for _ in range(3):
        agent.update(buf.sample(16))
        assert writer.submit(take_snapshot(agent, {"updates": agent.updates}, buf), buf)
        writer.wait(30)
    assert writer.written == 3 and writer.last_error is None
    names = sorted(p.name for p in tmp_path.glob("ckpt-*"))
    assert names == ["ckpt-000000003", "ckpt-000000004"]
    assert latest_checkpoint(tmp_path).name == "ckpt-000000004"


def test_inserts_during_write_are_excluded_on_load(tmp_path):
    buf = _filled_replay()
    agent = _trained_agent(buf, 1)
    snap = take_snapshot(agent, {"updates": 1}, buf)
    total_at_snapshot = buf.total
    # more inserts after the snapshot, before the arrays are written (as if concurrent)
    more = _filled_replay(n=40, seed=1)
    arrays = more.state_arrays()
    first = np.zeros(40, bool)
    first[0] = True
    buf.add_chunk(
        chunk(
            "b",
            0,
            arrays["frames"][:40],
            np.zeros((40, 0), np.float32),
            first,
            arrays["actions"][:40],
            arrays["rewards"][:40],
            first & False,
            first & False,
        )
    )
    path = write_checkpoint(tmp_path, snap, buf)
    replay = load_checkpoint(path).replay
    assert replay.total == total_at_snapshot and replay.floor == buf.total - buf.capacity
    assert "b" not in replay.streams
    ids = replay.ids[: replay.size]
    sampled = replay.sample(64)
    assert sampled.obs.shape == (64, 2, 3)
    assert ids.max() >= total_at_snapshot  # torn slots are present in the file …
    live = (ids >= replay.floor) & (ids < replay.total)
    assert live.sum() == total_at_snapshot - replay.floor  # … but only consistent ones count


def _two_checkpoints(root):
    """ckpt-…1 and ckpt-…2 (the newest), each with its manifest."""
    buf = _filled_replay()
    agent = _trained_agent(buf, 1)
    older = write_checkpoint(root, take_snapshot(agent, {"updates": 1}, buf), buf)
    agent.update(buf.sample(16))
    newest = write_checkpoint(root, take_snapshot(agent, {"updates": 2}, buf), buf)
    return older, newest


def test_every_file_is_in_the_manifest_with_its_sha256(tmp_path):
    _, newest = _two_checkpoints(tmp_path)
    listed = json.loads((newest / "manifest.json").read_text())["files"]
    on_disk = {p.relative_to(newest).as_posix() for p in newest.rglob("*") if p.is_file()}
    assert set(listed) == on_disk - {"manifest.json"} and "replay/frames.npy" in listed
    model = (newest / "model.safetensors").read_bytes()
    assert listed["model.safetensors"] == {
        "bytes": len(model),
        "sha256": hashlib.sha256(model).hexdigest(),
    }
    assert manifest.check(newest) is None


def test_a_truncated_newest_checkpoint_is_passed_over_for_the_one_before(tmp_path):
    older, newest = _two_checkpoints(tmp_path)
    frames = newest / "replay" / "frames.npy"
    size = frames.stat().st_size
    with frames.open("r+b") as f:  # a write cut short
        f.truncate(size - 100)
    loaded, skipped = load_sound_checkpoint(tmp_path)
    assert loaded.path == older and loaded.state["counters"]["updates"] == 1
    assert skipped == [(newest, f"replay/frames.npy has {size - 100} bytes, the manifest {size}")]


def test_a_flipped_byte_is_caught_and_the_learner_names_it_in_one_line(tmp_path, pair):
    from learner.config import LearnerConfig
    from learner.learner import Learner

    older, newest = _two_checkpoints(tmp_path / "flip" / "checkpoints")
    model = newest / "model.safetensors"
    data = bytearray(model.read_bytes())
    data[len(data) // 2] ^= 0x01  # one bit of one weight: safetensors would load it
    model.write_bytes(bytes(data))
    assert manifest.check(newest) == "model.safetensors does not match its sha256"
    cfg = LearnerConfig(run="flip", env_id="CartPole-v1", runs_dir=tmp_path, resume=True)
    learner = Learner(cfg, pair[0])
    assert learner.resumed_from == str(older) and learner.agent.updates == 1
    assert learner.resume_note == (
        "passed over ckpt-000000002 model.safetensors does not match its sha256; "
        "resuming from ckpt-000000001"
    )


def _demo_chunk(seq: int, n: int = 20) -> object:
    rng = np.random.default_rng(seq)
    first, z = np.arange(n) == 0, np.zeros(n, bool)
    frames = rng.normal(size=(n, 3)).astype(np.float32)
    return chunk("teacher", seq, frames, np.zeros((n, 0), np.float32), first & (seq == 0),
                 rng.integers(0, 2, n), np.ones(n, np.float32), z, z, demo=True)  # fmt: skip


def test_an_unchanged_demonstration_partition_is_linked_not_written_again(tmp_path):
    """A run on demonstration files alone keeps the same partition all along: the next
    checkpoint hard-links its arrays (their priorities excepted, which training moves),
    the manifest vouches for them, and the partition loads whole; once a demonstration
    chunk arrives, the arrays are written afresh."""
    buf = ReplayBuffer(capacity=150, frame_shape=(3,), frame_dtype="float32", vec_dim=0,
                       stack=2, demo_capacity=64, prioritized=True)  # fmt: skip
    buf.add_chunk(_demo_chunk(0))
    agent = _trained_agent(_filled_replay())

    def save(updates: int):
        agent.updates = updates
        snap = take_snapshot(agent, {"updates": updates}, buf)
        return write_checkpoint(tmp_path, snap, buf, keep=2) / "replay"

    def inode(replay_dir, name):
        return (replay_dir / f"demo.{name}.npy").stat().st_ino

    first = save(1)
    buf.demos.update_priorities(np.arange(5), np.full(5, 7.0))  # training moved them
    second = save(2)
    assert inode(second, "frames") == inode(first, "frames")
    assert inode(second, "ids") == inode(first, "ids")
    assert inode(second, "priorities") != inode(first, "priorities")
    assert inode(second, "frames") != (second / "frames.npy").stat().st_ino
    assert manifest.check(second.parent) is None
    live, loaded = buf.state_arrays(), load_checkpoint(second.parent).replay.state_arrays()
    for name in ("demo.frames", "demo.ids", "demo.actions", "frames"):
        assert np.array_equal(loaded[name], live[name]), name
    assert np.array_equal(np.load(second / "demo.priorities.npy"), live["demo.priorities"])
    buf.add_chunk(_demo_chunk(1))  # a teacher's chunk: the partition changed
    third = save(3)
    assert inode(third, "frames") != inode(second, "frames")
    assert not first.exists() and manifest.check(second.parent) is None  # links outlive it
    assert np.array_equal(
        load_checkpoint(third.parent).replay.demos.state_arrays()["frames"],
        buf.demos.state_arrays()["frames"],
    )
