"""Issue 18's delivery path: the RFC 6298 resend timer on hand-computed numbers, the
learner's staging queue and credit, and the credit-window sender against a real Zenoh
peer on loopback (probe resends, Karn's rule, credit, pacing)."""

from __future__ import annotations

import threading

import numpy as np
import pytest
from waiting import wait_until

from actors.experience import ChunkBuilder, CreditSender, RtoEstimator
from common import keys, wire
from common import zenoh_setup as zs
from learner.ingest import DUPLICATE, FULL, NEW, Staging

RUN = "t-delivery"


def test_rto_follows_rfc_6298_by_hand():
    """R = 0.4: SRTT 0.4, RTTVAR 0.2, RTO 0.4 + 4·0.2 = 1.2. Then R = 0.2:
    RTTVAR = 0.75·0.2 + 0.25·|0.4 − 0.2| = 0.2, SRTT = 0.875·0.4 + 0.125·0.2 = 0.375,
    RTO = 0.375 + 0.8 = 1.175. Two timeouts double it twice (2.35, 4.7), the max clamps."""
    e = RtoEstimator(initial_s=1.0, min_s=0.2, max_s=5.0)
    assert e.rto == 1.0 and e.srtt is None
    e.sample(0.4)
    assert (e.srtt, e.rttvar, e.rto) == pytest.approx((0.4, 0.2, 1.2))
    e.sample(0.2)
    assert (e.srtt, e.rttvar, e.rto) == pytest.approx((0.375, 0.2, 1.175))
    e.backoff()
    assert e.rto == pytest.approx(2.35)
    e.backoff()
    e.backoff()
    assert e.rto == 5.0  # 9.4 clamped
    e.sample(0.375)  # a sample recomputes from SRTT/RTTVAR: 0.375 + 4·0.15 = 0.975
    assert e.rttvar == pytest.approx(0.15) and e.rto == pytest.approx(0.975)
    steady = RtoEstimator(min_s=0.2)
    for _ in range(60):
        steady.sample(0.01)  # RTTVAR decays towards 0: RTO floors at min_s
    assert steady.rto == 0.2


def _chunk(seq: int, inc: int = 1) -> wire.ExpChunk:
    n = 2
    return wire.ExpChunk(
        actor="a", seq=seq, incarnation=inc, policy_version=0,
        frames=np.zeros((n, 4), np.float32), vecs=np.zeros((n, 0), np.float32),
        first=np.array([True, False]), actions=np.zeros(n, np.int64),
        rewards=np.zeros(n, np.float32), terminated=np.zeros(n, bool),
        truncated=np.zeros(n, bool),
    )  # fmt: skip


def test_staging_detects_duplicates_bounds_the_queue_and_grants_credit():
    st = Staging(max_chunks=4, per_actor=3)
    assert st.offer("a", _chunk(0), False, 0.0) == NEW
    assert st.offer("a", _chunk(1), False, 0.0) == NEW
    assert st.offer("a", _chunk(1), False, 0.0) == DUPLICATE  # a resend of a staged chunk
    assert st.acked_seq("a") == 1 and st.credit("a", 0.0) == 3 - 2
    assert st.offer("a", _chunk(0, inc=2), False, 0.0) == NEW  # restarted actor: seq 0 again
    assert st.acked_seq("a") == 0 and st.credit("a", 0.0) == 0  # 3 staged, quota 3
    # a second actor halves the quota: min(3, 4 // 2) = 2
    assert st.offer("b", _chunk(0), True, 0.0) == DUPLICATE  # the replay buffer knew it
    assert st.offer("b", _chunk(5), False, 0.0) == NEW
    assert st.credit("b", 0.0) == 2 - 1 and st.credit("a", 0.0) == 0
    assert st.offer("b", _chunk(6), False, 0.0) == FULL and st.refused == 1  # 4 of 4
    assert [st.pop()[1].seq for _ in range(4)] == [0, 1, 0, 5] and st.pop() is None
    assert st.credit("a", 0.0) == 2 and st.credit("a", 100.0) == 3  # b idle: a's quota back
    assert sorted(st.actors()) == ["a", "b"]  # both keep their ack refresh
    st.forget_idle(700.0)  # silent 600 s with nothing staged: their books go
    assert st.actors() == []


class Receiver:
    """A real subscriber standing in for the learner: records seqs; acks on demand."""

    def __init__(self, session, actor: str) -> None:
        self.session, self.actor, self.seqs = session, actor, []
        self.lock = threading.Lock()
        self.sub = session.declare_subscriber(keys.exp(RUN, actor), self._on)

    def _on(self, sample) -> None:
        c = wire.decode(sample.payload.to_bytes(), wire.ExpChunk)
        with self.lock:
            self.seqs.append(c.seq)

    def ack(self, seq: int, credit: int | None = None) -> None:
        self.session.put(keys.ack(RUN, self.actor), wire.encode(wire.Ack(self.actor, seq, credit)))

    def close(self) -> None:
        self.sub.undeclare()


def _small(b: ChunkBuilder) -> wire.ExpChunk:
    b.add(np.zeros(4, np.float32), np.zeros(0, np.float32), True, 0)
    return b.take()


def _pump_until(sender: CreditSender, cond, timeout_s: float = 5.0) -> bool:
    return wait_until(lambda: (sender.pump(), cond())[1], timeout_s)


def test_a_timeout_resends_one_probe_and_its_ack_resends_exactly_the_lost(pair):
    """Seqs 0..3 go out; the receiver "loses" them (it restarted): one timeout resends only
    seq 0; its ack of exactly 0 proves 1..3 lost too, so they go at once — 4 resends for
    4 lost chunks, not a window's worth per timeout; no RTT sample from resends (Karn)."""
    learner, actor = pair
    recv = Receiver(learner, "p")
    sender = CreditSender(actor, RUN, "p", window=4, backlog=10, ack_timeout_s=0.4)
    b = ChunkBuilder("p", 1)
    try:
        assert wait_until(lambda: sender._pub.matching_status.matching)
        for _ in range(4):
            sender.submit(_small(b))
        sender.pump()
        assert wait_until(lambda: len(recv.seqs) == 4)
        assert sender.rto.rto == pytest.approx(0.2)  # initial: ack_timeout_s / 2
        assert _pump_until(sender, lambda: sender.stats.timeouts == 1)
        assert wait_until(lambda: len(recv.seqs) == 5) and recv.seqs[4] == 0
        assert sender.stats.resent == 1 and sender.rto.rto == pytest.approx(0.4)  # backed off
        recv.ack(0)
        assert _pump_until(sender, lambda: sender.stats.resent == 4)
        assert wait_until(lambda: len(recv.seqs) == 8) and recv.seqs[5:] == [1, 2, 3]
        recv.ack(3)
        assert _pump_until(sender, lambda: sender.pending == 0)
        assert sender.rto.samples == 0 and sender.stats.acked == 4  # Karn: no sample
        sender.submit(_small(b))
        sender.pump()
        recv.ack(4)  # a chunk sent once: an RTT sample, the backed-off RTO recomputed
        assert _pump_until(sender, lambda: sender.rto.samples == 1)
        assert sender.rto.srtt is not None and sender.rto.rto < 0.4
        assert sender.stats.abandoned == 0
    finally:
        sender.close()
        recv.close()


def test_credit_caps_the_chunks_in_flight_and_the_env_loop_waits_for_it(pair):
    learner, actor = pair
    recv = Receiver(learner, "c")
    sender = CreditSender(actor, RUN, "c", window=8, backlog=50, pace_backlog=3)
    b = ChunkBuilder("c", 1)
    try:
        assert wait_until(lambda: sender._pub.matching_status.matching)
        sender.submit(_small(b))
        sender.pump()
        assert wait_until(lambda: len(recv.seqs) == 1)
        recv.ack(0, credit=2)  # two more beyond seq 0
        assert _pump_until(sender, lambda: sender.credit == 2)
        for _ in range(6):
            sender.submit(_small(b))
            sender.pump()
        assert (
            wait_until(lambda: len(recv.seqs) == 3) and sender.snapshot()["delivery/in_flight"] == 2
        )
        assert sender.snapshot()["delivery/backlog"] == 4 and sender.needs_pacing()
        recv.ack(2, credit=0)  # received, but no room: nothing more may go
        assert _pump_until(sender, lambda: sender.credit == 0 and sender.stats.acked == 3)
        waited = sender.wait_for_room(0.3)
        assert 0.29 <= waited < 1.0 and sender.needs_pacing()  # timed out, still paced
        threading.Timer(0.2, lambda: recv.ack(2, credit=8)).start()
        waited = sender.wait_for_room(5.0)  # woken by the ack that reopens the credit
        assert 0.15 <= waited < 2.0 and not sender.needs_pacing()
        assert wait_until(lambda: len(recv.seqs) == 7) and sender.stats.resent == 0
        assert sender.stats.dropped == 0
    finally:
        sender.close()
        recv.close()


def test_a_credit_of_zero_lapses_when_its_learner_goes_quiet(pair):
    """A learner said "no room" (credit 0) and was restarted: the new one knows no actor
    and never speaks first. While the credit is fresh nothing more goes; once no ack has
    repeated it for credit_ttl_s, the sender falls back to its window, the new learner
    hears a chunk, and its ack (credit 4) reopens the stream."""
    learner, actor = pair
    recv = Receiver(learner, "z")
    sender = CreditSender(actor, RUN, "z", window=8, backlog=20, credit_ttl_s=0.6)
    b = ChunkBuilder("z", 1)
    try:
        assert wait_until(lambda: sender._pub.matching_status.matching)
        sender.submit(_small(b))
        sender.pump()
        assert wait_until(lambda: len(recv.seqs) == 1)
        recv.ack(0, credit=0)
        assert _pump_until(sender, lambda: sender.credit == 0 and sender.pending == 0)
        for _ in range(3):
            sender.submit(_small(b))
        sender.pump()  # fresh credit 0: all three wait
        assert sender.snapshot()["delivery/backlog"] == 3 and len(recv.seqs) == 1
        assert _pump_until(sender, lambda: len(recv.seqs) == 4, 5.0)  # lapsed: the window
        assert recv.seqs == [0, 1, 2, 3] and sender.credit is None
        recv.ack(3, credit=4)
        assert _pump_until(sender, lambda: sender.credit == 4 and sender.pending == 0)
        assert sender.stats.resent == 0 and sender.stats.dropped == 0
    finally:
        sender.close()
        recv.close()


def test_a_learner_behind_its_ratio_acks_on_receipt_and_reopens_credit(tmp_path):
    """The learner far behind (ratio 64, no lag allowed): chunks are acked as received
    (seq 5 long before all are inserted), the credit shrinks while they wait in staging,
    and an ack with the full credit follows once training has let them all in — with no
    new chunk to trigger it."""
    import dataclasses

    from test_learner import DQN, chunk, client, learner_metrics, running_learner

    dqn = dataclasses.replace(DQN, replay_ratio=64.0, min_fill=20)
    port = zs.free_port()
    with (
        running_learner(tmp_path, port, max_update_lag=0, credit_per_actor=4) as learner,
        client(port) as s,
    ):
        learner.dqn_cfg = dqn  # the loop reads the ratio from here
        acks: list[wire.Ack] = []
        sub = s.declare_subscriber(
            keys.ack("t", "k"),
            lambda smp: acks.append(wire.decode(smp.payload.to_bytes(), wire.Ack)),
        )
        pub = s.declare_publisher(keys.exp("t", "k"))
        wait_until(lambda: learner_metrics(s).get("charts/updates") == 0)
        for seq in range(6):
            pub.put(wire.encode(chunk("k", seq)))
        assert wait_until(lambda: acks and acks[-1].seq == 5, 10)
        assert min(a.credit for a in acks) < 4  # chunks were staged, not yet inserted
        want = sum(len(chunk("k", q)) - chunk("k", q).first.sum() for q in range(6))
        assert wait_until(lambda: learner_metrics(s).get("replay/inserts") == want, 60)
        assert wait_until(lambda: acks[-1].credit == 4 and acks[-1].seq == 5, 10)
        m = learner_metrics(s)
        assert (
            m["delivery/duplicates"] == 0
            and m["replay/lost_chunks"] == 0
            and m["delivery/staged"] == 0
        )
        assert m["replay/samples_per_insert"] <= 64 * 1.01
        sub.undeclare()
        pub.undeclare()
