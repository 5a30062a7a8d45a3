"""What a user would try before learning: a random policy and a reactive potential field.

Both act on the thesis observation only ({"depth": uint8 [4,120,160], "goal": [v, ω, d, θ]}),
never on the simulator's state, and share the evaluator's policy interface
(`name`, `reset(seed)`, `act(obs) -> int`, `q_values(batch) -> None`).

The artificial potential field (APF) reads the newest depth frame: each image column above
the horizon gives the range r and bearing φ of the nearest surface it sees; every surface
closer than `influence_m` pushes the UAV away with strength (1/r − 1/R₀)/r² (Khatib's
repulsive potential), the goal pulls with a unit force along θ. The action is the yaw rate
that turns the heading closest to the resulting force within one control period.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from common.depth_codec import dequantize

YAW_RATES = (-math.pi / 4, -math.pi / 8, 0.0, math.pi / 8, math.pi / 4)  # table 4.1
DT_S = 1.0  # the env's control period (actors.sim.env.DT_S; kept torch- and pybullet-free here)
POLICIES = ("random", "apf")


class RandomPolicy:
    """Uniform over the five actions; reseeded per flight so flights are reproducible."""

    name = "random"

    def __init__(self, seed: int = 0, n_actions: int = len(YAW_RATES)):
        self.n_actions = n_actions
        self._rng = np.random.default_rng(seed)

    def reset(self, seed: int) -> None:
        self._rng = np.random.default_rng(seed)

    def act(self, obs: dict) -> int:
        return int(self._rng.integers(self.n_actions))

    def q_values(self, batch: list[dict]) -> None:
        return None


@dataclass(frozen=True)
class ApfConfig:
    influence_m: float = 4.0  # R₀: surfaces farther than this do not push
    repulsion: float = 6.0  # gain of the repulsive force relative to the unit goal pull
    # The ten image rows just above the horizon (row 59): every obstacle crosses them and the
    # floor does not. Higher rows add nothing on simulator depth (a vertical surface has the
    # same depth in every row) but hold the sky, which the close-approach depth model reads
    # at 1–3 m in the top rows (docs/DEPTH.md): rows 20–60 made APF collide in every flight.
    rows: tuple[int, int] = (50, 60)
    fx: float = 103.923  # camera focal length in pixels (actors.sim.camera.intrinsics)
    cx: float = 80.0


class ApfPolicy:
    """Artificial potential field on the newest depth frame and the goal bearing."""

    name = "apf"

    def __init__(self, config: ApfConfig = ApfConfig(), intrinsics: np.ndarray | None = None):
        if intrinsics is not None:
            k = np.asarray(intrinsics, float)
            config = ApfConfig(config.influence_m, config.repulsion, config.rows, k[0, 0], k[0, 2])
        self.config = config
        self._width: int | None = None

    def reset(self, seed: int) -> None:
        pass  # stateless: the field depends on the current observation only

    def q_values(self, batch: list[dict]) -> None:
        return None

    def _bearings(self, width: int) -> tuple[np.ndarray, np.ndarray]:
        """Bearing φ of each image column (positive = left) and 1/cos φ. [W], [W]"""
        if self._width != width:
            u = np.arange(width, dtype=np.float64)
            self._phi = np.arctan2(self.config.cx - u, self.config.fx)
            self._sec = 1.0 / np.cos(self._phi)
            self._width = width
        return self._phi, self._sec

    def force(self, obs: dict) -> np.ndarray:
        """Total force (x forward, y left) in the UAV frame. [2]"""
        cfg = self.config
        r0, r1 = cfg.rows
        near = obs["depth"][-1][r0:r1].max(axis=0)  # largest inverse depth = nearest, [W]
        phi, sec = self._bearings(near.shape[0])
        rng = dequantize(near).astype(np.float64) * sec  # horizontal range per column [W]
        push = np.where(rng < cfg.influence_m, (1.0 / rng - 1.0 / cfg.influence_m) / rng**2, 0.0)
        push *= cfg.repulsion / near.shape[0] * 10.0  # per-column share of the gain
        theta = float(obs["goal"][3])
        fx = math.cos(theta) - float(np.sum(push * np.cos(phi)))
        fy = math.sin(theta) - float(np.sum(push * np.sin(phi)))
        return np.array([fx, fy])

    def act(self, obs: dict) -> int:
        fx, fy = self.force(obs)
        wanted = math.atan2(fy, fx)  # heading change the field asks for
        turns = np.array(YAW_RATES) * DT_S
        return int(np.argmin(np.abs(turns - wanted)))


def make_policy(name: str, seed: int = 0, intrinsics: np.ndarray | None = None):
    """A baseline by name; an unknown name is an error that names it."""
    if name == "random":
        return RandomPolicy(seed)
    if name == "apf":
        return ApfPolicy(intrinsics=intrinsics)
    raise ValueError(f"unknown policy {name!r}; choose one of {', '.join(POLICIES)}")
