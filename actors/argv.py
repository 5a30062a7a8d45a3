"""An actor's command line, derived from its config: the one place that spells the flags
of `oda actor` for a process that starts another (`oda actor --count N`, `oda up`).

`actor_argv(cfg, process)` maps every `ActorConfig` field that has a flag, and the process
around it (`ActorProcess`: the Zenoh session, torch threads), to `oda actor`'s options, so
that parsing them gives back the same config (tests/test_actor.py round-trips it). The
few fields without a flag (`NO_FLAG`) must keep their defaults; the child computes the
same ones (delivery from `ODA_DELIVERY`, which a child inherits).
"""

from __future__ import annotations

import sys
from dataclasses import MISSING, dataclass, field, fields

from actors.actor import ActorConfig
from common.zenoh_setup import ZenohOptions

NO_FLAG = frozenset({"ack_timeout_s", "delivery", "pace_backlog", "pace_timeout_s", "drain_s"})
"""ActorConfig fields that `oda actor` does not expose (tuning for tests and benches)."""


@dataclass(frozen=True)
class ActorProcess:
    """The process around an actor: its Zenoh session and torch's threads."""

    zenoh: ZenohOptions = field(default_factory=ZenohOptions)
    torch_threads: int = 1
    """torch intra-op threads (1 where processes share a machine)."""


def actor_argv(cfg: ActorConfig, process: ActorProcess | None = None) -> list[str]:
    """`oda actor`'s options for `cfg` in `process`, all but `--count`. `cfg.index` is the
    (first) actor's index, `cfg.count` the actors in the whole run (`--of`)."""
    _check_representable(cfg)
    ex, sh = cfg.exploration, cfg.shield
    argv = [
        *("--run", cfg.run, "--index", str(cfg.index), "--of", str(cfg.count)),
        *("--env", cfg.env_id, "--scene", cfg.scene, "--depth", cfg.depth),
        *("--depth-outage", str(cfg.depth_outage_s)),
        *("--depth-jpeg-quality", str(cfg.depth_jpeg_quality)),
        *("--epsilon-mode", ex.mode, "--eps-start", str(ex.start), "--eps-end", str(ex.end)),
        *("--eps-decay-steps", str(ex.decay_steps), "--chunk-steps", str(cfg.chunk_steps)),
        *("--window", str(cfg.window), "--backlog", str(cfg.backlog), "--envs", str(cfg.envs)),
        *("--memory", str(cfg.memory)),
        *("--dagger-every", str(cfg.dagger_every), "--reward", cfg.reward),
        *("--teacher", cfg.teacher, "--teacher-base", cfg.teacher_base),
        *("--teacher-epsilon", str(cfg.teacher_epsilon)),
        *("--shield-anneal-steps", str(sh.anneal_steps), "--veto-penalty", str(sh.veto_penalty)),
        *(["--train-shield"] if cfg.train_shield else []),
        *([] if cfg.exp_png else ["--exp-raw"]),
        *_optional("--name", cfg.name or None),
        *_optional("--seed", cfg.seed),
        *_optional("--max-steps", cfg.max_env_steps),
        *_optional("--max-episodes", cfg.max_episodes),
        *_optional("--weights-key", cfg.weights_key),
    ]
    return argv + process_argv(process or ActorProcess())


def process_argv(process: ActorProcess) -> list[str]:
    """The Zenoh and torch options (common/options.py) of `process`."""
    z = process.zenoh
    return [
        *_optional("--zenoh-config", z.config_file),
        *[a for e in z.connect for a in ("--connect", e)],
        *[a for e in z.listen for a in ("--listen", e)],
        *_optional("--mode", z.mode),
        *("--connect-timeout", str(z.connect_timeout_s)),
        *("--torch-threads", str(process.torch_threads)),
    ]


def actor_command(
    cfg: ActorConfig, process: ActorProcess | None = None, count: int = 1
) -> list[str]:
    """The command line of `oda actor --count <count>` for `cfg` (this interpreter)."""
    head = [sys.executable, "-m", "common.app.cli", "actor", "--count", str(count)]
    return [*head, *actor_argv(cfg, process)]


def _check_representable(cfg: ActorConfig) -> None:
    """A config the command line can carry: fields without a flag at their defaults, and
    the exploration's index and count those of the actor (the CLI fills both from one)."""
    if (cfg.exploration.index, cfg.exploration.count) != (cfg.index, cfg.count):
        raise ValueError(
            f"exploration index/count {cfg.exploration.index}/{cfg.exploration.count} "
            f"differ from the actor's {cfg.index}/{cfg.count}"
        )
    for f in fields(cfg):
        if f.name in NO_FLAG:
            default = f.default if f.default_factory is MISSING else f.default_factory()
            if getattr(cfg, f.name) != default:
                raise ValueError(f"ActorConfig.{f.name} has no `oda actor` flag: keep its default")


def _optional(flag: str, value: object) -> list[str]:
    return [] if value is None else [flag, str(value)]
