"""The soak's buffer check (issue 21): every stored transition equals what its actor saw.

`actors/audit.py` windows on hand-built chunks (reset padding, a torn last line), and a
real two-env actor over Zenoh on loopback into a real learner whose small ring wraps: every
live transition matches the actors' logs, and a single swapped frame or a chain pointer
moved to another stream is caught."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from actors.audit import AUDIT_ENV, AuditLog, crc, windows
from bench.stack_audit import check_stacks
from common.task import ENV_ID
from learner.dqn import DQNConfig
from tests.replay_support import chunk

torch.set_num_threads(1)


def frames(*values):
    return np.array([[v] for v in values], np.uint8)


def test_windows_pad_with_the_reset_frame_and_skip_a_torn_line(tmp_path):
    log = AuditLog(tmp_path, "a", 7)
    f = frames(10, 11, 12)
    z = np.zeros(3, bool)
    vecs = np.arange(3, dtype=np.float32).reshape(3, 1)
    log.write(chunk("a", 0, f, vecs, [True, False, False], [0, 2, 1], [0, 1.5, -2], z, z))
    log.close()
    with log.path.open("a") as torn:  # a killed actor's half-written line
        torn.write('{"stream": "a", "seq": 1, "frame_')
    c = [crc(x) for x in f]
    v = [crc(x) for x in vecs]
    assert windows(tmp_path, stack=2) == {
        ((c[0], c[0], c[1]), v[0], v[1], 2, 1.5, False),  # s = (f0, f0): the reset stack
        ((c[0], c[1], c[2]), v[1], v[2], 1, -2.0, False),
    }


@pytest.mark.slow
def test_every_stored_transition_is_one_its_actor_flew(tmp_path, monkeypatch):
    from waiting import wait_for

    from actors.actor import ActorConfig
    from common import zenoh_setup as zs
    from tests.test_learner import client, fly_into, running_learner

    audit = tmp_path / "audit"
    monkeypatch.setenv(AUDIT_ENV, str(audit))
    port = zs.free_port()
    dqn = DQNConfig(batch_size=8, min_fill=30, replay_ratio=2.0, capacity=64)  # wraps
    cfg = ActorConfig(run="t", name="s", env_id=ENV_ID, chunk_steps=8, seed=5, envs=2,
                      max_env_steps=120, drain_s=10.0)  # fmt: skip
    with running_learner(tmp_path, port, env_id=ENV_ID, dqn=dqn) as learner, client(port) as s:
        fly_into(learner, s, cfg)
        wait_for(lambda: learner.replay.total >= 100, 30, "records inserted")
        replay = learner.replay
        assert replay.total > replay.capacity  # the ring has overwritten its oldest records
        assert len(list(audit.glob("*.jsonl"))) == 2  # one log per env stream
        report = check_stacks(replay, audit)
        assert report["ok"] and report["checked"] > 20, report
        slot = int(np.flatnonzero(replay.is_transition[: replay.size])[0])
        replay.frames[slot] = 255 - replay.frames[slot]  # one corrupted frame
        assert check_stacks(replay, audit)["mismatched"] >= 1
        replay.frames[slot] = 255 - replay.frames[slot]
        assert check_stacks(replay, audit)["mismatched"] == 0
        # a chain that jumps to the other stream's record: no actor flew that
        a, b = replay.streams["s.0"].last_id, replay.streams["s.1"].last_id
        replay.prev[a % replay.capacity] = b
        assert check_stacks(replay, audit)["mismatched"] >= 1
