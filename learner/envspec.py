"""What the learner needs to know about an env: the net config (frame shape and dtype,
stack depth, goal-vector size, action count), without running the env's simulator.

`oda/UavNav-v0` is fixed by the team contract (4 stacked 120×160 uint8 depth frames + a
4-d goal, 5 actions), so the learner never imports PyBullet. Any other Gymnasium id is
made once to read its spaces: a Discrete action space and a Box observation (a uint8
image H×W or H×W×C, or a float vector), whose frames are the observation itself.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

from common.net_config import NetConfig, generic_net_config, uav_net_config
from common.task import ENV_ID

ODA_ENV = ENV_ID  # common/task.py


class EnvSpecError(ValueError):
    """An env the learner cannot train on; the message names it and why."""


def net_config_for_env(
    env_id: str, dueling: bool = False, stack: int | None = None, hidden: int | None = None
) -> NetConfig:
    """The Q-network config for `env_id` (stack: STACK for the UAV env, else 1 by default)."""
    if env_id == ODA_ENV:
        cfg = uav_net_config(dueling=dueling, **({"hidden": hidden} if hidden else {}))
        return cfg if stack is None else replace(cfg, stack=stack)
    obs_space, n_actions = _read_spaces(env_id)
    dtype = "uint8" if str(obs_space.dtype) == "uint8" else "float32"
    return generic_net_config(
        tuple(int(d) for d in obs_space.shape),
        dtype,
        n_actions=n_actions,
        stack=stack or 1,
        dueling=dueling,
        **({"hidden": hidden} if hidden else {}),
    )


def _read_spaces(env_id: str) -> tuple[Any, int]:
    import gymnasium as gym

    try:
        env = gym.make(env_id)
    except Exception as exc:  # gymnasium raises several error types for unknown ids
        raise EnvSpecError(f"cannot make env {env_id!r}: {exc}") from None
    try:
        obs, act = env.observation_space, env.action_space
    finally:
        env.close()
    if not isinstance(act, gym.spaces.Discrete):
        raise EnvSpecError(f"env {env_id!r}: action space {act} is not Discrete")
    if not isinstance(obs, gym.spaces.Box) or len(obs.shape) not in (1, 2, 3):
        raise EnvSpecError(f"env {env_id!r}: observation space {obs} is not a Box image or vector")
    return obs, int(act.n)
