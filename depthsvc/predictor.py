"""`DepthPredictor`: RGB frames in, metric depth out. What the depth service builds on.

predictor = DepthPredictor.load()            # the shipped model
depth_m = predictor.predict(frames)          # uint8 [B,120,160,3] → float32 [B,120,160]
predictor.version                            # e.g. "w0.25-weighted-s4000"
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from depthsvc.checkpoint import CheckpointError, DepthMeta, load_model
from depthsvc.inference import build_forward
from depthsvc.layers import disp_to_depth

SHIPPED_WEIGHTS = Path(__file__).resolve().parent / "weights" / "depth.safetensors"
DEFAULT_BACKEND = "eager"


class DepthPredictor:
    """A loaded depth model in inference mode; one instance per process."""

    def __init__(
        self,
        net: torch.nn.Module,
        meta: DepthMeta,
        torch_threads: int | None = 1,
        backend: str = DEFAULT_BACKEND,
    ):
        if torch_threads is not None:
            torch.set_num_threads(torch_threads)
        self.net = net.eval()
        self.meta = meta
        self.version: str = meta.version
        self.frame_shape = (meta.height, meta.width_px, 3)
        self.backend = backend
        self._finest = build_forward(self.net, backend, (meta.height, meta.width_px))

    @classmethod
    def load(
        cls,
        path: Path | str | None = None,
        torch_threads: int | None = 1,
        backend: str = DEFAULT_BACKEND,
    ):
        """Load a checkpoint (the shipped `depthsvc/weights/depth.safetensors` by default).
        `torch_threads` sets torch's intra-op threads for this process (None: leave it);
        `backend` picks the forward pass (depthsvc/inference.py)."""
        net, meta = load_model(Path(path) if path is not None else SHIPPED_WEIGHTS)
        return cls(net, meta, torch_threads, backend)

    def check_frames(self, frames: np.ndarray) -> np.ndarray:
        """Frames as uint8 [B,H,W,3]; a single [H,W,3] frame is not accepted silently."""
        frames = np.asarray(frames)
        if frames.dtype != np.uint8 or frames.ndim != 4 or frames.shape[1:] != self.frame_shape:
            raise ValueError(
                f"frames must be uint8 [B,{self.frame_shape[0]},{self.frame_shape[1]},3], "
                f"got {frames.dtype} {list(frames.shape)}"
            )
        return frames

    @torch.inference_mode()
    def predict(self, frames: np.ndarray) -> np.ndarray:
        """uint8 [B,120,160,3] RGB → float32 [B,120,160] depth in metres (eq. 3.26 range)."""
        frames = self.check_frames(frames)
        x = torch.from_numpy(frames).permute(0, 3, 1, 2).float().div_(255.0)  # [B,3,H,W]
        disp = self._finest(x)  # finest scale, [B,1,H/2,W/2]
        disp = F.interpolate(disp, size=frames.shape[1:3], mode="bilinear", align_corners=False)
        depth = disp_to_depth(disp, self.meta.min_depth, self.meta.max_depth)
        return depth[:, 0].numpy().astype(np.float32, copy=False)


__all__ = ["SHIPPED_WEIGHTS", "CheckpointError", "DepthPredictor"]
