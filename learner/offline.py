"""Offline TD training on demonstration files alone: no actors, no Zenoh. It is the
pre-training phase of `oda learner --demos F… --pretrain-updates N --max-updates N`
(every batch from the demonstration partition, the run's own TD target plus J_E on the
labelled samples, docs/LEARNER.md) as a function, for pipelines such as `oda imitate
--td` (docs/RESULTS.md "The cloning cross-entropy beside the TD loss")."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path

from common.weights import net_to_bytes
from learner.checkpoint import weights_metadata
from learner.demo_replay import load_demo_files, new_replay, read_demo_files
from learner.dqn import DQNAgent, DQNConfig, UpdateStats
from learner.envspec import ODA_ENV, net_config_for_env


@dataclass
class OfflineResult:
    agent: DQNAgent
    records: int  # demonstration records loaded
    cpu_s: float  # process CPU the updates took

    def weights(self) -> bytes:
        """The online net as safetensors with its config: `oda eval` and actors load it."""
        return net_to_bytes(
            self.agent.online, weights_metadata(self.agent, {"updates": self.agent.updates})
        )


def train_offline(
    files: list[Path],
    dqn: DQNConfig,
    updates: int,
    env_id: str = ODA_ENV,
    on_update: Callable[[int, UpdateStats], None] | None = None,
) -> OfflineResult:
    """`updates` TD updates of `dqn`'s algorithm on batches drawn from `files` alone (the
    demonstration partition grows to hold them all if `dqn.demo_capacity` is smaller;
    the online ring, `dqn.capacity`, stays empty). A file that cannot be used raises
    DemoFileError."""
    agent = DQNAgent(dqn, net_config_for_env(env_id, dqn.variant.dueling))
    demos = read_demo_files(files, agent.net_config)
    sized = replace(dqn, demo_capacity=max(dqn.demo_capacity, sum(len(d) for d in demos)))
    replay = new_replay(sized, agent.net_config)
    records = load_demo_files(replay, demos)
    start = time.process_time()
    for i in range(updates):
        batch = replay.sample(dqn.batch_size, demos_only=True)
        st = agent.update(batch)
        if st.td_abs is not None:  # no-op unless prioritized
            replay.update_priorities(batch.indices, st.td_abs)
        if on_update is not None:
            on_update(i + 1, st)
    return OfflineResult(agent, records, time.process_time() - start)
