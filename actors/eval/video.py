"""`oda eval --video N`: an MP4 of each cell's first N flights (actors/sim/video.py).

Files go to `<out>/videos/<cell>-<i>.mp4`, the cell named as in the progress line (scene,
policy, escape, density), flight i flying seed `seed_base + i` like every other policy's
flight i, so two policies' videos of the same i show the same layout.
"""

from __future__ import annotations

import re
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from actors.eval.flights import Recorder, StepHook


class EvalVideos:
    """Hands each cell a `Recorder` that films its first `flights` flights."""

    def __init__(self, out_dir: Path, flights: int) -> None:
        if flights < 0:
            raise ValueError(f"video flights must be ≥ 0, got {flights}")
        self.out_dir, self.flights = Path(out_dir), flights
        self.written: list[Path] = []

    def for_cell(self, label: str) -> Recorder:
        stem = re.sub(r"[^A-Za-z0-9.+-]+", "_", label).strip("_")

        @contextmanager
        def record(i: int, env) -> Iterator[StepHook | None]:
            if i >= self.flights:
                yield None
                return
            from actors.sim.video import FlightVideo, StepRecorder

            path = self.out_dir / f"{stem}-{i}.mp4"
            with FlightVideo(path) as video:
                yield StepRecorder(env, video, caption=f"{label}, flight {i}").record
            self.written.append(path)

        return record
