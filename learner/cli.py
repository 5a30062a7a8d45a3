"""`oda learner`: the replay-buffer learner's command (parses options, calls learner.main).

Only typer is imported at module level so `oda --help` stays fast; torch and Zenoh are
imported inside the command. The command checks its options, builds one `LearnerConfig`
(its hyper-parameters a `DQNConfig`) and the Zenoh options, and calls
`learner.main.run_learner`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from common.options import (
    ConnectOpt,
    ConnectTimeoutOpt,
    ListenOpt,
    ModeOpt,
    RunOpt,
    ThreadsOpt,
    ZenohConfigOpt,
)
from common.task import ENV_ID, REPLAY_CAPACITY

learner_app = typer.Typer()

ALGOS = ("dqn", "double", "dueling", "double-dueling")
LOSSES = ("huber", "mse")
NET_INPUTS = ("thesis", "small")  # common/qnet.py NET_INPUTS (not imported: no torch here)
FRAME_SCALES = ("linear", "log")  # common/net_config.py FRAME_SCALES
PRETRAIN_LOSSES = ("dqfd", "bc")  # learner/dqn.py PRETRAIN_LOSSES
DEMO_LOSSES = ("margin", "ce")  # learner/dqn.py DEMO_LOSSES

# The run and the process
AlgoOpt = Annotated[
    str, typer.Option("--algo", help="dqn | double | dueling | double-dueling (thesis algs. 4–6).")
]
EnvOpt = Annotated[
    str,
    typer.Option("--env", help="oda/UavNav-v0 or any Gymnasium id (Discrete actions, Box obs)."),
]
ResumeOpt = Annotated[
    str | None,
    typer.Option(
        "--resume", help="Continue run RUN from its latest checkpoint, replay buffer included."
    ),
]
RunsDirOpt = Annotated[
    Path,
    typer.Option("--runs-dir", help="Folder of run folders (checkpoints, episode log, config)."),
]
CheckpointEveryOpt = Annotated[
    float,
    typer.Option(
        "--checkpoint-every", min=0.0, help="Seconds between checkpoints (0: only at exit)."
    ),
]
MaxUpdatesOpt = Annotated[
    int | None, typer.Option("--max-updates", min=1, help="Stop after N updates.")
]
TensorBoardOpt = Annotated[
    bool,
    typer.Option(
        "--tensorboard/--no-tensorboard",
        help="Write TensorBoard event files to <runs-dir>/<run>/tensorboard/ (CleanRL's "
        "metric names; view with `tensorboard --logdir runs`).",
    ),
]
DeviceOpt = Annotated[
    str, typer.Option("--device", help="torch device for training: cpu, cuda, cuda:N or auto.")
]
SigningKeyOpt = Annotated[
    Path | None,
    typer.Option(
        "--signing-key",
        help="Ed25519 private key (PEM) that signs every weights broadcast; default: the "
        "run's own runs/<run>/weights-key.pem, made if absent (actors verify with its "
        ".pub: oda actor --weights-key).",
        dir_okay=False,
    ),
]
IdentOpt = Annotated[str, typer.Option("--id", help="This learner's id in metrics/alive keys.")]
FrameStackOpt = Annotated[
    int | None,
    typer.Option(
        "--frame-stack", min=1, help="Stacked frames (default: 4 for UavNav, 1 otherwise)."
    ),
]

# DQN hyper-parameters (thesis table 4.3 where it has them)
GammaOpt = Annotated[
    float, typer.Option("--gamma", min=0.0, max=1.0, help="Discount factor γ (table 4.3).")
]
LrOpt = Annotated[float, typer.Option("--lr", min=0.0, help="Adam learning rate (table 4.3).")]
BatchSizeOpt = Annotated[
    int, typer.Option("--batch-size", min=1, help="Transitions per update (table 4.3).")
]
CapacityOpt = Annotated[
    int, typer.Option("--capacity", min=16, help="Replay capacity in transitions (table 4.3).")
]
TargetSyncOpt = Annotated[
    int,
    typer.Option("--target-sync", min=1, help="Updates between target-network copies θ⁻ ← θ."),
]
MinFillOpt = Annotated[
    int, typer.Option("--min-fill", min=1, help="Transitions in replay before learning starts.")
]
ReplayRatioOpt = Annotated[
    float,
    typer.Option(
        "--replay-ratio", min=0.01, help="Sampled transitions per inserted one (thesis: 64)."
    ),
]
LossOpt = Annotated[
    str, typer.Option("--loss", help="huber (default) or mse (the thesis's squared error).")
]
GradClipOpt = Annotated[
    float, typer.Option("--grad-clip", min=0.0, help="Max gradient norm (0: off).")
]
WeightsEveryOpt = Annotated[
    int, typer.Option("--weights-every", min=1, help="Updates between weight broadcasts.")
]
NStepOpt = Annotated[
    int, typer.Option("--n-step", min=1, help="n of n-step returns (1: the thesis's target).")
]
SeedOpt = Annotated[int, typer.Option("--seed", help="Seed of init, sampling and torch RNG.")]
NetInputOpt = Annotated[
    str, typer.Option("--net-input", help="thesis (120×160, default) or small (60×80).")
]
CompileOpt = Annotated[
    bool,
    typer.Option(
        "--compile/--no-compile",
        help="torch.compile the update's forward passes (inductor; the first update compiles "
        "for 2–50 s). On this project's 2-vCPU machine it paid nothing (docs/LEARNER.md).",
    ),
]
FrameScaleOpt = Annotated[
    str,
    typer.Option(
        "--frame-scale",
        help="How the net scales uint8 frames: linear (q/255, the thesis) or log (ln(1+q)/ln 256: "
        "the inverse-depth codes of everything beyond 5 m, q ≤ 8, spread out; "
        "common/net_config.py). Travels with the weights: the actors need nothing.",
    ),
]
MemoryOpt = Annotated[
    int,
    typer.Option(
        "--memory",
        min=0,
        help="Map memory for traps: this many bearing sectors of remembered surfaces "
        "appended to the goal (actors/map_memory.py; 16 is the tested width). The actors "
        "need the same --memory. 0: none (the thesis).",
    ),
]

# Beyond the thesis: prioritized replay, DrQ shifts, DQfD demonstrations
PerOpt = Annotated[
    bool, typer.Option("--per/--no-per", help="Proportional prioritized replay (Schaul et al.).")
]
PerAlphaOpt = Annotated[
    float, typer.Option("--per-alpha", min=0.0, max=1.0, help="Priority exponent α.")
]
PerBeta0Opt = Annotated[
    float, typer.Option("--per-beta0", min=0.0, max=1.0, help="Importance exponent β at start.")
]
PerBetaUpdatesOpt = Annotated[
    int, typer.Option("--per-beta-updates", min=1, help="Updates over which β → 1.")
]
AugmentOpt = Annotated[
    bool, typer.Option("--augment/--no-augment", help="DrQ random shift of s and s′.")
]
AugmentPadOpt = Annotated[
    int, typer.Option("--augment-pad", min=0, help="Pixels of the random shift's pad.")
]
DemoCapacityOpt = Annotated[
    int,
    typer.Option("--demo-capacity", min=0, help="Slots kept for demonstrations (0: no partition)."),
]
DemoFractionOpt = Annotated[
    float,
    typer.Option("--demo-fraction", min=0.0, max=0.99, help="Share of a batch from demos."),
]
DemoMarginOpt = Annotated[
    float, typer.Option("--demo-margin", min=0.0, help="DQfD margin l(a_E, a), a ≠ a_E.")
]
DemoWeightOpt = Annotated[
    float, typer.Option("--demo-weight", min=0.0, help="λ_E of the demonstration loss J_E.")
]
DemoLossOpt = Annotated[
    str,
    typer.Option(
        "--demo-loss",
        help="J_E beside the TD loss on labelled samples: margin (DQfD's large-margin "
        "loss, --demo-margin) or ce (the cloning cross-entropy of softmax Q).",
    ),
]
DemosOpt = Annotated[
    list[Path] | None,
    typer.Option(
        "--demos",
        help="A demonstration file (oda demos record) loaded into the demonstration "
        "partition at the start of a fresh run; repeatable. Needs --demo-capacity.",
    ),
]
PretrainUpdatesOpt = Annotated[
    int,
    typer.Option(
        "--pretrain-updates",
        min=0,
        help="Pre-training: updates on demonstration batches alone before online learning "
        "(not counted against the replay ratio; the loss: --pretrain-loss). Needs --demos.",
    ),
]
PretrainLossOpt = Annotated[
    str,
    typer.Option(
        "--pretrain-loss",
        help="dqfd: the TD and margin losses (DQfD's pre-training); bc: behaviour cloning, "
        "cross-entropy of softmax Q against the demonstrator's action.",
    ),
]


@learner_app.callback(invoke_without_command=True)
def learner(
    run: RunOpt = "default",
    algo: AlgoOpt = "dqn",
    env: EnvOpt = ENV_ID,
    resume: ResumeOpt = None,
    runs_dir: RunsDirOpt = Path("runs"),
    gamma: GammaOpt = 0.99,
    lr: LrOpt = 1e-4,
    batch_size: BatchSizeOpt = 64,
    capacity: CapacityOpt = REPLAY_CAPACITY,
    target_sync: TargetSyncOpt = 1_000,
    min_fill: MinFillOpt = 2_000,
    replay_ratio: ReplayRatioOpt = 8.0,
    loss: LossOpt = "huber",
    grad_clip: GradClipOpt = 10.0,
    weights_every: WeightsEveryOpt = 50,
    frame_stack: FrameStackOpt = None,
    n_step: NStepOpt = 1,
    prioritized: PerOpt = False,
    per_alpha: PerAlphaOpt = 0.6,
    per_beta0: PerBeta0Opt = 0.4,
    per_beta_updates: PerBetaUpdatesOpt = 100_000,
    augment: AugmentOpt = False,
    augment_pad: AugmentPadOpt = 4,
    demo_capacity: DemoCapacityOpt = 0,
    demo_fraction: DemoFractionOpt = 0.25,
    demo_margin: DemoMarginOpt = 0.8,
    demo_weight: DemoWeightOpt = 1.0,
    demo_loss: DemoLossOpt = "margin",
    demos: DemosOpt = None,
    pretrain_updates: PretrainUpdatesOpt = 0,
    pretrain_loss: PretrainLossOpt = "dqfd",
    net_input: NetInputOpt = "thesis",
    frame_scale: FrameScaleOpt = "linear",
    compile_updates: CompileOpt = False,
    memory: MemoryOpt = 0,
    checkpoint_every: CheckpointEveryOpt = 300.0,
    signing_key: SigningKeyOpt = None,
    max_updates: MaxUpdatesOpt = None,
    tensorboard: TensorBoardOpt = True,
    device: DeviceOpt = "cpu",
    seed: SeedOpt = 0,
    ident: IdentOpt = "main",
    torch_threads: ThreadsOpt = 1,
    zenoh_config: ZenohConfigOpt = None,
    connect: ConnectOpt = None,
    listen: ListenOpt = None,
    mode: ModeOpt = None,
    connect_timeout: ConnectTimeoutOpt = 0.0,
) -> None:
    """Run the learner: ingest experience, train the DQN family, broadcast weights."""
    _choice(algo, ALGOS, "--algo")
    _choice(loss, LOSSES, "--loss")
    _choice(net_input, NET_INPUTS, "--net-input")
    _choice(frame_scale, FRAME_SCALES, "--frame-scale")
    _choice(pretrain_loss, PRETRAIN_LOSSES, "--pretrain-loss")
    _choice(demo_loss, DEMO_LOSSES, "--demo-loss")
    if memory and not env.startswith("oda/"):
        raise typer.BadParameter(f"the map memory needs oda/UavNav-v0, not {env!r}", param_hint="--memory")  # fmt: skip
    run = _resumed_run(run, resume)
    _check_demos(demos or [], demo_capacity, pretrain_updates, resume is not None)
    zopts = _zenoh_options(zenoh_config, connect, listen, mode, connect_timeout)
    _check_device(device)
    from learner.config import LearnerConfig
    from learner.dqn import DQNConfig
    from learner.main import run_learner

    dqn = DQNConfig(
        algo=algo, gamma=gamma, lr=lr, batch_size=batch_size, capacity=capacity,
        target_sync_every=target_sync, min_fill=min_fill, replay_ratio=replay_ratio,
        loss=loss, grad_clip_norm=grad_clip, weights_every=weights_every, seed=seed,
        n_step=n_step, prioritized=prioritized, per_alpha=per_alpha, per_beta0=per_beta0,
        per_beta_updates=per_beta_updates, augment=augment, augment_pad=augment_pad,
        demo_capacity=demo_capacity, demo_fraction=demo_fraction, demo_margin=demo_margin,
        demo_weight=demo_weight, demo_loss=demo_loss, net_input=net_input, memory=memory, frame_scale=frame_scale,
        pretrain_updates=pretrain_updates, pretrain_loss=pretrain_loss, compile=compile_updates,
    )  # fmt: skip
    cfg = LearnerConfig(
        run=run, env_id=env, runs_dir=runs_dir, dqn=dqn, frame_stack=frame_stack, device=device,
        resume=resume is not None, checkpoint_every_s=checkpoint_every, ident=ident,
        max_updates=max_updates, tensorboard=tensorboard, signing_key=signing_key,
        demo_files=tuple(demos or ()),
    )  # fmt: skip
    raise typer.Exit(run_learner(cfg, zopts, torch_threads))


def _choice(value: str, choices: tuple[str, ...], option: str) -> str:
    if value not in choices:
        raise typer.BadParameter(f"{value!r} is not one of {', '.join(choices)}", param_hint=option)
    return value


def _check_demos(demos: list[Path], capacity: int, pretrain: int, resuming: bool) -> None:
    """--demos and --pretrain-updates: files that exist, a partition to hold them, and
    demonstrations to pre-train on (a resumed run has its own in its checkpoint)."""
    for path in demos:
        if not path.is_file():
            raise typer.BadParameter(f"{str(path)!r} does not exist", param_hint="--demos")
    if demos and capacity == 0:
        raise typer.BadParameter(
            "--demos needs a demonstration partition: give --demo-capacity ≥ the files' records",
            param_hint="--demo-capacity",
        )
    if pretrain and not demos and not resuming:
        raise typer.BadParameter(
            "--pretrain-updates pre-trains on recorded demonstrations: give --demos FILE",
            param_hint="--pretrain-updates",
        )


def _resumed_run(run: str, resume: str | None) -> str:
    """The run to train: --resume's, which --run (if given) must agree with."""
    if resume is None:
        return run
    if run not in ("default", resume):
        raise typer.BadParameter(
            f"--run {run!r} and --resume {resume!r} name different runs", param_hint="--resume"
        )
    return resume


def _check_device(device: str) -> None:
    if device != "auto" and not device.startswith(("cpu", "cuda")):
        raise typer.BadParameter(
            f"{device!r} is not cpu, cuda, cuda:N or auto", param_hint="--device"
        )


def _zenoh_options(zenoh_config: Path | None, connect, listen, mode, timeout: float):
    from common.zenoh_setup import DEFAULT_ENDPOINT, ZenohOptions, ZenohSetupError

    try:
        return ZenohOptions.from_cli(
            zenoh_config, connect, listen, mode, timeout, default_listen=(DEFAULT_ENDPOINT,)
        )
    except ZenohSetupError as exc:
        raise typer.BadParameter(str(exc)) from None
