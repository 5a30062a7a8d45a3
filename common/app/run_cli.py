"""`oda up` (the main job on one machine) and `oda metrics` (every component's metrics).

Only typer at module level: the library code (common/app/up.py, common/app/progress.py, Zenoh)
is imported inside the commands so `oda --help` stays fast.
"""

from __future__ import annotations

import json
import time
from contextlib import nullcontext
from pathlib import Path
from typing import Annotated

import typer

from common.image_codec import DEFAULT_JPEG_QUALITY
from common.options import (
    ConnectOpt,
    ConnectTimeoutOpt,
    EpsDecayStepsOpt,
    MaxRestartsOpt,
    ModeOpt,
    RestartWindowOpt,
    RunOpt,
    ZenohConfigOpt,
)
from common.restarts import MAX_CRASHES, WINDOW_S  # stdlib only: --help stays fast

REWARDS = ("thesis", "route")  # actors/route_reward.py REWARDS (not imported: it loads torch)

STATUS_EVERY_S = 5.0  # `oda up` into a log: one status line this often

PassThroughOpt = Annotated[
    list[str] | None,
    typer.Option(
        help="One extra option for that command, repeatable, e.g. --learner-arg=--algo=double."
    ),
]


def _depthsvc_command(backend: str):
    """The depth service for `oda up --depth svc`: one replica, the shipped model, one torch
    thread (it shares the machine with the learner and the actors), `backend`'s forward."""

    def command(run: str, endpoint: str) -> list[str]:
        from common.app.up import oda_command

        args = ("--run", run, "--replica", "up-0", "--connect", endpoint, "--torch-threads", "1")
        return oda_command("depthsvc", *args, "--backend", backend)

    return command


def _services(depth: str, backend: str, runs_dir: Path, validate_flights: int) -> tuple:
    """The processes beside the learner and the actors: the depth service, the validator."""
    services = [("depthsvc", _depthsvc_command(backend))] if depth == "svc" else []
    if validate_flights:
        services.append(("validate", _validate_command(runs_dir, validate_flights)))
    return tuple(services)


def _validate_command(runs_dir: Path, flights: int):
    """`oda validate RUN --watch` beside the run (`oda up --validate-flights N`)."""

    def command(run: str, endpoint: str) -> list[str]:
        from common.app.up import oda_command

        return oda_command("validate", run, "--runs-dir", str(runs_dir), "--flights", str(flights), "--torch-threads", "1")  # fmt: skip

    return command


def up_command(
    ctx: typer.Context,
    actors: Annotated[int, typer.Option("--actors", min=1, help="Actor processes to start.")] = 2,
    minutes: Annotated[
        float, typer.Option("--minutes", min=0.05, help="Stop after this many minutes.")
    ] = 14.0,
    episodes: Annotated[
        int | None, typer.Option("--episodes", min=1, help="Stop after this many episodes.")
    ] = None,
    run: Annotated[
        str | None, typer.Option("--run", help="Run name (default: up-<date>-<time>).")
    ] = None,
    env: Annotated[str, typer.Option("--env", help="Gymnasium env id.")] = "oda/UavNav-v0",
    scene: Annotated[str, typer.Option("--scene", help="UavNav training scene.")] = "train",
    depth: Annotated[
        str | None,
        typer.Option(
            "--depth",
            help="Depth source: svc (starts the depth service with the shipped model: the full "
            "monocular pipeline; the default for oda/UavNav-v0) or gt (the simulator's depth; "
            "the default for other envs).",
        ),
    ] = None,
    algo: Annotated[
        str, typer.Option("--algo", help="dqn | double | dueling | double-dueling (the learner's).")
    ] = "dqn",
    eps_decay_steps: EpsDecayStepsOpt = 10_000,
    resume: Annotated[
        bool, typer.Option("--resume", help="Continue runs/<run> from its checkpoint and buffer.")
    ] = False,
    port: Annotated[
        int,
        typer.Option("--port", min=0, max=65535, help="Learner's loopback port (0: a free one)."),
    ] = 0,
    runs_dir: Annotated[Path, typer.Option("--runs-dir", help="Where runs/<run>/ goes.")] = Path(
        "runs"
    ),
    listen: Annotated[
        list[str] | None,
        typer.Option(
            "--listen",
            help="Also let the learner listen here (e.g. tcp/0.0.0.0:7447) so actors on other "
            "machines can join with `oda actor --connect tcp/<this host>:7447`. Repeatable.",
        ),
    ] = None,
    learner_arg: PassThroughOpt = None,
    actor_arg: PassThroughOpt = None,
    teachers: Annotated[
        int | None,
        typer.Option(
            "--teachers",
            min=0,
            help="Teacher actors beside the students (`oda actor --teacher`): every chunk "
            "they send is a demonstration the learner keeps apart (DQfD). Default: the "
            "recipe's.",
        ),
    ] = None,
    teacher: Annotated[
        str | None,
        typer.Option(
            "--teacher",
            help="The teachers' teacher: guide (map guide + depth shield over APF) or planner "
            "(plans on the simulator's true layout: training only). Default: the recipe's.",
        ),
    ] = None,
    train_shield: Annotated[
        bool | None,
        typer.Option(
            "--train-shield/--no-train-shield",
            help="The students fly inside the depth shield, annealed off over training "
            "(`oda actor --train-shield`; --actor-arg=--shield-anneal-steps=N to tune). "
            "Default: the recipe's.",
        ),
    ] = None,
    depth_backend: Annotated[
        str,
        typer.Option(
            "--depth-backend",
            help="With --depth svc: the depth service's forward pass, onnx (default: ONNX "
            "Runtime, batch norm folded) or eager, folded, compile, onnx-int8 "
            "(docs/DEPTHSVC.md).",
        ),
    ] = "onnx",
    recipe: Annotated[
        str,
        typer.Option(
            "--recipe",
            help="thesis (1-step, uniform replay: the thesis's method) or fast (3-step "
            "returns, prioritized replay, DrQ, a planner teacher's demonstrations with "
            "DQfD's margin loss, the annealed training shield; docs/LEARNER.md) or "
            "fast-small (fast on the 60×80 input: cheaper updates). Flags "
            "given explicitly (--teachers, --teacher, --train-shield, --learner-arg) win.",
        ),
    ] = "thesis",
    depth_jpeg_quality: Annotated[
        int,
        typer.Option(
            "--depth-jpeg-quality",
            min=0,
            max=100,
            help="With --depth svc: the actors send camera frames to the depth service as "
            "JPEG of this quality (1-100), or 0 for raw RGB (`oda actor --depth-jpeg-quality`).",
        ),
    ] = DEFAULT_JPEG_QUALITY,
    env_preset: Annotated[
        str | None,
        typer.Option(
            "--preset",
            help="An env with the settings that suit it: cartpole (CartPole-v1 with CleanRL's "
            'DQN settings; docs/LEARNER.md "Presets"). Flags given explicitly win.',
        ),
    ] = None,
    envs: Annotated[
        int,
        typer.Option(
            "--envs",
            min=1,
            max=64,
            help="Envs per student actor process (`oda actor --envs`): one batched depth "
            "request and Q-network forward for all of them.",
        ),
    ] = 1,
    memory: Annotated[
        int | None,
        typer.Option(
            "--memory",
            min=0,
            help="Map memory for traps: bearing sectors of remembered surfaces appended to "
            "the goal, for the learner and every actor (actors/map_memory.py; 0: none). "
            "Default: the recipe's.",
        ),
    ] = None,
    dagger_every: Annotated[
        int | None,
        typer.Option(
            "--dagger-every",
            min=0,
            help="DAgger for the students (`oda actor --dagger-every`): every K-th step of "
            "their episodes is labelled with the privileged planner's action, and the "
            "learner puts DQfD's margin loss on it (0: off). Default: the recipe's.",
        ),
    ] = None,
    reward: Annotated[
        str | None,
        typer.Option(
            "--reward",
            help="Every actor's training reward (`oda actor --reward`): thesis (table 4.2, "
            "straight-line progress) or route (progress along the shortest route on the "
            "true layout: privileged shaping for training; evaluation never sees it). "
            "Default: the recipe's.",
        ),
    ] = None,
    validate_flights: Annotated[
        int,
        typer.Option(
            "--validate-flights",
            min=0,
            help="Beside the run, `oda validate` flies each new checkpoint this many times a "
            "validation scene (bare, simulator depth, seeds 10⁹ + i) and keeps the best as "
            "runs/<run>/best_validation.safetensors; it costs CPU the run would use (0: off).",
        ),
    ] = 0,
    max_restarts: MaxRestartsOpt = MAX_CRASHES,
    restart_window: RestartWindowOpt = WINDOW_S / 60,
    restart_learner: Annotated[
        bool,
        typer.Option(
            "--restart-learner",
            help="A crashed learner restarts from its last checkpoint (--resume), replay "
            "buffer included; without it, a learner crash ends the run.",
        ),
    ] = False,
) -> None:
    """Train on this machine: the learner and N actors on loopback, with live progress."""
    if env_preset is not None:
        actors, minutes, env, eps_decay_steps, learner_arg, actor_arg = _apply_preset(
            ctx, env_preset, actors, minutes, env, eps_decay_steps, learner_arg, actor_arg
        )
    if depth is None:  # the shipped depth checkpoint makes the monocular pipeline the default
        depth = "svc" if env.startswith("oda/") else "gt"
    if depth not in ("gt", "svc"):
        raise typer.BadParameter(f"{depth!r} is not gt or svc", param_hint="--depth")
    if depth == "svc":
        from depthsvc import BACKENDS  # torch-free: no model is loaded to check a name

        if depth_backend not in BACKENDS:
            raise typer.BadParameter(
                f"{depth_backend!r}: one of {', '.join(BACKENDS)}", param_hint="--depth-backend"
            )
    from common.app.up import RECIPES

    if recipe not in RECIPES:
        raise typer.BadParameter(f"{recipe!r}: one of {', '.join(RECIPES)}", param_hint="--recipe")
    preset = RECIPES[recipe]
    teachers = preset.teachers if teachers is None else teachers
    teacher = preset.teacher if teacher is None else teacher
    train_shield = preset.train_shield if train_shield is None else train_shield
    memory = preset.memory if memory is None else memory
    dagger_every = preset.dagger_every if dagger_every is None else dagger_every
    reward = preset.reward if reward is None else reward
    if reward not in REWARDS:
        raise typer.BadParameter(f"{reward!r}: one of {', '.join(REWARDS)}", param_hint="--reward")
    if reward != "thesis" and not env.startswith("oda/"):
        raise typer.BadParameter(f"the route reward needs oda/UavNav-v0, not {env!r}", param_hint="--reward")  # fmt: skip
    if dagger_every and not env.startswith("oda/"):
        raise typer.BadParameter(f"DAgger's planner needs oda/UavNav-v0, not {env!r}", param_hint="--dagger-every")  # fmt: skip
    if memory and not env.startswith("oda/"):
        raise typer.BadParameter(f"the map memory needs oda/UavNav-v0, not {env!r}", param_hint="--memory")  # fmt: skip
    if teacher not in ("guide", "planner"):
        raise typer.BadParameter(f"{teacher!r} is not guide or planner", param_hint="--teacher")
    if envs > 1 and train_shield:
        raise typer.BadParameter("--envs > 1 flies without --train-shield", param_hint="--envs")
    if resume and run is None:
        raise typer.BadParameter(
            "--resume needs --run NAME (the run to continue)", param_hint="--resume"
        )
    from common import keys
    from common.app.up import UpConfig
    from common.restarts import RestartPolicy
    from common.zenoh_setup import ZenohSetupError, check_endpoint

    try:
        extra_listen = tuple(check_endpoint(e) for e in listen or ())
    except ZenohSetupError as exc:
        raise typer.BadParameter(str(exc), param_hint="--listen") from None

    name = run or time.strftime("up-%Y%m%d-%H%M%S")
    try:
        keys.check_name(name, "run")
    except ValueError as exc:
        raise typer.BadParameter(str(exc), param_hint="--run") from None
    if resume and not (runs_dir / name).is_dir():
        raise typer.BadParameter(f"no run folder {runs_dir / name} to resume", param_hint="--run")
    cfg = UpConfig(
        run=name, actors=actors, minutes=minutes, episodes=episodes,
        env=env, scene=scene, depth=depth, depth_jpeg_quality=depth_jpeg_quality, algo=algo,
        eps_decay_steps=eps_decay_steps,
        port=port, runs_dir=runs_dir, resume=resume, extra_listen=extra_listen,
        learner_args=(*preset.learner_args, *(learner_arg or ())),  # the user's last: they win
        actor_args=tuple(actor_arg or ()),
        teachers=teachers, teacher=teacher, train_shield=train_shield, envs=envs,
        memory=memory, dagger_every=dagger_every, reward=reward,
        services=_services(depth, depth_backend, runs_dir, validate_flights),
        restart=RestartPolicy(max_crashes=max_restarts, window_s=60 * restart_window),
        restart_learner=restart_learner,
    )  # fmt: skip
    _run_live(cfg)


def _apply_preset(ctx: typer.Context, name: str, actors, minutes, env, eps_decay_steps,
                  learner_arg, actor_arg):  # fmt: skip
    """The preset's values for every option left at its default; its learner and actor
    options go first, so the user's own --learner-arg / --actor-arg come later and win."""
    from common.app.presets import PRESETS

    if name not in PRESETS:
        raise typer.BadParameter(f"{name!r}: one of {', '.join(PRESETS)}", param_hint="--preset")
    p = PRESETS[name]

    def given(param: str) -> bool:
        source = ctx.get_parameter_source(param)  # None or DEFAULT: left alone
        return source is not None and source.name != "DEFAULT"

    if given("env") and env != p.env:
        raise typer.BadParameter(
            f"--preset {name} is for {p.env}, not {env}", param_hint="--preset"
        )
    return (
        actors if given("actors") else p.actors,
        minutes if given("minutes") else p.minutes,
        p.env,
        eps_decay_steps if given("eps_decay_steps") else p.eps_decay_steps,
        [*p.learner_args, *(learner_arg or ())],
        [*p.actor_args, *(actor_arg or ())],
    )


def _run_live(cfg) -> None:
    import signal
    import threading

    from rich.console import Console
    from rich.live import Live

    from common.app.progress import progress_table, status_line
    from common.app.up import UpError, run_up

    console = Console()
    stop = threading.Event()
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    budget = f"{cfg.minutes:g} min" + (f" or {cfg.episodes} episodes" if cfg.episodes else "")
    console.print(
        f"oda up: run [bold]{cfg.run}[/] → {cfg.run_dir}/ ({cfg.actors} actors, {budget})"
    )
    console.print(f"curves:   tensorboard --logdir {cfg.runs_dir}  (then http://localhost:6006)")
    # Not a terminal (a log, a pipe): no live table, one plain status line every few s.
    live = Live(console=console, refresh_per_second=2) if console.is_terminal else None
    next_line = [0.0]

    def tick(row: dict, elapsed: float) -> None:
        if live is not None:
            live.update(progress_table(row, f"{cfg.run} · {elapsed / 60:.1f}/{cfg.minutes:g} min"))
        elif elapsed >= next_line[0]:
            next_line[0] = elapsed + STATUS_EVERY_S
            print(status_line(row, elapsed), flush=True)

    try:
        with live or nullcontext():
            result = run_up(cfg, tick, stop)
    except UpError as exc:
        console.print(f"[red]error:[/] {exc}")  # it names the child and its log
        raise typer.Exit(1) from None
    if live is not None:
        console.print()  # the live table's last line ends without a newline
    console.print(
        f"stopped after {result.elapsed_s / 60:.1f} min: {result.reason}; {result.episodes} episodes"
    )
    if any(result.restarts.values()):
        console.print(f"restarts: {', '.join(f'{k} {v}' for k, v in result.restarts.items())}")
    console.print(
        f"run folder: {cfg.run_dir}/ (up.json, episodes.jsonl, checkpoints, tensorboard/, logs/)"
    )
    if result.reward_png:
        console.print(f"reward curve: {result.reward_png}")
    where = "" if cfg.runs_dir == Path("runs") else f" --runs-dir {cfg.runs_dir}"
    console.print(
        f"resume:   oda up --run {cfg.run} --resume --env {cfg.env} --depth {cfg.depth}"
        f" --actors {cfg.actors}{where}"
    )
    console.print(f"evaluate: oda eval {cfg.run_dir}")
    if (cfg.run_dir / "best.safetensors").is_file():
        console.print(f"          oda eval {cfg.run_dir}/best.safetensors  (best training window)")
    console.print(f"curves:   tensorboard --logdir {cfg.runs_dir}")
    bad = {k: v for k, v in result.exit_codes.items() if v not in (0, -15)}
    if bad:
        console.print(f"[yellow]exit codes:[/] {bad} (see {cfg.run_dir}/logs/)")
    if result.failed:  # a child died on its own: the rest were stopped, the run is not done
        console.print(f"[red]error:[/] {result.reason}")
        raise typer.Exit(1)


def _local_run_endpoint(runs_dir: Path, run: str) -> list[str] | None:
    """The endpoint `oda up` wrote to <runs_dir>/<run>/up.json, or None (no such run)."""
    try:
        endpoint = json.loads((runs_dir / run / "up.json").read_text())["endpoint"]
    except (OSError, ValueError, KeyError, TypeError):
        return None
    return [endpoint] if isinstance(endpoint, str) else None


def metrics_command(
    run: RunOpt = "default",
    watch: Annotated[
        bool, typer.Option("--watch", help="Refresh every --interval seconds.")
    ] = False,
    interval: Annotated[
        float, typer.Option("--interval", min=0.2, help="Seconds between refreshes.")
    ] = 2.0,
    zenoh_config: ZenohConfigOpt = None,
    connect: ConnectOpt = None,
    mode: ModeOpt = None,
    connect_timeout: ConnectTimeoutOpt = 5.0,
    runs_dir: Annotated[
        Path, typer.Option("--runs-dir", help="Where a local run's up.json is looked for.")
    ] = Path("runs"),
) -> None:
    """Every component's metrics (oda/<run>/metrics/**) as one table. Without --connect
    (or --zenoh-config), a run started here by `oda up` is found through
    <runs-dir>/<run>/up.json (its learner listens on a port of its own)."""
    if not connect and zenoh_config is None:
        connect = _local_run_endpoint(runs_dir, run)
    from rich.console import Console
    from rich.live import Live

    from common.app.progress import metrics_table
    from common.metrics import collect_metrics
    from common.zenoh_setup import (
        DEFAULT_ENDPOINT,
        ZenohOptions,
        ZenohSetupError,
        open_session,
        wait_for_peer,
    )  # fmt: skip

    try:
        zopts = ZenohOptions.from_cli(
            zenoh_config, connect, None, mode, connect_timeout, default_connect=(DEFAULT_ENDPOINT,)
        )
        with open_session(zopts) as session:
            wait_for_peer(session, 1.0)
            time.sleep(0.3)  # let gossip link the other peers before the first query
            title = f"oda metrics · run {run}"
            if not watch:
                comps = collect_metrics(session, run)
                Console().print(
                    metrics_table(comps, title) if comps else f"no component answers on run {run!r}"
                )
                return
            with Live(refresh_per_second=1) as live:
                while True:
                    live.update(metrics_table(collect_metrics(session, run), title))
                    time.sleep(interval)
    except ZenohSetupError as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(2) from None
    except KeyboardInterrupt:
        pass
