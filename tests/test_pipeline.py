"""The distributed core end to end: real `oda learner` and `oda actor` processes, real
Zenoh on loopback, CartPole-v1 to keep it fast.

One learner process serves the module's tests in order: the round trip, bad messages on
every key, an actor SIGKILLed mid-chunk, a learner restarted with --resume; then a tiny
`oda up` runs on its own.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys

import msgpack
import pytest
from waiting import wait_for

from common import keys, wire
from common import zenoh_setup as zs
from common.metrics import collect_metrics

pytestmark = pytest.mark.slow
RUN = "pipe"
ENV = "CartPole-v1"
LEARNER_ARGS = ("--min-fill", "64", "--batch-size", "16", "--replay-ratio", "2")
LEARNER_ARGS += ("--weights-every", "5", "--capacity", "5000")  # small: quick to save/restore


def oda(*args: str, log=None) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "common.app.cli", *args], stdout=log, stderr=subprocess.STDOUT
    )


class Net:
    """The module's learner process, a client session and helpers to read metrics."""

    def __init__(self, tmp, session, port) -> None:
        self.tmp, self.session, self.port = tmp, session, port
        self.endpoint = zs.loopback(port)
        self.learner: subprocess.Popen | None = None
        self.actors: dict[str, subprocess.Popen] = {}

    def start_learner(self, resume: bool = False) -> None:
        args = ["learner", "--run", RUN, "--env", ENV, "--listen", self.endpoint]
        args += ["--runs-dir", str(self.tmp), *LEARNER_ARGS]
        log = (self.tmp / f"learner{'-resumed' if resume else ''}.log").open("ab")
        self.learner = oda(*args, *(["--resume", RUN] if resume else []), log=log)
        wait_for(lambda: self.metrics("learner"), 60, "the learner's metrics")

    def start_actor(self, name: str, chunk_steps: int = 16) -> None:
        args = ["actor", "--run", RUN, "--env", ENV, "--name", name, "--connect", self.endpoint]
        args += ["--chunk-steps", str(chunk_steps), "--torch-threads", "1", "--seed", "1"]
        self.actors[name] = oda(*args, log=(self.tmp / f"{name}.log").open("ab"))

    def metrics(self, role: str, ident: str | None = None) -> dict:
        for c in collect_metrics(self.session, RUN, timeout_s=2.0):
            if c.role == role and (ident is None or c.ident == ident):
                return c.values
        return {}

    def grows(self, role: str, ident: str | None, key: str, timeout_s: float = 30.0) -> None:
        """The metric `key` rises above its present value (work goes on)."""
        before = self.metrics(role, ident).get(key) or 0
        wait_for(lambda: (self.metrics(role, ident).get(key) or 0) > before, timeout_s, f"{key}↑")


@pytest.fixture(scope="module")
def net(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("pipeline")
    port = zs.free_port()
    with zs.open_session(zs.ZenohOptions(connect=(zs.loopback(port),), connect_timeout_s=0)) as s:
        n = Net(tmp, s, port)
        n.start_learner()
        try:
            yield n
        finally:
            for p in [*n.actors.values(), n.learner]:
                if p.poll() is None:
                    p.send_signal(signal.SIGTERM)
            for p in [*n.actors.values(), n.learner]:
                try:
                    p.wait(30)
                except subprocess.TimeoutExpired:
                    p.kill()


def test_actor_learner_weights_actor_round_trip(net):
    net.start_actor("a1")
    wait_for(lambda: (net.metrics("learner").get("charts/updates") or 0) > 0, 60, "learner updates")
    # The actor acts with weights that the learner trained on its experience.
    version = wait_for(lambda: net.metrics("actor", "a1").get("policy_version"), 30, "adoption")
    assert version >= 1 and net.metrics("actor", "a1")["weights/adopted"] >= 1
    assert_none_lost_silently(net, "a1")


def assert_none_lost_silently(net: Net, actor: str) -> None:
    """Every chunk is acked, pending, or dropped by the actor's full backlog (counted), and
    the learner's seq gaps are only those drops: nothing vanished in transit. (CartPole
    outruns a learner on a shared CPU, so a full backlog is possible here.)"""

    def balanced():
        m = net.metrics("actor", actor)
        settled = (
            m["delivery/chunks_acked"]
            + m["delivery/chunks_dropped"]
            + m["delivery/chunks_abandoned"]
        )
        ok = (
            m["delivery/chunks_acked"] >= 1
            and settled + m["delivery/backlog"] + m["delivery/in_flight"]
            == m["delivery/chunks_submitted"]
        )
        return m if ok else None

    # The actor keeps flying while its metrics are read, and one snapshot can catch a chunk
    # between two counters (off by one, once in a CI run); a chunk really lost stays missing
    # from every snapshot, so the books must balance in one within the timeout.
    m = wait_for(balanced, 20, f"{actor}'s chunk counts to balance")
    assert m["delivery/chunks_abandoned"] == 0
    lost = net.metrics("learner").get(f"replay/lost_chunks/{actor}", 0)
    assert lost <= net.metrics("actor", actor)["delivery/chunks_dropped"]


def test_bad_messages_on_every_key_are_rejected_and_counted(net):
    chunk = msgpack.unpackb(_valid_chunk())
    bad = {
        "not_msgpack": b"\xc1garbage",
        "truncated": _valid_chunk()[:-7],
        "bad_version": msgpack.packb({**chunk, "v": 99}),
    }
    for reason, payload in bad.items():
        net.session.put(keys.exp(RUN, "evil"), payload)
        net.session.put(keys.episodes(RUN, "evil"), payload)
        net.session.put(keys.ack(RUN, "a1"), payload)
        # Weights come through a ring of 1: the learner's own next broadcast may replace a
        # bad one before the actor polls, so put it again until the actor has counted it.
        want = "not_msgpack" if reason == "truncated" else reason
        before = net.metrics("actor", "a1").get(f"weights/rejected/{want}", 0)
        wait_for(
            lambda want=want, before=before, payload=payload: (
                net.session.put(keys.weights(RUN), payload),
                net.metrics("actor", "a1").get(f"weights/rejected/{want}", 0) > before,
            )[1],
            20, f"actor rejects {reason} weights",
        )  # fmt: skip
    learner = wait_for(
        lambda: (m := net.metrics("learner")).get("rejected/bad_version", 0) >= 2 and m, 20,
        "learner rejections",
    )  # fmt: skip
    assert learner["rejected/not_msgpack"] >= 4  # garbage + truncated, on exp and episodes
    a1 = net.metrics("actor", "a1")
    assert {k for k in a1 if k.startswith("weights/rejected/")} == {
        "weights/rejected/not_msgpack",
        "weights/rejected/bad_version",
    }
    assert a1["weights/adopted"] >= 1 and a1["policy_version"] >= 1  # good weights still land
    acks_rejected = {k: v for k, v in a1.items() if k.startswith("delivery/acks_rejected/")}
    assert acks_rejected == {
        "delivery/acks_rejected/not_msgpack": 2,
        "delivery/acks_rejected/bad_version": 1,
    }
    net.grows("learner", None, "charts/updates")  # training goes on
    net.grows("actor", "a1", "delivery/chunks_acked")


def _valid_chunk() -> bytes:
    import numpy as np

    n = 4
    return wire.encode(
        wire.ExpChunk("evil", 0, 0, np.zeros((n, 4), np.float32), np.zeros((n, 0), np.float32),
                      np.ones(n, bool), np.zeros(n, np.int64), np.zeros(n, np.float32),
                      np.zeros(n, bool), np.zeros(n, bool))
    )  # fmt: skip


def test_actor_killed_mid_chunk_leaves_the_learner_running(net):
    net.start_actor("victim", chunk_steps=512)  # a big chunk: a kill lands mid-chunk
    wait_for(
        lambda: net.metrics("actor", "victim").get("delivery/chunks_acked"),
        60,
        "victim's first ack",
    )
    net.actors["victim"].send_signal(signal.SIGKILL)
    net.actors["victim"].wait(10)
    assert net.learner.poll() is None
    net.grows("learner", None, "charts/updates")
    net.grows("actor", "a1", "delivery/chunks_acked")
    # Its unsent records died with it; what it had sent was taken without a gap.
    assert net.metrics("learner").get("replay/lost_chunks/victim", 0) == 0
    assert_none_lost_silently(net, "a1")


def test_learner_restarted_with_resume_keeps_its_buffer_and_actors_carry_on(net):
    before = net.metrics("learner")
    net.learner.send_signal(signal.SIGTERM)
    assert net.learner.wait(60) == 0  # a clean stop writes the last checkpoint
    acked_while_away = net.metrics("actor", "a1")["delivery/chunks_acked"]
    net.start_learner(resume=True)
    after = net.metrics("learner")
    assert after["replay/size"] >= before["replay/size"] > 0
    assert after["charts/updates"] >= before["charts/updates"]
    net.grows("learner", None, "replay/inserts")
    # The actor re-dialled the learner by itself and its chunks are acked again.
    wait_for(
        lambda: net.metrics("actor", "a1")["delivery/chunks_acked"] > acked_while_away,
        30,
        "acks again",
    )
    assert net.actors["a1"].poll() is None


def test_tiny_oda_up_end_to_end(tmp_path):
    cmd = [
        "up",
        "--env",
        ENV,
        "--actors",
        "1",
        "--minutes",
        "1.5",
        "--episodes",
        "5",
        "--run",
        "tiny",
    ]
    cmd += [
        "--runs-dir",
        str(tmp_path),
        "--learner-arg=--min-fill=64",
        "--learner-arg=--capacity=2000",
    ]
    proc = oda(*cmd, log=subprocess.PIPE)
    out, _ = proc.communicate(timeout=120)
    text = out.decode(errors="replace")
    assert proc.returncode == 0, text[-2000:]
    run_dir = tmp_path / "tiny"
    episodes = [json.loads(line) for line in (run_dir / "episodes.jsonl").read_text().splitlines()]
    assert episodes and {"return", "length", "actor", "policy_version"} <= set(episodes[0])
    assert {"charts/episodic_return", "charts/episodic_length"} <= set(episodes[0])
    assert (run_dir / "reward_curve.png").stat().st_size > 1000
    assert (run_dir / "checkpoints").is_dir() and any((run_dir / "checkpoints").iterdir())
    assert json.loads((run_dir / "up.json").read_text())["actors"] == 1
    assert "5 episodes" in text and "oda up --run tiny --resume" in text and "oda eval" in text
    # piped, not a terminal: plain status lines instead of the live table (issue 18, part 6)
    assert " min] episodes " in text and " · steps/s " in text
