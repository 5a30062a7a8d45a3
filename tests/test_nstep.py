"""n-step returns at sample time (learner/replay.py): hand-computed sums and discounts
across termination (no bootstrap), truncation (bootstrap where truncated), a lost chunk
(the walk is shortened), chunk boundaries, the ring overwrite and a checkpoint round trip;
the TD target applies the batch's γ^m."""

import numpy as np
import torch

from learner.dqn import td_target
from learner.replay import ReplayBuffer, nstep_return
from tests.replay_support import chunk


def records(uids, rewards, first, term=(), trunc=()):
    """Arrays of records whose 1-d frame is its uid."""
    n = len(uids)
    return dict(
        frames=np.asarray(uids, np.float32).reshape(n, 1),
        vecs=np.zeros((n, 0), np.float32),
        first=np.isin(np.arange(n), first),
        actions=np.zeros(n, np.int64),
        rewards=np.asarray(rewards, np.float32),
        terminated=np.isin(np.arange(n), term),
        truncated=np.isin(np.arange(n), trunc),
    )


def buffer(n_step=3, gamma=0.5, capacity=100, stack=1):
    return ReplayBuffer(
        capacity=capacity,
        frame_shape=(1,),
        frame_dtype="float32",
        vec_dim=0,
        stack=stack,
        n_step=n_step,
        gamma=gamma,
    )


def by_start(batch):
    """{uid of s: (G, γ^m, terminated, truncated, uid of s_{t+m})}"""
    return {
        int(batch.obs[i, -1, 0]): (
            float(batch.rewards[i]),
            float(batch.discount[i]),
            bool(batch.terminated[i]),
            bool(batch.truncated[i]),
            int(batch.next_obs[i, -1, 0]),
        )
        for i in range(len(batch.actions))
    }


def test_nstep_return_hand_computed():
    g, d = nstep_return(np.array([[1.0, 2.0, 4.0], [1.0, 2.0, 0.0]]), np.array([3, 2]), 0.5)
    assert g.tolist() == [3.0, 2.0]  # 1 + 0.5·2 + 0.25·4; a terminal at step 2: 1 + 1
    assert d.tolist() == [0.125, 0.25]
    y = td_target(torch.from_numpy(g), torch.tensor([False, True]), torch.tensor([[8.0], [8.0]]),
                  torch.from_numpy(d))  # fmt: skip
    assert y.tolist() == [3.0 + 0.125 * 8.0, 2.0]  # bootstrap γ^3 Q; the terminal: none


# episode 1: f0 (first), then rewards 1, 2, 4, 8 into f1..f4, f4 terminal;
# episode 2: f5 (first), rewards 1, 2 into f6, f7, f7 truncated (time limit).
EPISODES = records(range(8), [0, 1, 2, 4, 8, 0, 1, 2], first=[0, 5], term=[4], trunc=[7])
EXPECT = {  # s: (G, γ^m, terminated, truncated, s_{t+m}) at n = 3, γ = 0.5
    0: (1 + 1 + 1, 0.125, False, False, 3),
    1: (2 + 2 + 2, 0.125, True, False, 4),  # the sum ends at the terminal, no bootstrap
    2: (4 + 4, 0.25, True, False, 4),
    3: (8, 0.5, True, False, 4),
    5: (1 + 1, 0.25, False, True, 7),  # truncated: bootstraps from f7 with γ^2
    6: (2, 0.5, False, True, 7),
}


def test_termination_truncation_and_chunk_boundaries():
    buf = buffer()
    for seq, part in enumerate((slice(0, 2), slice(2, 6), slice(6, 8))):  # chunks split episodes
        buf.add_chunk(chunk("a", seq, **{k: v[part] for k, v in EPISODES.items()}))
    got = by_start(buf.sample(200))
    assert got == EXPECT


def test_one_step_is_todays_transition():
    buf = buffer(n_step=1)
    buf.add_chunk(chunk("a", 0, **EPISODES))
    got = by_start(buf.sample(200))
    assert got[0] == (1.0, 0.5, False, False, 1) and got[3] == (8.0, 0.5, True, False, 4)


def test_lost_chunk_shortens_the_return():
    buf = buffer()
    recs = records(range(10), [0, 1, 2, 4, 8, 16, 0, 1, 2, 4], first=[0, 6])
    buf.add_chunk(chunk("a", 0, **{k: v[:3] for k, v in recs.items()}))  # f0, f1, f2
    # chunk 1 (f3..f5) lost; chunk 2 restarts at the next `first` (f6)
    res = buf.add_chunk(chunk("a", 2, **{k: v[6:] for k, v in recs.items()}))
    assert (res.lost_chunks, res.skipped) == (1, 0)
    got = by_start(buf.sample(200))
    assert got[0] == (1 + 1, 0.25, False, False, 2)  # 2 of 3 steps, then the gap: γ^2 Q(f2)
    assert got[1] == (2, 0.5, False, False, 2)
    assert got[6] == (1 + 1 + 1, 0.125, False, False, 9)
    assert got[8] == (4, 0.5, False, False, 9)  # the newest: its successor not yet received


def test_ring_overwrite_and_interleaved_actors_match_a_brute_force_walk():
    rng = np.random.default_rng(0)
    buf = buffer(n_step=4, gamma=0.9, capacity=61, stack=2)
    streams = {}
    for a in range(3):  # episodes of 1–6 steps, ending terminated or truncated
        uids, rewards, first, term, trunc, left = [], [], [], [], [], 0
        for t in range(150):
            uids.append(a * 1000 + t)
            if left == 0:
                first.append(t)
                rewards.append(0.0)
                left = int(rng.integers(1, 7))
            else:
                rewards.append(float(rng.integers(-5, 6)))
                left -= 1
                if left == 0:
                    (term if rng.random() < 0.5 else trunc).append(t)
        streams[a] = records(uids, rewards, first, term, trunc)
    pos, seq = [0, 0, 0], [0, 0, 0]
    while any(p < 150 for p in pos):
        a = int(rng.choice([i for i in range(3) if pos[i] < 150]))
        j = pos[a] + int(rng.integers(1, 6))
        buf.add_chunk(chunk(f"a{a}", seq[a], **{k: v[pos[a] : j] for k, v in streams[a].items()}))
        pos[a], seq[a] = j, seq[a] + 1
    b = buf.sample(256)
    for i in range(256):
        s = int(b.obs[i, -1, 0])
        rec = streams[s // 1000]
        t, g, m = s % 1000 + 1, 0.0, 0
        while True:  # r_{t}, … until a terminal/truncated record, n steps or the data's end
            g += 0.9**m * float(rec["rewards"][t])
            m += 1
            if rec["terminated"][t] or rec["truncated"][t] or m == 4 or t + 1 == 150:
                break
            t += 1
        assert b.rewards[i] == np.float32(g) and b.discount[i] == np.float32(0.9**m)
        assert b.next_obs[i, -1, 0] == rec["frames"][t, 0]
        assert b.terminated[i] == rec["terminated"][t] and b.truncated[i] == rec["truncated"][t]
        assert b.next_obs[i, 0, 0] in (rec["frames"][t - 1, 0], rec["frames"][t, 0])


def test_next_links_survive_a_checkpoint_round_trip():
    buf = buffer()
    buf.add_chunk(chunk("a", 0, **EPISODES))
    meta, arrays = buf.state_meta(), {k: v.copy() for k, v in buf.state_arrays().items()}
    restored = ReplayBuffer.from_state(meta, arrays)
    assert restored.n_step == 3 and np.array_equal(restored.next, buf.next)
    assert by_start(restored.sample(200)) == EXPECT
    # a snapshot taken before the last records: their ids are past `total`, walks stop short
    cut = {**meta, "total": 3}
    got = by_start(ReplayBuffer.from_state(cut, arrays).sample(50))
    assert got == {0: (1 + 1, 0.25, False, False, 2), 1: (2, 0.5, False, False, 2)}
