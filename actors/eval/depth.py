"""Depth for validation flights from the depth service (`oda eval --depth svc`).

The env flies in `obs_mode="rgb"`; each RGB frame goes to the depth service through the
torch-free `common.depth_client`, its metric depth is quantised exactly like the
simulator's (`common.depth_codec.quantize`) and stacked oldest→newest like the env's own
observation (`actors.frame_stack`), so the policy sees the same kind of state either way.
The time these hooks take counts as decision time (a real UAV must estimate depth before
it can decide).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from actors.frame_stack import FrameStack
from common.depth_codec import quantize


@dataclass
class ServiceDepth:
    """reset/step hooks turning RGB observations into thesis observations via `client`."""

    client: object  # common.depth_client.DepthClient (anything with .depth(rgb).depth)
    stack: FrameStack = field(default_factory=lambda: FrameStack(4))
    round_trip_ms: list[float] = field(default_factory=list)

    def _frame(self, raw: dict) -> np.ndarray:
        result = self.client.depth(raw["rgb"])
        self.round_trip_ms.append(float(getattr(result, "round_trip_ms", float("nan"))))
        return quantize(result.depth)  # [120, 160] uint8

    def reset(self, raw: dict, info: dict) -> dict:
        return {"depth": self.stack.reset(self._frame(raw)), "goal": raw["goal"]}

    def step(self, raw: dict, info: dict) -> dict:
        return {"depth": self.stack.push(self._frame(raw)), "goal": raw["goal"]}


@dataclass
class SimulatorDepthFromRgb:
    """The same hooks fed by the env's ground-truth `info["depth_m"]` in rgb mode.

    Used by the tests to check that the rgb path reproduces the depth observation exactly,
    and as the reference when comparing the service's depth against the simulator's.
    """

    stack: FrameStack = field(default_factory=lambda: FrameStack(4))

    def reset(self, raw: dict, info: dict) -> dict:
        return {"depth": self.stack.reset(quantize(info["depth_m"])), "goal": raw["goal"]}

    def step(self, raw: dict, info: dict) -> dict:
        return {"depth": self.stack.push(quantize(info["depth_m"])), "goal": raw["goal"]}
