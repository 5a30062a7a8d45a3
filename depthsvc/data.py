"""The depth data set on disk, and the augmentations of thesis sec. 3.2 B.

Layout (written by `oda depth dataset`, documented in docs/DEPTH.md; no pickle anywhere):

    <root>/dataset.json                       {"format": "oda-depth-dataset", "version": 1,
                                               "height", "width", "splits": {split: [dir]}}
    <root>/<split>/<scene>/meta.json          {"K": 3×3, "n_frames", "scene_seed", ...}
    <root>/<split>/<scene>/frames.npz         rgb uint8 [N,H,W,3]; poses float32 [N,4,4]
                                              (camera→world, OpenCV axes: x right, y down,
                                              z forward); depth float32 [N,H,W] metres
                                              (val/test only: training never sees it)

A training sample is a triplet (t−1, t, t+1) of consecutive frames of one scene.
"""

from __future__ import annotations

import json
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

DATASET_FORMAT = "oda-depth-dataset"
DATASET_VERSION = 1


class DatasetError(ValueError):
    """A data set that is missing, corrupt or of the wrong shape; the message names the file."""


@dataclass(frozen=True)
class Scene:
    """One rendered flight: frames with their poses, intrinsics and (eval splits) GT depth."""

    name: str
    rgb: np.ndarray  # uint8 [N,H,W,3]
    poses: np.ndarray  # float32 [N,4,4] camera→world
    k: np.ndarray  # float32 [3,3]
    depth: np.ndarray | None  # float32 [N,H,W] metres, or None (train split)
    width: np.ndarray | None = None  # float32 [N,H,W] obstacle width, m (0: none); eval only
    kind: str = ""  # the scene type it was drawn from (meta.json "scene")


def read_index(root: Path) -> dict:
    path = Path(root) / "dataset.json"
    if not path.is_file():
        raise DatasetError(f"{path}: missing (is {root} an `oda depth dataset` output?)")
    try:
        index = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise DatasetError(f"{path}: not valid JSON ({exc})") from exc
    if index.get("format") != DATASET_FORMAT or index.get("version") != DATASET_VERSION:
        raise DatasetError(f"{path}: not an {DATASET_FORMAT} v{DATASET_VERSION} index")
    return index


def load_scene(scene_dir: Path, shape: tuple[int, int], need_depth: bool) -> Scene:
    """Read one scene directory and check every array's dtype and shape."""
    meta_path, npz_path = scene_dir / "meta.json", scene_dir / "frames.npz"
    for p in (meta_path, npz_path):
        if not p.is_file():
            raise DatasetError(f"{p}: missing")
    try:
        meta = json.loads(meta_path.read_text())
        with np.load(npz_path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except (json.JSONDecodeError, UnicodeDecodeError, zipfile.BadZipFile, OSError, ValueError) as e:
        raise DatasetError(f"{scene_dir}: corrupt file ({e})") from e
    h, w = shape
    n = int(meta.get("n_frames", -1))
    expect = {"rgb": ((n, h, w, 3), np.uint8), "poses": ((n, 4, 4), np.float32)}
    if need_depth:
        expect["depth"] = ((n, h, w), np.float32)
    for key, (shp, dtype) in expect.items():
        arr = arrays.get(key)
        if arr is None:
            raise DatasetError(f"{npz_path}: array {key!r} missing")
        if arr.shape != shp or arr.dtype != dtype:
            raise DatasetError(
                f"{npz_path}: {key} is {arr.dtype} {list(arr.shape)}, expected {np.dtype(dtype)} {list(shp)}"
            )
    k = np.asarray(meta.get("K"), dtype=np.float32)
    if k.shape != (3, 3):
        raise DatasetError(f"{meta_path}: K must be 3×3, got {list(k.shape)}")
    width = arrays.get("width")  # data sets rendered before obstacle widths have none
    if width is not None and (width.shape != (n, h, w) or width.dtype != np.float32):
        raise DatasetError(f"{npz_path}: width is {width.dtype} {list(width.shape)}, expected float32 {[n, h, w]}")  # fmt: skip
    kind = str(meta.get("scene", ""))
    return Scene(
        scene_dir.name, arrays["rgb"], arrays["poses"], k, arrays.get("depth"), width, kind
    )


def load_split(root: Path, split: str, need_depth: bool = False) -> list[Scene]:
    index = read_index(root)
    dirs = index.get("splits", {}).get(split)
    if not dirs:
        raise DatasetError(f"{Path(root) / 'dataset.json'}: split {split!r} is empty or missing")
    shape = (int(index["height"]), int(index["width"]))
    return [load_scene(Path(root) / d, shape, need_depth) for d in dirs]


def relative_pose(poses: np.ndarray, t: int, r: int) -> np.ndarray:
    """T_t→r = inv(T_r→world) · T_t→world: maps target-camera points into the reference camera."""
    return (np.linalg.inv(poses[r].astype(np.float64)) @ poses[t]).astype(np.float32)


def check_strides(strides: tuple[int, ...]) -> None:
    """ValueError unless `strides` (reference baselines in frames) increase from 1."""
    if not strides or strides[0] != 1 or list(strides) != sorted(set(strides)):
        raise ValueError(f"strides {','.join(map(str, strides))}: increasing, starting at 1, e.g. 1,2")  # fmt: skip


class TripletSampler:
    """Random (t−1, t, t+1) triplets from a list of scenes, as torch batches. With
    `strides` (1, 2, …) each target also gets the frames 2, … apart, appended after the
    triplet: references at several time baselines, one minimum reprojection over all."""

    def __init__(self, scenes: list[Scene], seed: int, strides: tuple[int, ...] = (1,)) -> None:
        check_strides(strides)
        self.scenes, self.strides = scenes, tuple(strides)
        reach = self.strides[-1]
        self.items = [
            (s, t) for s, sc in enumerate(scenes) for t in range(reach, len(sc.rgb) - reach)
        ]
        if not self.items:
            raise DatasetError(f"no scene has {2 * reach + 1} consecutive frames to form a training sample")  # fmt: skip
        self.rng = np.random.default_rng(seed)

    def __len__(self) -> int:
        return len(self.items)

    def references(self, t: int) -> list[int]:
        """The reference frames of target t, in batch order: t−1, t+1, then t∓2, … ."""
        return [r for k in self.strides for r in (t - k, t + k)]

    def batch(self, size: int, indices: np.ndarray | None = None) -> dict[str, torch.Tensor]:
        """frames [B,F,3,H,W] float in [0,1] (order t−1, t, t+1, then t−2, t+2, … with more
        strides); K [B,3,3]; t_norm [B,F−1] (|translation| from t to each reference, the
        known ego-motion); T_known [B,F−1,4,4] (the recorded flight's T_t→r for each
        reference r, in reference order: the UAV's odometry)."""
        if indices is None:
            indices = self.rng.integers(0, len(self.items), size)
        frames, ks, norms, poses = [], [], [], []
        for i in indices:
            s, t = self.items[int(i)]
            sc = self.scenes[s]
            refs = self.references(t)
            frames.append(sc.rgb[[refs[0], t, *refs[1:]]])
            ks.append(sc.k)
            rel = [relative_pose(sc.poses, t, r) for r in refs]
            poses.append(np.stack(rel))
            norms.append([np.linalg.norm(p[:3, 3]) for p in rel])
        x = torch.from_numpy(np.stack(frames)).permute(0, 1, 4, 2, 3).float().contiguous() / 255.0
        return {
            "frames": x,
            "K": torch.from_numpy(np.stack(ks)),
            "t_norm": torch.tensor(np.array(norms, dtype=np.float32)),
            "T_known": torch.from_numpy(np.stack(poses)),
        }


def flip_batch(batch: dict[str, torch.Tensor], rng: np.random.Generator, p: float = 0.5):
    """Horizontal flip with probability p per sample (sec. 3.2 B); the principal point is
    mirrored with it so the geometry stays consistent."""
    flip = torch.from_numpy(rng.random(len(batch["frames"])) < p)
    frames = batch["frames"].clone()
    frames[flip] = frames[flip].flip(-1)
    k = batch["K"].clone()
    w = frames.shape[-1]
    k[flip, 0, 2] = (w - 1) - k[flip, 0, 2]
    mirror = torch.diag(torch.tensor([-1.0, 1.0, 1.0, 1.0]))  # x → −x in camera axes
    poses = batch["T_known"].clone()
    poses[flip] = mirror @ poses[flip] @ mirror  # the mirrored world's relative motion
    return {**batch, "frames": frames, "K": k, "T_known": poses}


def crop_columns(images: torch.Tensor, offsets: torch.Tensor, width: int) -> torch.Tensor:
    """Columns offsets[i] … offsets[i] + width − 1 of each sample's images [B,…,W]."""
    return torch.stack([x[..., int(o) : int(o) + width] for x, o in zip(images, offsets, strict=True)])  # fmt: skip


def shift_principal_point(k: torch.Tensor, offsets: torch.Tensor) -> torch.Tensor:
    """K [B,3,3] of the same camera seen through a crop starting `offsets` [B] columns in."""
    out = k.clone()
    out[:, 0, 2] -= offsets.to(k.dtype)
    return out


def color_augment(frames: torch.Tensor, rng: np.random.Generator) -> torch.Tensor:
    """Sec. 3.2 B, one draw per sample applied alike to all its frames [B,F,3,H,W]:
    gamma ∈ [0.8, 1.2] (p 0.5), brightness ∈ [0.5, 2.0] (p 0.5), RGB channels scaled by
    factors ∈ [0.8, 1.2] (p 0.5). Only the networks' inputs are augmented; the losses
    compare the original frames."""
    b = len(frames)

    def draw(lo: float, hi: float, shape: tuple[int, ...]) -> torch.Tensor:
        on = rng.random((b, 1)) < 0.5
        vals = np.where(on, rng.uniform(lo, hi, (b, shape[0])), 1.0).astype(np.float32)
        return torch.from_numpy(vals).view(b, 1, shape[0], 1, 1)

    gamma, bright, rgb = draw(0.8, 1.2, (1,)), draw(0.5, 2.0, (1,)), draw(0.8, 1.2, (3,))
    return (frames.clamp_min(1e-6) ** gamma * bright * rgb).clamp(0, 1)
