"""Fly a baseline policy for some episodes: outcome rates and a top view of the paths.

`oda sim fly` is a thin wrapper around `fly()`; tests and the benchmark call it directly.
Episode i is `reset(seed=seed + i)`, so a (scene, seed) pair names the same flights on
every machine.
"""

from __future__ import annotations

from collections.abc import Callable
from contextlib import ExitStack
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from actors.sim.baselines import make_policy
from actors.sim.env import UavNavEnv

EVENTS = ("goal", "collision", "out_of_bounds", "timeout")


@dataclass(frozen=True)
class Flight:
    seed: int
    event: str
    steps: int
    ret: float
    path: np.ndarray  # [K, 2] metres, sampled every 5 cm
    columns: np.ndarray  # [N, 3] (x, y, r) at the end of the flight
    walls: np.ndarray  # [M, 5]
    start: tuple[float, float, float]
    goal: tuple[float, float]


@dataclass
class FlightReport:
    scene: str
    policy: str
    flights: list[Flight] = field(default_factory=list)

    def rate(self, event: str) -> float:
        return sum(f.event == event for f in self.flights) / max(len(self.flights), 1)

    def mean_steps(self, event: str | None = None) -> float:
        steps = [f.steps for f in self.flights if event is None or f.event == event]
        return float(np.mean(steps)) if steps else float("nan")

    def summary(self) -> dict:
        return {
            "scene": self.scene,
            "policy": self.policy,
            "episodes": len(self.flights),
            **{f"{e}_rate": self.rate(e) for e in EVENTS},
            "mean_steps": self.mean_steps(),
            "mean_return": float(np.mean([f.ret for f in self.flights])) if self.flights else 0.0,
        }


def fly(
    scene: str = "random",
    policy: str = "apf",
    episodes: int = 20,
    seed: int = 0,
    density: float | None = None,
    scene_file: str | None = None,
    max_steps: int = 80,
    on_episode: Callable[[Flight], None] | None = None,
    video: Path | None = None,
) -> FlightReport:
    """Fly `episodes` flights of a baseline; `on_episode` is called after each (progress).
    `video`: an MP4 of every flight, one frame per step (actors/sim/video.py)."""
    env = UavNavEnv(scene=scene, density=density, scene_file=scene_file, max_steps=max_steps)
    pilot = make_policy(policy, seed, env.intrinsics)
    report = FlightReport(env.scene, policy)
    with ExitStack() as stack:
        stack.callback(env.close)
        recorder = None
        if video is not None:
            from actors.sim.video import FlightVideo, StepRecorder

            recorder = StepRecorder(env, stack.enter_context(FlightVideo(video)))
        for i in range(episodes):
            obs, info = env.reset(seed=seed + i)
            pilot.reset(seed + i)
            if recorder is not None:
                recorder.caption = f"{policy} in scene-{env.scene}, seed {seed + i}"
            ret, done = 0.0, False
            while not done:
                action = pilot.act(obs)
                if recorder is not None:
                    recorder.record(obs, action, info)
                obs, r, terminated, truncated, info = env.step(action)
                ret += r
                done = terminated or truncated
            flight = Flight(
                seed + i, info["event"], info["step"], ret, env.path, env.columns,
                env.walls, env.layout.start, env.layout.goal,
            )  # fmt: skip
            report.flights.append(flight)
            if on_episode is not None:
                on_episode(flight)
    return report


COLOURS = {
    "goal": "tab:green",
    "collision": "tab:red",
    "out_of_bounds": "tab:orange",
    "timeout": "tab:blue",
}


def plot_flights(report: FlightReport, out: Path) -> Path:
    """Top view: the first flight's obstacles, every flight's path coloured by outcome."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from actors.sim.scenes import ARENA_LENGTH_M, HALF_WIDTH_M

    fig, ax = plt.subplots(figsize=(10, 5.6))
    ax.add_patch(
        plt.Rectangle((0, -HALF_WIDTH_M), ARENA_LENGTH_M, 2 * HALF_WIDTH_M, fc="#f4f4ee", ec="k")
    )
    if report.flights:
        first = report.flights[0]
        for x, y, r in first.columns:
            ax.add_patch(plt.Circle((x, y), r, color="0.35"))
        for x0, y0, x1, y1, th in first.walls:
            ax.plot([x0, x1], [y0, y1], color="0.15", lw=max(th * 20, 2))
    for f in report.flights:
        ax.plot(f.path[:, 0], f.path[:, 1], color=COLOURS[f.event], lw=1.2, alpha=0.8)
        ax.plot(*f.start[:2], "o", color="tab:blue", ms=4)
        ax.add_patch(plt.Circle(f.goal, 1.0, fill=False, ec="tab:green", lw=1))
    for e in EVENTS:
        ax.plot([], [], color=COLOURS[e], label=f"{e} {report.rate(e):.0%}")
    ax.legend(loc="upper right", fontsize=8, ncols=4)
    ax.set(
        xlim=(-1, ARENA_LENGTH_M + 1), ylim=(-HALF_WIDTH_M - 1, HALF_WIDTH_M + 1), aspect="equal"
    )
    ax.set(xlabel="x (m)", ylabel="y (m)")
    ax.set_title(
        f"{report.policy} in scene-{report.scene}: {len(report.flights)} flights (obstacles of the first)"
    )
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return out
