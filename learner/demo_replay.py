"""The replay buffer a run's config asks for, and demonstration files into its
demonstration partition (`--demos`): shared by the learner process and the offline
trainer (learner/offline.py), so both train on the same buffer."""

from __future__ import annotations

from pathlib import Path

from common.demos import DemoFileError, Demos, read_demos
from common.net_config import NetConfig
from learner.dqn import DQNConfig
from learner.replay import ReplayBuffer


def new_replay(dqn: DQNConfig, net: NetConfig) -> ReplayBuffer:
    return ReplayBuffer(
        capacity=dqn.capacity,
        frame_shape=net.frame_shape,
        frame_dtype=net.frame_dtype,
        vec_dim=net.vec_dim,
        stack=net.stack,
        seed=dqn.seed,
        **dqn.replay_options(),  # n-step, prioritized, demonstrations
    )


def read_demo_files(files: list[Path], net: NetConfig) -> list[Demos]:
    """Every file read and checked against the run's net before any is stored."""
    demos = [read_demos(path) for path in files]
    for d in demos:
        d.check_for(net.frame_shape, net.frame_dtype, net.vec_dim, net.n_actions)
    return demos


def load_demo_files(replay: ReplayBuffer, demos: list[Demos]) -> int:
    """Every file's records into the demonstration partition, a stream per file (as if a
    teacher actor sent it); their count."""
    ring = replay.demos
    if ring is None:
        raise DemoFileError("needs a demonstration partition (--demo-capacity)")
    total = sum(len(d) for d in demos)
    if total > ring.capacity:  # the ring would overwrite the files' first flights
        raise DemoFileError(
            f"{total:,} records do not fit --demo-capacity {ring.capacity:,}; "
            f"give --demo-capacity {total} or more"
        )
    for i, d in enumerate(demos):
        for chunk in d.chunks(actor=f"demos:{i}:{d.name}"):
            replay.add_chunk(chunk)
    return total
