"""`oda eval` on any Gymnasium env: a policy flown greedily for N episodes, mean ± s.d. return.

The UAV evaluation (tables 4.4–4.6, scenes, baselines) is for `oda/UavNav-v0`; a run on
another env (e.g. `oda up --preset cartpole`) is judged as every DQN library reports it:
the greedy policy's (ε = 0) return over N episodes on fixed seeds (episode i:
`reset(seed=seed_base + i)`), beside a uniform random policy on the same seeds.

Which env a target was trained on: its run folder's `learner_config.json` (`env_id`), or
`up.json` (`env`); a weights file looks in its own folder and the run folder above it
(best.safetensors, checkpoints/ckpt-N/model.safetensors): `targets.run_folders`.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from actors.frame_stack import FrameStack
from actors.policies import PolicyError, _net_config_for
from common.task import ENV_ID

RANDOM = "random"


def run_env(folder: Path) -> str | None:
    """The env id a run folder trained on, from the learner's or `oda up`'s config."""
    for name, key in (("learner_config.json", "env_id"), ("up.json", "env")):
        try:
            env = json.loads((folder / name).read_text()).get(key)
        except (OSError, ValueError, AttributeError):
            continue
        if isinstance(env, str):
            return env
    return None


def target_env(target: str) -> str | None:
    """The env a target (run folder, checkpoint folder, weights file) was trained on, if
    its run says; None for baselines and unknown folders."""
    from actors.eval.targets import run_folders

    return next((e for f in run_folders(target) if (e := run_env(f)) is not None), None)


def targets_env(targets: list[str], given: str | None) -> str:
    """The one env the targets are flown on: `given` (--env), else the runs' own; targets
    trained on different envs cannot share a table."""
    if given is not None:
        return given
    envs = {e for t in targets if (e := target_env(t)) is not None}
    if len(envs) > 1:
        raise PolicyError(f"the targets were trained on different envs ({', '.join(sorted(envs))})")
    return envs.pop() if envs else ENV_ID


class GreedyQNet:
    """argmax_a Q(s, a) on a generic env's observation (the frame itself, stacked)."""

    def __init__(self, net: Any, stack: int, name: str) -> None:
        import torch

        self.net, self.name, self._torch = net.eval(), name, torch
        self.stack = FrameStack(stack)

    @staticmethod
    def _frame(obs: Any) -> np.ndarray:
        a = np.asarray(obs)
        return a if a.dtype == np.uint8 else a.astype(np.float32)  # as the actors store it

    def reset(self, obs: Any, seed: int = 0) -> None:
        self.stack.reset(self._frame(obs))

    def act(self, obs: Any, first: bool = False) -> int:
        frames = self.stack.stack() if first else self.stack.push(self._frame(obs))
        with self._torch.inference_mode():
            q = self.net(self._torch.from_numpy(frames[None]))  # [1, A]
        return int(q.argmax(dim=1)[0])


class RandomPolicy:
    """Uniform over the env's actions, seeded per episode (reproducible)."""

    def __init__(self, n_actions: int) -> None:
        self.name, self.n, self.rng = RANDOM, n_actions, np.random.default_rng(0)

    def reset(self, obs: Any, seed: int = 0) -> None:
        self.rng = np.random.default_rng(seed)

    def act(self, obs: Any, first: bool = False) -> int:
        return int(self.rng.integers(self.n))


def load_greedy(path: Path, name: str | None = None) -> GreedyQNet:
    """A Q-network for any env from a safetensors file (net config in its metadata)."""
    from common.net_config import NetConfig
    from common.qnet import build_qnet
    from common.weights import load_net_bytes, read_metadata

    try:
        data = Path(path).read_bytes()
        config = NetConfig.from_json(_net_config_for(Path(path), read_metadata(data)))
        net = build_qnet(config)
        load_net_bytes(net, data)
    except (OSError, ValueError, KeyError, json.JSONDecodeError) as exc:
        raise PolicyError(f"{path}: cannot load a Q-network: {exc}") from exc
    return GreedyQNet(net, config.stack, name or Path(path).stem)


def check_fits(policy: GreedyQNet, env) -> None:
    """The network must read this env's observations and choose among its actions."""
    cfg = policy.net.net_config
    shape, n = tuple(env.observation_space.shape or ()), int(env.action_space.n)
    if tuple(cfg.frame_shape) != shape or cfg.n_actions != n or cfg.vec_dim != 0:
        raise PolicyError(
            f"{policy.name}: the Q-network reads {tuple(cfg.frame_shape)} and chooses among "
            f"{cfg.n_actions} actions; {env.spec.id if env.spec else 'the env'} gives {shape} "
            f"and {n}"
        )


@dataclass(frozen=True)
class ReturnSummary:
    policy: str
    env: str
    episodes: int
    mean: float
    sd: float  # population s.d., as CleanRL and SB3 report it (np.std)
    low: float
    high: float
    mean_length: float
    returns: tuple[float, ...]


def summarize_returns(policy: str, env: str, returns: list[float], lengths: list[int]):
    r = np.asarray(returns, dtype=np.float64)
    return ReturnSummary(
        policy, env, len(r), float(r.mean()), float(r.std()), float(r.min()), float(r.max()),
        float(np.mean(lengths)), tuple(float(x) for x in r),
    )  # fmt: skip


def fly_episodes(
    policy, env_id: str, episodes: int, seed_base: int, max_steps: int | None = None
) -> ReturnSummary:
    """`episodes` greedy episodes, episode i from `reset(seed=seed_base + i)`."""
    import gymnasium as gym

    try:
        env = gym.make(env_id, **({"max_episode_steps": max_steps} if max_steps else {}))
    except Exception as exc:  # gymnasium raises several error types for unknown ids
        raise PolicyError(f"cannot make env {env_id!r}: {exc}") from None
    if not hasattr(env.action_space, "n"):
        env.close()
        raise PolicyError(f"env {env_id!r} has no Discrete action space: {env.action_space}")
    returns, lengths = [], []
    try:
        if isinstance(policy, GreedyQNet):
            check_fits(policy, env)
        for i in range(episodes):
            obs, _ = env.reset(seed=seed_base + i)
            policy.reset(obs, seed_base + i)
            ret, steps, done, first = 0.0, 0, False, True
            while not done:
                obs, reward, terminated, truncated, _ = env.step(policy.act(obs, first))
                ret, steps, first = ret + float(reward), steps + 1, False
                done = terminated or truncated
            returns.append(ret)
            lengths.append(steps)
    finally:
        env.close()
    return summarize_returns(policy.name, env_id, returns, lengths)


def markdown(rows: list[ReturnSummary], seed_base: int) -> str:
    """One table: policy, episodes, mean ± s.d. return, min, max, mean length."""
    env = rows[0].env if rows else "?"
    lines = [
        f"Greedy returns on {env} (episode i: reset(seed={seed_base} + i))",
        "",
        "| policy | episodes | return (mean ± s.d.) | min | max | mean length |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        lines.append(
            f"| {r.policy} | {r.episodes} | {r.mean:.2f} ± {r.sd:.2f} | {r.low:g} | "
            f"{r.high:g} | {r.mean_length:.1f} |"
        )
    return "\n".join(lines) + "\n"


def evaluate_any_env(
    targets: list[str],
    env_id: str,
    episodes: int,
    seed_base: int,
    out: Path,
    baselines: bool = True,
    max_steps: int | None = None,
) -> list[ReturnSummary]:
    """Fly every target (and a random policy), print the table, write results.md/json."""
    from actors.eval.targets import BEST_WEIGHTS, find_run_weights

    policies: list = []
    for t in targets:
        path = Path(t)
        if path.is_dir():
            run = path.parent.parent.name if path.name.startswith("ckpt-") else path.name
            policies.append(load_greedy(find_run_weights(path), run))
        elif path.is_file():
            label = f"{path.parent.name} best" if path.name == BEST_WEIGHTS else path.stem
            policies.append(load_greedy(path, label))
        elif t != RANDOM:
            raise PolicyError(f"{t!r} is neither {RANDOM!r}, a weights file nor a run folder")
    if baselines or RANDOM in targets:
        import gymnasium as gym

        try:
            env = gym.make(env_id)
        except Exception as exc:  # gymnasium raises several error types for unknown ids
            raise PolicyError(f"cannot make env {env_id!r}: {exc}") from None
        n = getattr(env.action_space, "n", None)
        env.close()
        if n is None:
            raise PolicyError(f"env {env_id!r} has no Discrete action space: {env.action_space}")
        policies.append(RandomPolicy(int(n)))
    rows = [fly_episodes(p, env_id, episodes, seed_base, max_steps) for p in policies]
    out.mkdir(parents=True, exist_ok=True)
    text = markdown(rows, seed_base)
    (out / "results.md").write_text(text, encoding="utf-8")
    doc = {"env": env_id, "episodes": episodes, "seed_base": seed_base,
           "rows": [asdict(r) | {"returns": list(r.returns)} for r in rows]}  # fmt: skip
    (out / "results.json").write_text(json.dumps(doc, indent=1, allow_nan=False))
    print(text, flush=True)
    print(f"wrote {out / 'results.md'}\nwrote {out / 'results.json'}", flush=True)
    return rows
