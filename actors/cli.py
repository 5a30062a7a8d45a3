"""`oda actor`: launch simulation actors that publish experience.

`oda actor --count N` starts N actor processes (each with `--torch-threads 1` by default)
and watches them: one that crashes is restarted with backoff, and more than
`--max-restarts` crashes within `--restart-window` stop them all (actors/spawn.py); `--count 1` runs the
actor in this process. Actors on another machine
join a running learner with `--connect tcp/HOST:PORT`.

The command checks its options, builds one `ActorConfig` and the process around it, and
calls `actors.spawn.run_actors`; a child's command line is derived from that config
(actors/argv.py), so the flags below are the only place they are spelled.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from common.image_codec import DEFAULT_JPEG_QUALITY
from common.options import (
    ConnectOpt,
    ConnectTimeoutOpt,
    EpsDecayStepsOpt,
    EpsEndOpt,
    EpsStartOpt,
    ListenOpt,
    MaxRestartsOpt,
    ModeOpt,
    RestartWindowOpt,
    RunOpt,
    ThreadsOpt,
    ZenohConfigOpt,
)
from common.restarts import MAX_CRASHES, WINDOW_S
from common.task import ENV_ID

actor_app = typer.Typer()

EPSILON_MODES = ("linear", "apex")
TEACHERS = ("none", "guide", "planner")  # actors.teacher.TEACHERS
TEACHER_BASES = ("qnet", "apf")

CountOpt = Annotated[int, typer.Option("--count", min=1, help="Actor processes to start.")]
EnvOpt = Annotated[
    str, typer.Option("--env", help="Gymnasium env id (oda/UavNav-v0 or e.g. CartPole-v1).")
]
SceneOpt = Annotated[str, typer.Option("--scene", help="UavNav scene to train in.")]
DepthOpt = Annotated[
    str, typer.Option("--depth", help="Depth source: gt (simulator) or svc (depth service).")
]
DepthOutageOpt = Annotated[
    float,
    typer.Option(
        "--depth-outage",
        min=0.0,
        help="svc: seconds without any depth-service answer before the actor gives up.",
    ),
]
DepthJpegQualityOpt = Annotated[
    int,
    typer.Option(
        "--depth-jpeg-quality",
        min=0,
        max=100,
        help="svc: send camera frames to the depth service as JPEG of this quality "
        "(1-100; 7.5 KB a frame at 90 instead of 57.6 KB raw), or 0 for raw RGB.",
    ),
]
EpsilonModeOpt = Annotated[
    str,
    typer.Option(
        "--epsilon-mode",
        help="linear: thesis eq. 4.12 on the learner's step; apex: fixed per-actor ε.",
    ),
]
ChunkStepsOpt = Annotated[
    int,
    typer.Option(
        "--chunk-steps",
        min=1,
        max=1024,
        help="Records per experience chunk (≤ 1024: a UavNav chunk stays ≤ 20 MB).",
    ),
]
ExpPngOpt = Annotated[
    bool,
    typer.Option(
        "--exp-png/--exp-raw",
        help="Experience depth frames as lossless PNG (19.2 KB a frame → ~3.6 KB on learned "
        "depth, ~0.5 KB on the simulator's; ~0.2 ms of CPU a frame at each end) or raw bytes "
        "(for a learner whose ingest is short of CPU).",
    ),
]
WindowOpt = Annotated[
    int, typer.Option("--window", min=1, help="Chunks in flight without an ack (credit).")
]
BacklogOpt = Annotated[
    int, typer.Option("--backlog", min=1, help="Chunks kept while the learner is away.")
]
EnvsOpt = Annotated[
    int,
    typer.Option(
        "--envs",
        min=1,
        max=64,
        help="Envs each actor process steps together: one batched depth request and one "
        "batched Q-network forward per step; each env is its own experience stream "
        "<name>.<i>. Students only.",
    ),
]
MemoryOpt = Annotated[
    int,
    typer.Option(
        "--memory",
        min=0,
        help="Map memory for traps: append this many bearing sectors of the surfaces the "
        "flight has seen (from its depth and goal vectors; actors/map_memory.py) to the "
        "goal. Must match the learner's --memory. 0: none (the thesis).",
    ),
]
DaggerEveryOpt = Annotated[
    int,
    typer.Option(
        "--dagger-every",
        min=0,
        help="DAgger: label every K-th step of each student episode with the action the "
        "privileged planner teacher would take there (it reads the true layout: training "
        "seeds only); the learner puts DQfD's margin loss on labelled states. The student "
        "still flies its own action. 0: off.",
    ),
]
RewardOpt = Annotated[
    str,
    typer.Option(
        "--reward",
        help="The training reward: thesis (table 4.2: 10·(d_{t-1} - d_t) - 0.2 on the "
        "straight-line goal distance d) or route (the same on the length of the shortest "
        "collision-free route on the true layout: privileged shaping, training seeds only; "
        "actors/route_reward.py). Collision, out of bounds and goal keep the thesis's.",
    ),
]
IndexOpt = Annotated[
    int, typer.Option("--index", min=0, help="Index of the first actor started here (Ape-X ε).")
]
OfOpt = Annotated[
    int | None,
    typer.Option(
        "--of", min=1, help="Actors in the whole run, all machines (default: --index + --count)."
    ),
]
NameOpt = Annotated[
    str | None, typer.Option("--name", help="Actor id (one actor only); default a<i>-<hex>.")
]
SeedOpt = Annotated[int | None, typer.Option("--seed", help="Base seed (actor i: seed + 1000·i).")]
MaxStepsOpt = Annotated[
    int | None, typer.Option("--max-steps", min=1, help="Stop each actor after N env steps.")
]
MaxEpisodesOpt = Annotated[
    int | None, typer.Option("--max-episodes", min=1, help="Stop each actor after N episodes.")
]
TeacherOpt = Annotated[
    str,
    typer.Option(
        "--teacher",
        help="none: a student (ε-greedy Q-network). guide: fly the map guide and depth "
        "shield over --teacher-base. planner: fly a planner on the simulator's true "
        "layout (privileged: training only). A teacher's every chunk is a demonstration "
        "for the learner (DQfD); its default name is t<index>-<hex>.",
    ),
]
TeacherBaseOpt = Annotated[
    str,
    typer.Option(
        "--teacher-base",
        help="guide: the policy under it, apf (default: the guide over APF flew 29 of 30 "
        "tuning flights) or qnet (the current weights, greedy; APF until they arrive; "
        "over a young network the guide mostly times out).",
    ),
]
TeacherEpsilonOpt = Annotated[
    float,
    typer.Option(
        "--teacher-epsilon",
        min=0.0,
        max=1.0,
        help="A teacher's ε: how often a random action replaces the teacher's (keep it "
        "small: the guide's shield remembers its own action).",
    ),
]
TrainShieldOpt = Annotated[
    bool,
    typer.Option(
        "--train-shield",
        help="Students fly inside the depth shield: an unsafe proposal is replaced by a "
        "safe action, stored with --veto-penalty off its reward; the shield flies an "
        "episode with p = 1 − step/--shield-anneal-steps (the learner's step).",
    ),
]
ShieldAnnealStepsOpt = Annotated[
    int,
    typer.Option(
        "--shield-anneal-steps",
        min=1,
        help="--train-shield: learner steps over which p falls linearly from 1 to 0.",
    ),
]
VetoPenaltyOpt = Annotated[
    float,
    typer.Option(
        "--veto-penalty",
        min=0.0,
        help="--train-shield: taken off the stored reward of a vetoed step (collision: −100).",
    ),
]
WeightsKeyOpt = Annotated[
    Path | None,
    typer.Option(
        "--weights-key",
        help="The run's Ed25519 public key (PEM; the learner's runs/<run>/weights-key.pub, "
        "copied here on another machine): only weights it signed for this run are loaded, "
        "others are counted in weights/rejected/. Default: load any well-formed weights.",
        dir_okay=False,
    ),
]


@actor_app.callback(invoke_without_command=True)
def actor(
    count: CountOpt = 1,
    run: RunOpt = "default",
    env: EnvOpt = ENV_ID,
    scene: SceneOpt = "train",
    depth: DepthOpt = "gt",
    depth_outage: DepthOutageOpt = 60.0,
    depth_jpeg_quality: DepthJpegQualityOpt = DEFAULT_JPEG_QUALITY,
    epsilon_mode: EpsilonModeOpt = "linear",
    eps_start: EpsStartOpt = 1.0,
    eps_end: EpsEndOpt = 0.1,
    eps_decay_steps: EpsDecayStepsOpt = 10_000,
    chunk_steps: ChunkStepsOpt = 8,
    exp_png: ExpPngOpt = True,
    window: WindowOpt = 8,
    backlog: BacklogOpt = 256,
    envs: EnvsOpt = 1,
    memory: MemoryOpt = 0,
    dagger_every: DaggerEveryOpt = 0,
    reward: RewardOpt = "thesis",
    index: IndexOpt = 0,
    of: OfOpt = None,
    name: NameOpt = None,
    seed: SeedOpt = None,
    max_steps: MaxStepsOpt = None,
    max_episodes: MaxEpisodesOpt = None,
    teacher: TeacherOpt = "none",
    teacher_base: TeacherBaseOpt = "apf",
    teacher_epsilon: TeacherEpsilonOpt = 0.0,
    train_shield: TrainShieldOpt = False,
    shield_anneal_steps: ShieldAnnealStepsOpt = 20_000,
    veto_penalty: VetoPenaltyOpt = 10.0,
    weights_key: WeightsKeyOpt = None,
    max_restarts: MaxRestartsOpt = MAX_CRASHES,
    restart_window: RestartWindowOpt = WINDOW_S / 60,
    torch_threads: ThreadsOpt = 1,
    zenoh_config: ZenohConfigOpt = None,
    connect: ConnectOpt = None,
    listen: ListenOpt = None,
    mode: ModeOpt = None,
    connect_timeout: ConnectTimeoutOpt = 30.0,
) -> None:
    """Run simulation actors: act ε-greedily, publish experience, adopt new weights."""
    _check_choice(epsilon_mode, EPSILON_MODES, "--epsilon-mode")
    _check_layers(env, teacher, teacher_base, train_shield, seed)
    if envs > 1 and (teacher != "none" or train_shield):
        raise typer.BadParameter(
            "--envs > 1 is for students: drop --teacher / --train-shield", param_hint="--envs"
        )
    if memory and not env.startswith("oda/"):
        raise typer.BadParameter(f"the map memory needs oda/UavNav-v0, not {env!r}", param_hint="--memory")  # fmt: skip
    if name is not None and count > 1:
        raise typer.BadParameter(
            "--name names one actor; drop it with --count > 1", param_hint="--name"
        )
    zopts = _zenoh_options(zenoh_config, connect, listen, mode, connect_timeout)
    _check_weights_key(weights_key, run)
    if count == 1:  # more: each child checks its own (actors/spawn.py)
        _check_env(env, scene, depth)
    from actors.actor import ActorConfig
    from actors.argv import ActorProcess
    from actors.exploration import Exploration
    from actors.spawn import run_actors
    from actors.teacher import TrainingShieldConfig

    of = of or index + count
    cfg = ActorConfig(
        run=run, name=name or "", index=index, count=of, env_id=env, scene=scene, depth=depth,
        depth_outage_s=depth_outage, depth_jpeg_quality=depth_jpeg_quality,
        exploration=Exploration(
            mode=epsilon_mode, start=eps_start, end=eps_end, decay_steps=eps_decay_steps,
            index=index, count=of,
        ),
        chunk_steps=chunk_steps, exp_png=exp_png, window=window, backlog=backlog, seed=seed,
        max_env_steps=max_steps, max_episodes=max_episodes, teacher=teacher,
        teacher_base=teacher_base, teacher_epsilon=teacher_epsilon, train_shield=train_shield,
        shield=TrainingShieldConfig(anneal_steps=shield_anneal_steps, veto_penalty=veto_penalty),
        envs=envs, memory=memory, dagger_every=dagger_every, reward=reward,
        weights_key=None if weights_key is None else str(weights_key),
    )  # fmt: skip
    from actors.actor import ActorSetupError, check_dagger, check_reward

    for check, hint in ((check_reward, "--reward"), (check_dagger, "--dagger-every")):
        try:
            check(cfg)
        except ActorSetupError as exc:
            raise typer.BadParameter(str(exc), param_hint=hint) from None
    from common.restarts import RestartPolicy

    policy = RestartPolicy(max_crashes=max_restarts, window_s=60 * restart_window)
    raise typer.Exit(run_actors(cfg, ActorProcess(zopts, torch_threads), count, policy))


def _check_choice(value: str, choices: tuple[str, ...] | list[str], option: str) -> str:
    if value not in choices:
        raise typer.BadParameter(f"{value!r} is not one of {', '.join(choices)}", param_hint=option)
    return value


def _check_layers(env: str, teacher: str, base: str, train_shield: bool, seed: int | None) -> None:
    """--teacher and --train-shield: oda/UavNav-v0 only, not together, training seeds."""
    _check_choice(teacher, TEACHERS, "--teacher")
    _check_choice(base, TEACHER_BASES, "--teacher-base")
    if (teacher != "none" or train_shield) and not env.startswith("oda/"):
        raise typer.BadParameter(
            f"needs oda/UavNav-v0, not {env!r}", param_hint="--teacher/--train-shield"
        )
    if teacher != "none" and train_shield:
        raise typer.BadParameter(
            "a teacher flies its teacher; --train-shield is for students", param_hint="--teacher"
        )
    if teacher == "planner" and seed is not None and seed >= 1_000_000_000:
        raise typer.BadParameter(
            "the planner reads the true layout: keep --seed below the validation seeds (10⁹)",
            param_hint="--seed",
        )


def _check_weights_key(path: Path | None, run: str) -> None:
    """A key that cannot be read or is not Ed25519 fails here, naming the file."""
    if path is None:
        return
    from common.signing import SigningError, verifier_from

    try:
        verifier_from(path, run)
    except SigningError as exc:
        raise typer.BadParameter(str(exc), param_hint="--weights-key") from None


def _check_env(env: str, scene: str, depth: str) -> None:
    """Unknown depth sources, env ids and scenes fail here, before the actor waits for its
    learner."""
    import gymnasium as gym

    import actors.sim  # noqa: F401  (registers oda/UavNav-v0)
    from actors.depth_source import source_names

    _check_choice(depth, source_names(), "--depth")
    try:
        gym.spec(env)
    except gym.error.Error as exc:
        raise typer.BadParameter(f"{env!r}: {exc}", param_hint="--env") from None
    if env.startswith("oda/"):
        from actors.sim.scenes import SCENES

        _check_choice(scene, list(SCENES), "--scene")


def _zenoh_options(zenoh_config: Path | None, connect, listen, mode, timeout: float):
    from common.zenoh_setup import DEFAULT_ENDPOINT, ZenohOptions, ZenohSetupError

    try:
        return ZenohOptions.from_cli(
            zenoh_config, connect, listen, mode, timeout, default_connect=(DEFAULT_ENDPOINT,)
        )
    except ZenohSetupError as exc:
        raise typer.BadParameter(str(exc)) from None
