"""`oda up`: the learner and N actors on one machine, on loopback, with live progress.

The embedded default: no router to install. The learner listens on
tcp/127.0.0.1:<port>; the actors (one `oda actor --count N` process tree), any extra
services (the depth service with `--depth svc`, through `UpConfig.services`) and this
process connect to it. This process subscribes to the episode summaries (the episode log,
`runs/<run>/episodes.jsonl`), reads every component's metrics queryable once a second for
the live table, stops everything on the budget (`--minutes`, `--episodes`) — actors first,
so their backlogs drain into the learner, then the learner, which checkpoints — and
writes the reward-curve PNG. The children are supervised (common/app/supervisor.py): a
crashed actor or service is restarted with backoff, a crashed learner too with
`--restart-learner` (from its last checkpoint), and the restarts are counted on this
process's metrics (`restarts/<role>`, role `supervisor`). Before anything starts it makes
the run's weights key (runs/<run>/weights-key.pem, .pub: common/signing.py): the learner
signs every broadcast with it and the actors load only what it signed. The run fails only when the
learner is gone for good or a role crashes more than `--max-restarts` times within
`--restart-window`: the rest are stopped in that same order and the result says which one
died and where its log is. A child that exits cleanly by itself ends the run.
"""

from __future__ import annotations

import json
import sys
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

from actors.actor import ActorConfig
from actors.argv import ActorProcess, actor_command
from actors.exploration import Exploration
from common import keys, signing, wire
from common import metric_names as M
from common.app.progress import EpisodeTally, summarize
from common.app.supervisor import Child, Supervisor
from common.image_codec import DEFAULT_JPEG_QUALITY
from common.metrics import collect_metrics, serve_metrics
from common.restarts import RestartPolicy
from common.task import ENV_ID
from common.zenoh_setup import ZenohOptions, free_port, has_peer, loopback, open_session

LEARNER_START_S = 120.0  # how long the learner may take to come up (buffer allocation)
ServiceCommand = Callable[[str, str], list[str]]  # (run, endpoint) → command line


@dataclass(frozen=True)
class Recipe:
    """A training recipe: the learner's switches and the actors beside the students.
    Variants as data (`oda up --recipe NAME`); explicit flags override a recipe's."""

    learner_args: tuple[str, ...] = ()
    teachers: int = 0
    teacher: str = "guide"
    train_shield: bool = False
    memory: int = 0
    dagger_every: int = 0
    reward: str = "thesis"


RECIPES: dict[str, Recipe] = {
    # the thesis's method: 1-step targets, uniform replay, no teacher, no shield
    "thesis": Recipe(),
    # the learning issue's recipe (docs/LEARNER.md "Recipe"; measured in
    # bench/bench_learning.py): 3-step returns, prioritized replay, DrQ shifts, a
    # demonstration partition with DQfD's margin loss fed by one planner teacher (training
    # only), and the students inside the depth shield, annealed off
    "fast": Recipe(
        learner_args=(
            "--n-step=3",
            "--per",
            "--augment",
            "--demo-capacity=20000",
            "--demo-fraction=0.25",
        ),
        teachers=1,
        teacher="planner",
        train_shield=True,
    ),
}
# `fast` on the cheaper update (issue 17 part 7, issue 18): frames averaged to 60×80 inside
# the net, its own conv stack (docs/LEARNER.md "Recipe")
RECIPES["fast-small"] = replace(
    RECIPES["fast"], learner_args=(*RECIPES["fast"].learner_args, "--net-input=small")
)


@dataclass(frozen=True)
class UpConfig:
    """One `oda up` run (saved as runs/<run>/up.json)."""

    run: str
    actors: int = 2
    minutes: float = 14.0
    episodes: int | None = None
    env: str = ENV_ID
    scene: str = "train"
    depth: str = "gt"
    depth_jpeg_quality: int = DEFAULT_JPEG_QUALITY
    """--depth svc: the actors' JPEG quality for camera frames (0: raw RGB)."""
    algo: str = "dqn"
    eps_decay_steps: int = 10_000
    """The ε schedule's length (eq. 4.12), given to every actor (ε is the actors' alone)."""
    port: int = 0
    """Loopback port for the learner (0: a free one)."""
    runs_dir: Path = Path("runs")
    extra_listen: tuple[str, ...] = ()
    """More learner endpoints (e.g. tcp/0.0.0.0:7447) for actors on other machines."""
    resume: bool = False
    learner_args: tuple[str, ...] = ()
    """Extra `oda learner` options, passed through (e.g. --algo double)."""
    actor_args: tuple[str, ...] = ()
    """Extra `oda actor` options, passed through (e.g. --epsilon-mode apex)."""
    teachers: int = 0
    """Teacher actors beside the students (`oda actor --teacher`): demonstrations."""
    teacher: str = "guide"
    """The teachers' teacher: guide or planner (actors/teacher.py)."""
    train_shield: bool = False
    """The students fly inside the annealed depth shield (`oda actor --train-shield`)."""
    envs: int = 1
    """Envs per student actor process (`oda actor --envs`): batched depth and forward."""
    memory: int = 0
    """Map-memory sectors for the learner and every actor (`--memory`; 0: none)."""
    dagger_every: int = 0
    """DAgger: the students' every K-th step labelled by the planner (0: off)."""
    reward: str = "thesis"
    """Every actor's training reward (`oda actor --reward`): thesis or route."""
    services: tuple[tuple[str, ServiceCommand], ...] = field(default=(), repr=False)
    """Extra processes (name, command builder), e.g. the depth service for --depth svc."""
    restart: RestartPolicy = field(default_factory=RestartPolicy)
    """How often a role may crash and come back (`--max-restarts` in `--restart-window`)."""
    restart_learner: bool = False
    """A crashed learner restarts from its last checkpoint (`--restart-learner`)."""

    @property
    def run_dir(self) -> Path:
        return self.runs_dir / self.run


def oda_command(*args: str) -> list[str]:
    return [sys.executable, "-m", "common.app.cli", *args]


def learner_command(cfg: UpConfig, endpoint: str, resume: bool | None = None) -> list[str]:
    """`oda learner` for the run (`resume`: continue from its checkpoint; default cfg's)."""
    args = ["learner", "--run", cfg.run, "--env", cfg.env, "--listen", endpoint, "--algo", cfg.algo]
    args += [a for e in cfg.extra_listen for a in ("--listen", e)]
    args += ["--runs-dir", str(cfg.runs_dir), "--torch-threads", "1"]
    if cfg.resume if resume is None else resume:
        args += ["--resume", cfg.run]
    if cfg.memory:
        args += ["--memory", str(cfg.memory)]
    return oda_command(*args, *cfg.learner_args)


def actors_command(cfg: UpConfig, endpoint: str) -> list[str]:
    """The student actors: one `oda actor --count N`, indices 0..N-1."""
    students = _actor_config(
        cfg, 0, cfg.actors, train_shield=cfg.train_shield, envs=cfg.envs,
        dagger_every=cfg.dagger_every,
    )  # fmt: skip
    head = actor_command(students, _actor_process(endpoint), cfg.actors)
    return [*head, *_restart_args(cfg), *cfg.actor_args]


def teachers_command(cfg: UpConfig, endpoint: str) -> list[str]:
    """The teacher actors: one `oda actor --count T --teacher ...`, indices after the students'."""
    of = cfg.actors + cfg.teachers
    teachers = _actor_config(cfg, cfg.actors, of, teacher=cfg.teacher)
    head = actor_command(teachers, _actor_process(endpoint), cfg.teachers)
    return [*head, *_restart_args(cfg), *cfg.actor_args]


def _restart_args(cfg: UpConfig) -> list[str]:
    """An actor tree restarts its own actors with the run's policy."""
    p = cfg.restart
    return ["--max-restarts", str(p.max_crashes), "--restart-window", str(p.window_s / 60)]


def has_checkpoint(cfg: UpConfig) -> bool:
    """Whether the run has a checkpoint a restarted learner can resume from."""
    from learner.checkpoint import latest_checkpoint  # the learner's own layout of them

    return latest_checkpoint(cfg.run_dir / "checkpoints") is not None


def _actor_config(cfg: UpConfig, index: int, of: int, **layers) -> ActorConfig:
    """The actors' config from the run's: env, scene, depth and ε schedule (eq. 4.12)."""
    explore = Exploration(decay_steps=cfg.eps_decay_steps, index=index, count=of)
    return ActorConfig(
        run=cfg.run, index=index, count=of, env_id=cfg.env, scene=cfg.scene, depth=cfg.depth,
        depth_jpeg_quality=cfg.depth_jpeg_quality, exploration=explore, memory=cfg.memory,
        reward=cfg.reward, weights_key=str(cfg.run_dir / signing.PUBLIC_NAME), **layers,
    )  # fmt: skip


def _actor_process(endpoint: str) -> ActorProcess:
    """One torch thread each; they start beside the learner, so they wait for it."""
    return ActorProcess(ZenohOptions(connect=(endpoint,), connect_timeout_s=LEARNER_START_S), 1)


class EpisodeLog:
    """Episode summaries → runs/<run>/episodes.jsonl; the Zenoh callback only enqueues.
    The tally (the live table, `--episodes`) counts the students' episodes: a teacher's
    flights are logged (marked `demo`) and counted apart, as the learner's charts do."""

    def __init__(self, session, run: str, path: Path) -> None:
        self.path, self.tally, self.rejected = path, EpisodeTally(), 0
        self.teacher_episodes = 0
        self._inbox: deque[bytes] = deque(maxlen=100_000)
        self._file = path.open("a", encoding="utf-8")
        self._sub = session.declare_subscriber(
            keys.episodes_all(run), lambda s: self._inbox.append(s.payload.to_bytes())
        )

    def flush(self) -> None:
        """Decode and append what arrived (the caller's thread)."""
        while self._inbox:
            try:
                ep = wire.decode(self._inbox.popleft(), wire.Episode)
            except wire.WireError:
                self.rejected += 1
                continue
            self._file.write(json.dumps(M.episode_log_line(ep.as_json())) + "\n")
            if ep.demo:
                self.teacher_episodes += 1
            else:
                self.tally.add(ep.return_, ep.success)
        self._file.flush()

    def close(self) -> None:
        self._sub.undeclare()
        self.flush()
        self._file.close()


@dataclass
class UpResult:
    reason: str
    elapsed_s: float
    episodes: int
    last_row: dict
    exit_codes: dict[str, int]
    reward_png: Path | None
    failed: bool = False
    """A child crashed for good (the reason names it and its log)."""
    restarts: dict[str, int] = field(default_factory=dict)
    """Restarts by role (learner, actors, teachers, depthsvc)."""


def write_config(cfg: UpConfig, endpoint: str, commands: dict[str, list[str]]) -> Path:
    cfg.run_dir.mkdir(parents=True, exist_ok=True)
    doc = {k: v for k, v in asdict(cfg).items() if k != "services"}
    doc["restart"] = asdict(cfg.restart)
    doc |= {"runs_dir": str(cfg.runs_dir), "endpoint": endpoint, "commands": commands}
    path = cfg.run_dir / "up.json"
    path.write_text(json.dumps(doc, indent=2, default=str))
    return path


def _stop_reason(cfg: UpConfig, start: float, log: EpisodeLog) -> str | None:
    if cfg.episodes is not None and log.tally.count >= cfg.episodes:
        return f"{cfg.episodes} episodes"
    if time.monotonic() - start >= cfg.minutes * 60:
        return f"{cfg.minutes:g} minutes"
    return None


def _wait_for_learner(session, procs: Supervisor, timeout_s: float) -> None:
    """Until the learner's endpoint answers; fail fast if a child process dies for good."""
    deadline = time.monotonic() + timeout_s
    while not has_peer(session):
        if (ended := procs.tend()) is not None:
            raise UpError(f"at start, {ended[0]}")
        if time.monotonic() >= deadline:
            raise UpError(
                f"the learner did not come up within {timeout_s:g} s; "
                f"see {procs.log_path('learner')}"
            )
        time.sleep(0.05)


class UpError(RuntimeError):
    """oda up could not start (the message says what and where to look)."""


def children(cfg: UpConfig, endpoint: str) -> list[Child]:
    """What `oda up` runs, the learner first (the others wait for it)."""
    first_start = [True]

    def learner() -> list[str]:  # a restart resumes from the last checkpoint, if any
        resume = None if first_start[0] else cfg.resume or has_checkpoint(cfg)
        first_start[0] = False
        return learner_command(cfg, endpoint, resume)

    kids = [
        Child("learner", learner, restartable=cfg.restart_learner),
        Child("actors", lambda: actors_command(cfg, endpoint), supervises_itself=True),
    ]
    kids += [Child(name, lambda b=build: b(cfg.run, endpoint)) for name, build in cfg.services]
    if cfg.teachers:  # stopped after the students, before the learner (_stop_order)
        kids.append(Child("teachers", lambda: teachers_command(cfg, endpoint), True, True))
    return kids


def run_up(
    cfg: UpConfig,
    on_tick: Callable[[dict, float], None] | None = None,
    stop: threading.Event | None = None,
) -> UpResult:
    """Start everything, watch until the budget is spent (or `stop`), stop it all in order."""
    stop = stop or threading.Event()
    endpoint = loopback(cfg.port or free_port())
    signing.run_key(cfg.run_dir)  # the learner signs with it, the actors check (--weights-key)
    procs = Supervisor(cfg.run_dir / "logs", cfg.restart)
    kids = children(cfg, endpoint)
    for kid in kids:
        procs.start(kid)
    write_config(cfg, endpoint, dict(procs.commands))
    names = list(procs.commands)
    start, row, reason, codes, episodes, failed = time.monotonic(), {}, "stopped", {}, 0, False
    try:
        with (
            open_session(ZenohOptions(connect=(endpoint,), connect_timeout_s=0)) as session,
            serve_metrics(session, cfg.run, M.SUPERVISOR, "up", procs.snapshot),
        ):
            log = EpisodeLog(session, cfg.run, cfg.run_dir / "episodes.jsonl")
            try:
                _wait_for_learner(session, procs, LEARNER_START_S)
                while not stop.is_set():
                    log.flush()
                    row = summarize(collect_metrics(session, cfg.run, timeout_s=1.0), log.tally)
                    if on_tick:
                        on_tick(row, time.monotonic() - start)
                    if (ended := procs.tend()) is not None:
                        reason, failed = ended
                        break
                    if (why := _stop_reason(cfg, start, log)) is not None:
                        reason = why
                        break
                    stop.wait(1.0)
                codes = _stop_all(procs, names)
            finally:
                log.close()
                episodes = log.tally.count
    finally:
        for name in _stop_order(names):  # after an error: whatever still runs, in order
            procs.stop(name, 5)
    png = _plot(cfg)
    elapsed = time.monotonic() - start
    return UpResult(reason, elapsed, episodes, row, codes, png, failed, procs.restarts())


def _stop_order(names: list[str]) -> list[str]:
    """Actors first (they drain into the learner), services next, the learner last."""
    return ["actors", *(n for n in names if n not in ("actors", "learner")), "learner"]


def _stop_all(procs: Supervisor, names: list[str]) -> dict[str, int | None]:
    # The learner writes its checkpoint on SIGTERM; the actors drain their backlogs.
    limits = {"actors": 20, "learner": 60}
    return {name: procs.stop(name, limits.get(name, 10)) for name in _stop_order(names)}


def _plot(cfg: UpConfig) -> Path | None:
    log = cfg.run_dir / "episodes.jsonl"
    if not log.exists():
        return None
    from common.plots import plot_reward_curves

    return plot_reward_curves({cfg.run: log}, cfg.run_dir / "reward_curve.png")
