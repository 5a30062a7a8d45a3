"""Policies the evaluator flies: a trained Q-network here, the baselines in actors.sim.baselines.

Every policy has the same three methods, so the evaluator treats them alike:
- `reset(seed)` — a new flight (a random policy reseeds, so flights are reproducible);
- `act(obs) -> int` — the action for a thesis observation {"depth": [4,120,160] uint8,
  "goal": [4] float32} (and "memory": [K] float32 for a net with a map memory, which the
  flight builds: actors/map_memory.py; `memory_sectors` says how many it wants);
- `q_values(batch) -> [B, A] | None` — action values for a list of observations (what the
  temporary-goal escape ranks its candidates by); None for policies without values.

Q-networks load from safetensors plus the net config that travels with them
(`common.qnet.build_qnet`); nothing is unpickled.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from common.task import ENV_ID, FRAME_SHAPE, GOAL_DIM, N_ACTIONS, STACK

Obs = dict[str, np.ndarray]
BASELINES = ("random", "apf")  # actors.sim.baselines, by the env engineer


class Policy(Protocol):
    name: str

    def reset(self, seed: int) -> None: ...

    def act(self, obs: Obs) -> int: ...

    def q_values(self, batch: list[Obs]) -> np.ndarray | None: ...


def net_vec(obs: Obs) -> np.ndarray:
    """The Q-network's vector for an observation: the goal, then the map memory if any."""
    goal = np.asarray(obs["goal"], dtype=np.float32)
    memory = obs.get("memory")
    return goal if memory is None else np.concatenate([goal, np.asarray(memory, np.float32)])


def q_forward(net: Any, batch: list[Obs]) -> np.ndarray:
    """Q(s, ·) [B, A] for a list of observations, in one forward of a torch Q-network."""
    import torch

    frames = torch.from_numpy(np.stack([o["depth"] for o in batch]))  # [B, 4, H, W] uint8
    vecs = torch.from_numpy(np.stack([net_vec(o) for o in batch]))  # [B, 4 (+ K)]
    with torch.inference_mode():
        return net(frames, vecs).numpy()  # [B, A]


class QNetPolicy:
    """Greedy in a Q-network's values (evaluation flies with ε = 0)."""

    def __init__(self, net: Any, name: str) -> None:
        self.name = name
        self.net = net.eval()
        config = getattr(net, "net_config", None)
        self.memory_sectors = config.memory if config is not None else 0

    def reset(self, seed: int) -> None:
        pass

    def _forward(self, batch: list[Obs]) -> np.ndarray:
        return q_forward(self.net, batch)

    def act(self, obs: Obs) -> int:
        return int(np.argmax(self._forward([obs])[0]))

    def q_values(self, batch: list[Obs]) -> np.ndarray | None:
        return self._forward(batch)


class PolicyError(ValueError):
    """A policy name or weights path that cannot be used; the message names it."""


def _net_config_for(path: Path, metadata: dict[str, str]) -> dict:  # its JSON form
    """The net config of a weights file: its safetensors metadata "net", else a JSON beside it."""
    if "net" in metadata:
        return json.loads(metadata["net"])
    for candidate in (path.with_suffix(".json"), path.parent / "net.json"):
        if candidate.is_file():
            doc = json.loads(candidate.read_text())
            return doc.get("net", doc)
    raise PolicyError(
        f"{path}: no net config (no 'net' in the safetensors metadata, no "
        f"{path.with_suffix('.json').name} or net.json beside it)"
    )


UAV_INPUT = {
    "frame_shape": FRAME_SHAPE,
    "stack": STACK,
    "vec_dim": GOAL_DIM,
    "n_actions": N_ACTIONS,
}


def _check_uav_net(config, path: Path) -> None:
    """The network must read the thesis state of oda/UavNav-v0 (not another env's); a map memory widens the vector."""
    expected = {**UAV_INPUT, "vec_dim": GOAL_DIM + config.memory}  # goal (+ map memory)
    wrong = {k: getattr(config, k) for k, v in expected.items() if getattr(config, k) != v}
    if wrong:
        raise PolicyError(
            f"{path}: this Q-network was not built for {ENV_ID} ({wrong}; expected {expected})"
        )


def load_qnet_policy(path: Path, name: str | None = None) -> QNetPolicy:
    """A greedy policy from a safetensors weights file and its net config."""
    from common.net_config import NetConfig
    from common.qnet import build_qnet
    from common.weights import load_net_bytes, read_metadata

    data = Path(path).read_bytes()
    try:
        metadata = read_metadata(data)
        config = NetConfig.from_json(_net_config_for(Path(path), metadata))
        _check_uav_net(config, Path(path))
        net = build_qnet(config)
        load_net_bytes(net, data)
    except (ValueError, KeyError, json.JSONDecodeError) as exc:
        raise PolicyError(f"{path}: cannot load a Q-network: {exc}") from exc
    label = name or metadata.get("algo") or Path(path).stem
    return QNetPolicy(net, label)
