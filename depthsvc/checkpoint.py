"""The one save/load module for depth checkpoints: safetensors plus metadata.

A model file holds the depth network's tensors and, in the safetensors header, a JSON
record of everything needed to use it correctly: architecture and width, input size,
depth range, version. A training-state file (for `--resume`) adds the pose network, the
optimiser moments and the counters. Nothing is ever unpickled.
"""

from __future__ import annotations

import json
import os
from dataclasses import asdict, dataclass, field
from pathlib import Path

import torch
from safetensors import SafetensorError
from safetensors.torch import load_file, safe_open, save_file

from common.depth_codec import DEPTH_MAX_M, DEPTH_MIN_M
from depthsvc.networks import DepthNet, DepthNetConfig, PoseNet

FORMAT = "oda-depth"
FORMAT_VERSION = 1
ARCH = "unet-bottleneck-v1"
META_KEY = "oda_depth"


class CheckpointError(ValueError):
    """A checkpoint that is missing, corrupt, or does not match what the caller expects."""


@dataclass(frozen=True)
class DepthMeta:
    """What a depth checkpoint records about itself (the safetensors header)."""

    net: DepthNetConfig = field(default_factory=DepthNetConfig)
    height: int = 120  # input size the network was trained on
    width_px: int = 160
    min_depth: float = DEPTH_MIN_M  # eq. 3.26 range, metres: the range actors quantise in
    max_depth: float = DEPTH_MAX_M
    version: str = "untrained"
    arch: str = ARCH
    extra: dict = field(default_factory=dict)  # free-form: loss weights, steps, data set


def meta_to_json(meta: DepthMeta) -> str:
    return json.dumps({"format": FORMAT, "format_version": FORMAT_VERSION, **asdict(meta)})


def meta_from_json(text: str, path: Path) -> DepthMeta:
    try:
        raw = json.loads(text)
        if raw.pop("format") != FORMAT or raw.pop("format_version") != FORMAT_VERSION:
            raise CheckpointError(
                f"{path}: not an oda depth checkpoint of version {FORMAT_VERSION}"
            )
        raw["net"] = DepthNetConfig(**raw["net"])
        return DepthMeta(**raw)
    except (KeyError, TypeError, json.JSONDecodeError) as exc:
        raise CheckpointError(f"{path}: unreadable depth metadata ({exc})") from exc


def _atomic_save(tensors: dict[str, torch.Tensor], path: Path, metadata: dict[str, str]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(path.suffix + ".tmp")
    save_file({k: v.detach().contiguous().cpu() for k, v in tensors.items()}, tmp, metadata)
    os.replace(tmp, path)


def read_meta(path: Path) -> DepthMeta:
    """The metadata of a checkpoint, without loading its tensors."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{path}: no such checkpoint file")
    try:
        with safe_open(path, framework="pt") as f:
            header = f.metadata() or {}
    except (SafetensorError, OSError) as exc:
        raise CheckpointError(f"{path}: not a readable safetensors file ({exc})") from exc
    if META_KEY not in header:
        raise CheckpointError(f"{path}: safetensors file without oda depth metadata")
    return meta_from_json(header[META_KEY], path)


def save_model(path: Path, net: DepthNet, meta: DepthMeta) -> None:
    """Write the depth network (weights + buffers) and its metadata."""
    if meta.net != net.config:
        raise CheckpointError(f"{path}: metadata says {meta.net} but the network is {net.config}")
    _atomic_save(net.state_dict(), Path(path), {META_KEY: meta_to_json(meta)})


def load_model(
    path: Path, expect_size: tuple[int, int] | None = (120, 160)
) -> tuple[DepthNet, DepthMeta]:
    """Build the network a checkpoint describes and load its weights. A checkpoint of
    another architecture, input size or with tensors that do not fit → CheckpointError
    naming the file and the mismatch."""
    path = Path(path)
    meta = read_meta(path)
    if meta.arch != ARCH:
        raise CheckpointError(f"{path}: architecture {meta.arch!r}, this code builds {ARCH!r}")
    if expect_size is not None and (meta.height, meta.width_px) != tuple(expect_size):
        raise CheckpointError(
            f"{path}: trained on {meta.height}×{meta.width_px} frames, expected "
            f"{expect_size[0]}×{expect_size[1]}"
        )
    net = DepthNet(meta.net)
    _load_into(net, _read_tensors(path), path, prefix="")
    return net.eval(), meta


POSE_KEY = "oda_pose"


def save_pose(path: Path, net: PoseNet, width: float, meta: DepthMeta) -> None:
    """Write a pose network (fig. 3.7) with its width and the depth model it trained beside."""
    header = {"width": width, "planar": net.planar, "trained_with": meta.version,
              "train": meta.extra.get("train")}  # fmt: skip
    _atomic_save(net.state_dict(), Path(path), {POSE_KEY: json.dumps(header)})


def load_pose(path: Path) -> tuple[PoseNet, dict]:
    """The pose network `save_pose` wrote, in eval mode, and its header."""
    path = Path(path)
    try:
        with safe_open(path, framework="pt") as f:
            header = json.loads((f.metadata() or {})[POSE_KEY])
    except (SafetensorError, OSError, KeyError, ValueError) as exc:
        raise CheckpointError(f"{path}: not a pose-network file of `oda depth train --pose net` ({exc})") from exc  # fmt: skip
    net = PoseNet(float(header["width"]), planar=bool(header.get("planar", False)))
    _load_into(net, _read_tensors(path), path, prefix="")
    return net.eval(), header


def _read_tensors(path: Path) -> dict[str, torch.Tensor]:
    try:
        return load_file(path)
    except (SafetensorError, OSError) as exc:
        raise CheckpointError(f"{path}: corrupt tensor data ({exc})") from exc


def _load_into(module: torch.nn.Module, tensors: dict, path: Path, prefix: str) -> None:
    own = module.state_dict()
    theirs = {k[len(prefix) :]: v for k, v in tensors.items() if k.startswith(prefix)}
    missing, unexpected = sorted(set(own) - set(theirs)), sorted(set(theirs) - set(own))
    if missing or unexpected:
        raise CheckpointError(
            f"{path}: tensors do not match the architecture "
            f"(missing {missing[:3]}, unexpected {unexpected[:3]})"
        )
    for name, value in theirs.items():
        if own[name].shape != value.shape:
            raise CheckpointError(
                f"{path}: tensor {prefix}{name} has shape {tuple(value.shape)}, "
                f"the network expects {tuple(own[name].shape)}"
            )
    module.load_state_dict(theirs)


def save_training_state(
    path: Path,
    modules: dict[str, torch.nn.Module],
    optimizer: torch.optim.Optimizer,
    meta: DepthMeta,
    counters: dict,
) -> None:
    """Everything `--resume` needs: each module's tensors under `<name>/`, Adam's moments
    under `opt/<i>/`, counters (step, epoch, rng seed) as JSON in the header."""
    tensors = {f"{n}/{k}": v for n, m in modules.items() for k, v in m.state_dict().items()}
    opt_state = optimizer.state_dict()
    for i, state in opt_state["state"].items():
        for k, v in state.items():
            tensors[f"opt/{i}/{k}"] = torch.as_tensor(v)
    header = {
        META_KEY: meta_to_json(meta),
        "counters": json.dumps(counters),
        "opt_groups": json.dumps(opt_state["param_groups"]),
    }
    _atomic_save(tensors, Path(path), header)


def load_training_state(
    path: Path, modules: dict[str, torch.nn.Module], optimizer: torch.optim.Optimizer
) -> dict:
    """Restore what `save_training_state` wrote into the given modules and optimiser;
    returns the counters."""
    path = Path(path)
    read_meta(path)
    tensors = _read_tensors(path)
    for name, module in modules.items():
        _load_into(module, tensors, path, prefix=f"{name}/")
    with safe_open(path, framework="pt") as f:
        header = f.metadata()
    state: dict[int, dict] = {}
    for key, value in tensors.items():
        if key.startswith("opt/"):
            _, i, k = key.split("/", 2)
            state.setdefault(int(i), {})[k] = value
    optimizer.load_state_dict({"state": state, "param_groups": json.loads(header["opt_groups"])})
    return json.loads(header["counters"])
