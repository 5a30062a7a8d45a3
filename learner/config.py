"""The learner process's settings (the DQN hyper-parameters are `DQNConfig`)."""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

from learner.dqn import DQNConfig
from learner.envspec import ODA_ENV

ADAPTIVE, FIXED = "adaptive", "fixed"  # LearnerConfig.delivery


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
    signing_key: Path | None = None
    """The Ed25519 private key that signs every weights message (common/signing.py);
    None: the run's own, runs/<run>/weights-key.pem, made if absent."""
    checkpoint_on_exit: bool = True
    """Write a last checkpoint when the learner stops."""
    keep_checkpoints: int = 2
    """Complete checkpoints kept; older ones are deleted."""
    metrics_every_s: float = 0.5
    """How often the metrics snapshot is refreshed."""
    train_slice_s: float = 0.1
    """Time bound of a stretch of updates before the inbox is drained (and acks sent)
    again: the first update of a slice always runs, a further one only if its expected
    cost (a running mean) fits before the bound; otherwise it is deferred to the next."""
    ingest_slice_s: float = 0.02
    """Time bound of one drain of the inbox (decode, validate, stage, ack) before training
    gets its turn: neither starves the other (issue 18, part 5)."""
    max_update_lag: int | None = 32
    """Updates the learner may fall behind the replay ratio before it stops inserting
    experience until it catches up: received chunks wait in the staging queue (acked) and
    the actors' credit shrinks, so samples per insert stay at the ratio however many actors
    there are. None: never stop (the achieved ratio then falls when actors outrun the
    learner)."""
    delivery: str = field(default_factory=lambda: os.environ.get("ODA_DELIVERY", ADAPTIVE))
    """adaptive (issue 18: ack on receipt, staging, credit) or fixed (the delivery before
    it: the inbox is not drained while behind, acks after insertion, no credit), kept for
    side-by-side benchmarks (bench/bench_up.py sets ODA_DELIVERY in the environment)."""
    staging_chunks: int = 256
    """Received, acked chunks waiting for the replay ratio to let them in (≈ 40 MB of
    UavNav chunks); the bound on the sum of all actors' credit."""
    credit_per_actor: int = 16
    """Most chunks one actor may have staged or in flight (≥ its window of 8)."""
    ack_refresh_s: float = 1.0
    """Every this often each recent actor's ack is put again with its current credit, so a
    credit that reopened is heard even if an ack was lost."""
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
    """Stop after this many updates (tests, benches; pre-training's included); None: run
    until stopped."""
    demo_files: tuple[Path, ...] = ()
    """Demonstration files (common/demos.py) loaded into the demonstration partition when
    the run starts fresh (a resumed run has them in its checkpoint)."""
    best_by: str | None = None
    """What picks best.safetensors' window: success (rate) or return (mean); None: success
    on oda/ envs (the only ones with a success flag), return on any other env."""
    tensorboard: bool = True
    """Write TensorBoard event files to runs/<run>/tensorboard/ (learner/tensorboard.py)."""
