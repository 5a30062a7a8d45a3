"""DrQ random shift (learner/augment.py): a hand-computed shift, equality with pad
(edge replication) + crop, one shift per stack, and the agent applying it."""

import numpy as np
import torch
import torch.nn.functional as F

from common.net_config import generic_net_config
from learner.augment import random_shift
from learner.dqn import DQNAgent, DQNConfig
from learner.replay import Batch

torch.set_num_threads(1)


def test_hand_computed_shift_replicates_edges():
    img = torch.arange(1, 10, dtype=torch.uint8).view(1, 1, 3, 3)  # [[1,2,3],[4,5,6],[7,8,9]]
    out = random_shift(img, pad=1, shift=torch.tensor([[1, -1]]))  # down 1 row, left 1 column
    # out[y, x] = img[min(y+1, 2), max(x-1, 0)]
    assert out[0, 0].tolist() == [[4, 4, 5], [7, 7, 8], [7, 7, 8]]
    assert out.dtype == torch.uint8


def test_equals_replicate_pad_then_random_crop_same_shift_per_stack():
    pad = 4
    x = torch.randint(0, 256, (6, 4, 12, 16), dtype=torch.uint8)
    out = random_shift(x, pad, generator=torch.Generator().manual_seed(3))
    shift = torch.randint(0, 2 * pad + 1, (6, 2), generator=torch.Generator().manual_seed(3))
    padded = F.pad(x.float(), (pad, pad, pad, pad), mode="replicate")  # [6, 4, 20, 24]
    for b, (oy, ox) in enumerate(shift.tolist()):
        crop = padded[b, :, oy : oy + 12, ox : ox + 16]  # every frame of the stack alike
        assert torch.equal(out[b].float(), crop)
    assert len({tuple(s) for s in shift.tolist()}) > 1  # stacks shifted differently


def test_pad_zero_is_identity_and_colour_frames_work():
    x = torch.randint(0, 256, (2, 3, 8, 8, 3), dtype=torch.uint8)
    assert random_shift(x, 0) is x
    out = random_shift(x, 2, shift=torch.tensor([[0, 0], [2, 2]]))
    assert torch.equal(out[0], x[0]) and torch.equal(out[1, :, :6, :6], x[1, :, 2:, 2:])


def test_agent_shifts_s_and_s_next_independently(monkeypatch):
    calls = []

    def spy(frames, pad):
        calls.append(pad)
        return random_shift(frames, pad)

    monkeypatch.setattr("learner.dqn.random_shift", spy)
    net = generic_net_config((36, 36), "uint8", n_actions=2, stack=2, hidden=16)
    agent = DQNAgent(DQNConfig(augment=True, augment_pad=2), net)
    obs = np.random.default_rng(0).integers(0, 256, (8, 2, 36, 36), dtype=np.uint8)
    z = np.zeros(8, bool)
    batch = Batch(obs, np.zeros((8, 0), np.float32), np.zeros(8, np.int64),
                  np.ones(8, np.float32), obs.copy(), np.zeros((8, 0), np.float32), z, z)  # fmt: skip
    agent.update(batch)
    assert calls == [2, 2]  # one draw for s, another for s'
