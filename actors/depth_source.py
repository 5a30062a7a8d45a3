"""Where an actor's newest frame comes from: the record it publishes and stacks.

A source turns the env's (obs, info) into `(frame, vec)`: the one new frame of this step
(uint8 inverse depth for oda/UavNav, DESIGN.md) and the vector part (the goal; [0] for
generic Gymnasium envs). The actor stacks the frames itself (actors/frame_stack.py), so
every source yields the same thing the learner rebuilds from the frame sequence.

- `gt`: the simulator's own depth (the newest frame of the env's depth stack).
- `obs`: generic Gymnasium envs: the observation itself is the frame (vector float32 or
  image uint8), no vector part.
`frames` does the same for the N envs of a vectorised actor at once (`svc`: N concurrent
queries, which the service's dynamic batcher groups into one batch).

- `svc`: the depth service (actors/svc_depth.py), imported only when asked for, so an
  actor on simulator depth never loads the depth client.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Protocol

import numpy as np

from common.depth_codec import quantize

EMPTY_VEC = np.zeros(0, dtype=np.float32)


class SourceStopped(Exception):
    """The actor was told to stop while its source was waiting for a frame (an outage)."""


class DepthSource(Protocol):
    name: str
    obs_mode: str | None  # the env's obs_mode this source needs (None: the env's default)

    def frame(self, obs: Any, info: dict) -> tuple[np.ndarray, np.ndarray]:
        """(newest frame, vec) for this step's observation."""
        ...

    def frames(self, steps: list[tuple[Any, dict]]) -> list[tuple[np.ndarray, np.ndarray]]:
        """`frame` of each (obs, info) of a vectorised actor's envs, asked together."""
        ...

    def snapshot(self) -> dict:
        """Metrics of the source (latency, errors); {} if none."""
        ...

    def close(self) -> None: ...


class GroundTruthDepth:
    """The simulator's depth: obs["depth"][-1] (or info["depth_m"] quantised in rgb mode)."""

    name = "gt"
    obs_mode = "depth"

    def frame(self, obs: Any, info: dict) -> tuple[np.ndarray, np.ndarray]:
        goal = np.asarray(obs["goal"], dtype=np.float32)
        if "depth" in obs:
            return np.asarray(obs["depth"][-1], dtype=np.uint8), goal  # [120, 160]
        return quantize(info["depth_m"]), goal

    def frames(self, steps: list[tuple[Any, dict]]) -> list[tuple[np.ndarray, np.ndarray]]:
        return [self.frame(obs, info) for obs, info in steps]

    def snapshot(self) -> dict:
        return {}

    def close(self) -> None:
        pass


class ObservationFrame:
    """Generic Gymnasium envs: the observation is the frame (uint8 image or float32 vector)."""

    name = "obs"
    obs_mode = None

    def frame(self, obs: Any, info: dict) -> tuple[np.ndarray, np.ndarray]:
        a = np.asarray(obs)
        return (a if a.dtype == np.uint8 else a.astype(np.float32)), EMPTY_VEC

    def frames(self, steps: list[tuple[Any, dict]]) -> list[tuple[np.ndarray, np.ndarray]]:
        return [self.frame(obs, info) for obs, info in steps]

    def snapshot(self) -> dict:
        return {}

    def close(self) -> None:
        pass


def _service_depth(**kwargs: Any) -> DepthSource:
    from actors.svc_depth import ServiceDepth

    return ServiceDepth(**kwargs)


SOURCES: dict[str, Callable[..., DepthSource]] = {
    "gt": lambda **_: GroundTruthDepth(),
    "obs": lambda **_: ObservationFrame(),
    "svc": _service_depth,
}


def source_names() -> list[str]:
    return sorted(SOURCES)


def make_depth_source(name: str, *, oda_env: bool, **kwargs: Any) -> DepthSource:
    """The source named `name`; generic (non-oda) envs always use the observation itself.

    kwargs (for sources that talk to other processes): session, run, actor, timeout_s,
    outage_s, stop (the actor's stop event: a waiting source raises `SourceStopped`).
    """
    if not oda_env:
        return ObservationFrame()
    if name not in SOURCES:
        raise ValueError(f"unknown depth source {name!r}: one of {', '.join(sorted(SOURCES))}")
    return SOURCES[name](**kwargs)
