"""Flight videos: one MP4 frame per step, written with OpenCV's VideoWriter.

Each frame shows, side by side, the camera frame at the pose where the policy decided,
the depth frame it acted on (the uint8 inverse depth, colour-mapped: bright is near),
and the top view with the path flown so far; under them, the step and the chosen action.
The depth panel is log-spaced in metres, 0.2 m (bright) to 40 m (black).
`oda sim fly --video` and `oda eval --video N` use it through `StepRecorder`, which reads
the rest from the env.

    with FlightVideo(Path("out.mp4")) as video:
        video.add(rgb, depth_code, top, "step 3 | action 2: straight on")
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from actors.sim.spec import YAW_RATES
from actors.sim.topview import TopView
from common.depth_codec import DEPTH_MAX_M, DEPTH_MIN_M, dequantize

FPS = 4  # one control step is 1 s: the video runs at 4× real time (the env's render_fps)
PANEL_H = 240  # each panel is scaled to this height (the camera's 120 rows, doubled)
TEXT_H = 28  # the caption strip under the panels
BACKGROUND = (32, 32, 32)  # BGR


def _depth_display_lut() -> np.ndarray:
    """uint8 code → display level, log-spaced in metres (255 at D_MIN, 0 at D_MAX). The code
    itself is inverse depth: everything beyond ~3 m would sit in its bottom 7 %, black."""
    metres = dequantize(np.arange(256, dtype=np.uint8))
    level = np.log(DEPTH_MAX_M / metres) / np.log(DEPTH_MAX_M / DEPTH_MIN_M)
    return np.rint(255 * np.clip(level, 0, 1)).astype(np.uint8)


DEPTH_LUT = _depth_display_lut()


class VideoError(RuntimeError):
    """The MP4 cannot be written (no codec, a path that cannot be created)."""


def action_label(action: int) -> str:
    """`action 2: straight on` / `action 0: right 45 deg/s` (the yaw rate of table 4.1;
    ASCII: OpenCV's Hershey fonts have no degree sign)."""
    rate = math.degrees(YAW_RATES[int(action)])
    side = "left" if rate > 0 else "right"
    turn = "straight on" if rate == 0 else f"{side} {abs(rate):g} deg/s"
    return f"action {int(action)}: {turn}"


class FlightVideo:
    """An MP4 under construction: `add` one step's panels, `close` (or the `with` block)
    finishes the file. Every frame has the size of the first."""

    def __init__(self, path: Path, fps: int = FPS) -> None:
        import cv2

        self._cv2 = cv2
        self.path, self.fps = Path(path), fps
        self.frames = 0
        self._writer: Any = None
        self._size: tuple[int, int] | None = None
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise VideoError(f"cannot create the folder of {self.path}: {exc}") from None

    def __enter__(self) -> FlightVideo:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    def add(self, camera_rgb: np.ndarray, depth_code: np.ndarray, top_rgb: np.ndarray, text: str):
        """One frame: camera RGB [H, W, 3], depth uint8 [H, W], top view RGB, a caption."""
        frame = self._compose(camera_rgb, depth_code, top_rgb, text)
        if self._writer is None:
            self._open(frame.shape[1], frame.shape[0])
        self._writer.write(frame)
        self.frames += 1

    def close(self) -> int:
        """Finish the file; returns the frames written (0: no file was started)."""
        if self._writer is not None:
            self._writer.release()
            self._writer = None
        return self.frames

    def _open(self, width: int, height: int) -> None:
        cv2 = self._cv2
        self._size = (width, height)
        self._writer = cv2.VideoWriter(
            str(self.path), cv2.VideoWriter_fourcc(*"mp4v"), self.fps, (width, height)
        )
        if not self._writer.isOpened():
            raise VideoError(f"OpenCV cannot write an MP4 (mp4v) to {self.path}")

    def _compose(self, rgb: np.ndarray, depth: np.ndarray, top: np.ndarray, text: str):
        cv2 = self._cv2
        panels = [
            self._scaled(cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2BGR)),
            self._scaled(cv2.applyColorMap(DEPTH_LUT[depth], cv2.COLORMAP_MAGMA)),
            self._scaled(cv2.cvtColor(np.ascontiguousarray(top), cv2.COLOR_RGB2BGR)),
        ]
        row = np.concatenate(panels, axis=1)
        width = row.shape[1] + row.shape[1] % 2  # even sizes for the MPEG-4 encoder
        frame = np.full((PANEL_H + TEXT_H, width, 3), BACKGROUND, np.uint8)
        frame[:PANEL_H, : row.shape[1]] = row
        cv2.putText(
            frame, text, (8, PANEL_H + 19), cv2.FONT_HERSHEY_SIMPLEX, 0.55, (255, 255, 255), 1,
            cv2.LINE_AA,
        )  # fmt: skip
        if self._size is not None and (frame.shape[1], frame.shape[0]) != self._size:
            frame = cv2.resize(frame, self._size, interpolation=cv2.INTER_AREA)
        return frame

    def _scaled(self, img: np.ndarray) -> np.ndarray:
        """To PANEL_H rows: INTER_AREA shrinking (the top view), nearest enlarging (the
        camera's pixels stay pixels)."""
        cv2 = self._cv2
        h, w = img.shape[:2]
        size = (max(1, round(w * PANEL_H / h)), PANEL_H)
        interp = cv2.INTER_AREA if h > PANEL_H else cv2.INTER_NEAREST
        return cv2.resize(img, size, interpolation=interp)


class StepRecorder:
    """Feeds a `FlightVideo` from a UavNav env, one call per step before the env steps:
    `record(obs, action, info)`, `obs` the observation the policy acted on (its
    `depth` stack, newest frame last) and `info` that of the pose it was taken at."""

    def __init__(self, env: Any, video: FlightVideo, caption: str = "") -> None:
        self.env = getattr(env, "unwrapped", env)
        self.video, self.caption = video, caption
        self._top = TopView()
        self.steps = 0

    def record(self, obs: dict, action: int, info: dict) -> None:
        env = self.env
        x, y, yaw = info["pose"]
        rgb, _ = env.camera.render(x, y, yaw)  # the frame at the pose of the decision
        top = self._top.draw(env.columns, env.walls, env.layout.start, env.goal, env.path)
        self.steps += 1  # frames recorded, every flight together
        parts = [self.caption, f"step {int(info.get('step', 0)) + 1}", action_label(action)]
        self.video.add(rgb, np.asarray(obs["depth"])[-1], top, " | ".join(p for p in parts if p))
