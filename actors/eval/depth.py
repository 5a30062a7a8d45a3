"""Depth for validation flights: reset/step hooks over an actor's depth source.

`oda eval --depth svc` flies the env in `obs_mode="rgb"` and asks the depth service for
every frame through the same source the actors train with (actors/svc_depth.py); the
simulator's depth in rgb mode is `GroundTruthDepth`. Either way the newest frame is
stacked oldest→newest like the env's own observation (actors/frame_stack.py), so the
policy sees the same kind of state. The time these hooks take counts as decision time (a
real UAV must estimate depth before it can decide).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from actors.depth_source import DepthSource, GroundTruthDepth
from actors.frame_stack import FrameStack
from actors.sim.spec import STACK


@dataclass
class StackedDepth:
    """Hooks turning raw observations into thesis observations {"depth", "goal"}."""

    source: DepthSource
    stack: FrameStack = field(default_factory=lambda: FrameStack(STACK))

    def reset(self, raw: dict, info: dict) -> dict:
        frame, goal = self.source.frame(raw, info)
        return {"depth": self.stack.reset(frame), "goal": goal}  # depth [STACK, 120, 160]

    def step(self, raw: dict, info: dict) -> dict:
        frame, goal = self.source.frame(raw, info)
        return {"depth": self.stack.push(frame), "goal": goal}


def simulator_depth_from_rgb() -> StackedDepth:
    """The hooks fed by the env's ground-truth `info["depth_m"]` in rgb mode: what the
    tests check the rgb path against, and the reference for the service's depth."""
    return StackedDepth(GroundTruthDepth())
