"""The learner process's settings (the DQN hyper-parameters are `DQNConfig`)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from learner.dqn import DQNConfig
from learner.envspec import ODA_ENV


@dataclass(frozen=True)
class LearnerConfig:
    """The learner process's settings (hyper-parameters are in `dqn`)."""

    run: str = "default"
    """Run name: keys under oda/<run>/, files under <runs_dir>/<run>/."""
    env_id: str = ODA_ENV
    """oda/UavNav-v0 or any Gymnasium id with Discrete actions and a Box observation."""
    runs_dir: Path = Path("runs")
    """Where run folders (checkpoints, episode log, resolved config) live."""
    dqn: DQNConfig = field(default_factory=DQNConfig)
    """The DQN-family hyper-parameters."""
    device: str = "cpu"
    """torch device of the learner's networks: cpu, cuda, cuda:1, or auto."""
    frame_stack: int | None = None
    """Frames per stacked observation (None: 4 for the UAV env, 1 otherwise)."""
    resume: bool = False
    """Continue from runs/<run>/checkpoints/latest (weights, optimiser, counters, buffer)."""
    checkpoint_every_s: float = 300.0
    """Seconds between background checkpoints (0: only at exit)."""
    checkpoint_on_exit: bool = True
    """Write a last checkpoint when the learner stops."""
    keep_checkpoints: int = 2
    """Complete checkpoints kept; older ones are deleted."""
    metrics_every_s: float = 0.5
    """How often the metrics snapshot is refreshed."""
    train_slice_s: float = 0.01
    """Longest stretch of updates before the inbox is drained (and acks sent) again."""
    max_update_lag: int | None = 32
    """Updates the learner may fall behind the replay ratio before it stops taking
    experience until it catches up: backpressure through the actors' credit windows keeps
    samples per insert at the ratio however many actors there are. None: never stop (the
    achieved ratio then falls when actors outrun the learner)."""
    inbox_items: int = 4096
    """Messages the inbox holds before it drops (actors resend unacked chunks)."""
    inbox_bytes: int = 512 * 2**20
    """Bytes the inbox holds before it drops."""
    ident: str = "main"
    """This learner's id in metrics/alive keys."""
    prefault_replay: bool = True
    """Touch the replay memory at start (see ReplayBuffer.prefault) so a first burst of
    experience is not slowed by page faults."""
    max_updates: int | None = None
    """Stop after this many updates (tests, benches); None: run until stopped."""
