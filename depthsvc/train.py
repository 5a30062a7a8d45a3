"""Self-supervised training of the depth and pose networks (thesis sec. 3.1 H, 3.2 B).

The loss of one batch (`batch_loss`) is written top to bottom: depth of the augmented
target, pose to each neighbour with the known ego-motion magnitude, warp, photometric
error, per-pixel minimum, automask, smoothness, and the multi-scale sum of eq. 3.20 with
the weights given as data (weighted or equal).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from common.depth_codec import DEPTH_MAX_M, DEPTH_MIN_M
from depthsvc import checkpoint, layers, losses, pose_search
from depthsvc.data import (
    TripletSampler,
    check_strides,
    color_augment,
    crop_columns,
    flip_batch,
    load_split,
    read_index,
    shift_principal_point,
)
from depthsvc.networks import DepthNet, DepthNetConfig, PoseNet

POSE_SOURCES = ("odometry", "straight", "net", "net-planar")
# how the pose net gives the baselines beyond one frame: the whole pose composed from the
# one-frame pose, the whole pose read from the baseline's own pair, or the turn composed
# and the direction read (the sideways drift is too small to read one frame apart)
LONG_POSES = ("compose", "pairs", "compose-turn")
# where the decoder scales' photometric error is computed: each at its own resolution
# against the frames resized to it (thesis fig. 3.6 b); each with its disparity upsampled
# to the frame's size first (Monodepth2's full-resolution multi-scale; 8× the step time
# here, bench/bench_depth_train_step.py); or only the finest so (2.3×), which scores the
# upsampled depth the predictor serves, 1–2 px edges and strips at the frame's border too
LOSS_RESOLUTIONS = ("scale", "frame", "finest-frame")


@dataclass(frozen=True)
class TrainConfig:
    """One training run; saved in the checkpoint's metadata."""

    data: str  # data set root written by `oda depth dataset`
    out: str  # run folder: depth.safetensors (model) and state.safetensors (resume)
    weights: str = "weighted"  # eq. 3.20 scale weights: "weighted" or "equal" (ablation)
    pose: str = "odometry"  # T_t→r from the UAV's odometry, or "net": fig. 3.7 with known |t|
    # ("net-planar": the same net restricted to level flight: yaw and horizontal direction;
    # "straight": no rotation and |t| straight ahead, the known speed alone: a first stage
    # whose depth a "net" run can start from, --init)
    width: float = 0.25  # network width multiplier (1.0 = the thesis)
    steps: int = 2000  # optimiser steps of `batch` triplets
    batch: int = 8  # sec. 3.2 B
    lr: float = 2e-4  # sec. 3.2 B: 2e-4 for the first 5/6 of training, then 1e-4
    lr_late: float = 1e-4
    seed: int = 0
    min_depth: float = DEPTH_MIN_M  # eq. 3.26 range: the range actors quantise in
    max_depth: float = DEPTH_MAX_M
    save_every: int = 250  # steps between resumable checkpoints
    torch_threads: int = 1
    init: str | None = None  # a fresh run starts its depth net from this model's weights
    # --pose net*: the pose net's rotation pulled towards the gyro's (the odometry's
    # rotation) with weight gyro_weight, annealed linearly to 0 over gyro_steps; after that
    # the pose is the images' alone
    gyro_weight: float = 0.0
    gyro_steps: int = 0
    # the pose net's own width (None: `width`). At 0.25 its stem has 4 channels for the two
    # stacked frames and it cannot read a turn even when supervised (bench/pose_probe.py)
    pose_width: float | None = None
    full_res: bool = False  # a fifth decoder stage at the frame's size (networks.FullResStage)
    # time baselines, in frames, of each target's references (1: the thesis's t±1; 1,2
    # adds t±2 to the per-pixel minimum, so a near surface can match at the short one and
    # a far one at the long one)
    strides: tuple[int, ...] = (1,)
    # --pose net* with strides: the longer baselines' poses composed from the neighbour's
    # at constant motion ("compose"), read by the net from their own pair ("pairs"), or
    # the rotation composed and the translation direction read ("compose-turn")
    long_poses: str = "compose"
    loss_res: str = "scale"  # LOSS_RESOLUTIONS
    # the depth net sees the target through a window this many columns narrower, at a
    # random offset, while its references stay whole: an obstacle cut by the window's edge
    # is still in the references, so the loss can say how near it is (obstacles entering
    # the frame at its edge are 40 % of the near band's error: docs/DEPTH.md)
    target_crop: int = 0
    # --pose net*: each reference's pose from the net, then its yaw and its translation
    # direction searched on the photometric error with this step's depth
    # (depthsvc/pose_search.py; one-frame references: the yaw alone). The net cannot read
    # the sideways drift (bench/pose_probe.py); a long baseline's warp can
    pose_search: str = "none"
    # the pose net's one-frame rotation pulled towards the searched one with this weight
    # (rotation_loss): the loss's own gradient vanishes at the searched pose
    search_teach: float = 0.0


def pose_width(config: TrainConfig) -> float:
    return config.width if config.pose_width is None else config.pose_width


def lr_at(config: TrainConfig, step: int) -> float:
    """25 of 30 epochs at 2e-4, the rest at 1e-4 (sec. 3.2 B), as a fraction of the steps."""
    return config.lr if step < config.steps * 25 // 30 else config.lr_late


def gyro_weight_at(config: TrainConfig, step: int) -> float:
    """The rotation target's weight at `step`: gyro_weight·(1 − step/gyro_steps), then 0."""
    if config.gyro_steps <= 0 or step >= config.gyro_steps:
        return 0.0
    return config.gyro_weight * (1 - step / config.gyro_steps)


def rotation_loss(poses: list[torch.Tensor], known: torch.Tensor) -> torch.Tensor:
    """Mean |R_net − R_gyro| over the rotation matrices' entries of every reference:
    poses [T_t→t−1, T_t→t+1, …] from the pose net, known [B,R,4,4] from the odometry. Only
    the rotation is taken: a gyro measures it, nothing on board measures the direction."""
    return torch.stack(
        [(p[:, :3, :3] - known[:, i, :3, :3]).abs().mean() for i, p in enumerate(poses)]
    ).mean()


def reference_frames(frames: torch.Tensor) -> list[torch.Tensor]:
    """frames [B,F,…] in batch order (t−1, t, t+1, t−2, t+2, …) → every frame but the
    target (index 1), in the order of the poses T_t→r."""
    return [frames[:, i] for i in range(frames.shape[1]) if i != 1]


def scale_loss(
    disp: torch.Tensor,
    frames: torch.Tensor,
    k: torch.Tensor,
    poses: list[torch.Tensor],
    depth_range: tuple[float, float],
    at_frame: bool = False,
    crop: tuple[torch.Tensor, int] | None = None,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """One decoder scale: (μ·L_p mean, L_s, mask fraction). disp [B,1,h,w] at its own
    resolution; frames [B,F(t−1,t,t+1,…),3,H,W] are resized to it (fig. 3.6 b), or, with
    `at_frame`, disp is upsampled to the frames' size for the photometric error (the
    smoothness stays at the scale's own size, as in Monodepth2); poses, one T_t→r per
    reference (every frame but the target, index 1), in frame order. With `crop`
    (offsets [B], width) the disparity is of that window of the target; the references
    are warped from whole, and the un-warped comparison of the automask is the window."""
    (h, w), (height, width) = disp.shape[-2:], frames.shape[-2:]
    target = frames[:, 1]
    others = reference_frames(frames)
    k_target = k
    if crop is not None:
        target, k_target = crop_columns(target, *crop), shift_principal_point(k, crop[0])
    small = F.interpolate(target, size=(h, w), mode="area")
    smooth = losses.smoothness(disp, small)
    if at_frame:
        (h, w), small = target.shape[-2:], target
        disp = F.interpolate(disp, size=(h, w), mode="bilinear", align_corners=False)
    ref_w = round(w * width / target.shape[-1])  # the whole references at this scale
    refs = [F.interpolate(r, size=(h, ref_w), mode="area") for r in others]
    if crop is None:
        windows = refs
    else:  # the references' own columns under the target's window, for the automask
        windows = [F.interpolate(crop_columns(r, *crop), size=(h, w), mode="area") for r in others]  # fmt: skip
    k_s = layers.scale_intrinsics(k_target, h / height, w / target.shape[-1])
    k_ref = layers.scale_intrinsics(k, h / height, ref_w / width)
    depth = layers.disp_to_depth(disp, *depth_range)
    warped = [layers.warp(r, depth, t_tr, k_s, k_ref) for r, t_tr in zip(refs, poses, strict=True)]  # fmt: skip
    reproj = losses.min_reprojection([losses.photometric_error(x, small) for x in warped])
    identity = losses.min_reprojection([losses.photometric_error(r, small) for r in windows])
    identity = identity + 1e-5 * torch.randn_like(identity)  # break exact ties (Monodepth2)
    mask = losses.automask(reproj, identity)
    return (mask * reproj).mean(), smooth, mask.mean()


def straight_poses(t_norm: torch.Tensor) -> list[torch.Tensor]:
    """T_t→r for straight, level flight at the known speed: no rotation, |t| along the
    optical axis (t_norm [B,R], references in batch order t−1, t+1, t−2, t+2, …). A point
    the camera at t sees at depth z lies at z + |t| for an earlier reference, z − |t| for
    a later one."""
    b, refs = t_norm.shape
    poses = torch.eye(4, dtype=t_norm.dtype).repeat(b, refs, 1, 1)
    sign = torch.tensor([1.0 if i % 2 == 0 else -1.0 for i in range(refs)], dtype=t_norm.dtype)
    poses[:, :, 2, 3] = t_norm * sign
    return list(poses.unbind(1))


def net_poses(
    pose_net: PoseNet,
    frames: torch.Tensor,
    t_norm: torch.Tensor,
    strides: tuple[int, ...] = (1,),
    long_poses: str = "compose",
) -> list[torch.Tensor]:
    """T_t→r for every reference from the pose network (fig. 3.7) with the known |t|
    (t_norm [B,R]; frames [B,F] in batch order t−1, t, t+1, then t−2, t+2, … for
    `strides`). Each pair is fed in time order, the later frame as target (as Monodepth2
    feeds its pose net), so the net always explains forward motion: T_t→t−k comes from
    (I_t, I_t−k), and T_t→t+k is T_t+k→t from (I_t+k, I_t) inverted. The longer
    baselines (k > 1) are read the same way (`long_poses="pairs"`), or composed from the
    neighbour's pose at constant motion, T_t→t±k ≈ (T_t→t±1)^k with |t| rescaled to the
    known one (`"compose"`): the net then only ever reads a one-frame turn, which lies
    inside the photometric loss's basin (docs/DEPTH.md). `"compose-turn"` composes the
    rotation, R_t→t±k ≈ (R_t→t±1)^k, and takes the translation direction the net reads
    from the baseline's own pair: one frame apart the flights' sideways drift is too small
    to read, even supervised (bench/pose_probe.py on frames 0.1 s apart); k frames apart
    it moves the image k times as far."""
    if long_poses not in LONG_POSES:
        raise ValueError(f"long_poses {long_poses!r}: {', '.join(LONG_POSES)}")
    target, refs, poses = frames[:, 1], reference_frames(frames), []
    for j in range(t_norm.shape[1]):
        earlier, k = j % 2 == 0, strides[j // 2]
        composed = None
        if k > 1 and long_poses != "pairs":
            one_frame = poses[0 if earlier else 1]  # T_t→t−1 or T_t→t+1
            composed = torch.linalg.matrix_power(one_frame, k)
            if long_poses == "compose":
                poses.append(layers.with_translation_norm(composed, t_norm[:, j]))
                continue
        ref = refs[j]
        # T_t→t−k from (I_t, I_t−k); for a later reference T_t+k→t from (I_t+k, I_t)
        read = layers.pose_to_matrix(pose_net(*((target, ref) if earlier else (ref, target))), t_norm[:, j])  # fmt: skip
        if composed is None:
            poses.append(read if earlier else layers.invert_pose(read))
            continue
        # compose-turn: the composed rotation R with the direction read. Later: the net
        # read [R' t'] = T_t+k→t, whose inverse with R' = Rᵀ is [R −R·t']
        rot, t = composed[:, :3, :3], read[:, :3, 3:]
        poses.append(layers.rigid(rot, t if earlier else -rot @ t))
    return poses


def searched_poses(
    disp: torch.Tensor,
    frames: torch.Tensor,
    k: torch.Tensor,
    poses: list[torch.Tensor],
    depth_range: tuple[float, float],
    kind: str,
) -> tuple[list[torch.Tensor], float]:
    """Every reference's pose turned by `pose_search.search` (TrainConfig.pose_search)
    with the finest disparity's depth (held: no gradient flows through the search); the
    one-frame references by the "turn" search alone. Also the mean |direction turn| found
    on the longer ones, degrees. frames [B,F,3,H,W] (target at index 1), poses in batch order."""
    b, refs = len(frames), reference_frames(frames)
    depth = layers.disp_to_depth(disp.detach(), *depth_range)
    out, found = list(poses), []
    for stride_kind, js in (("turn", [0, 1]), (kind, list(range(2, len(poses))))):
        if not js:
            continue
        r = len(js)  # these references searched in one batch: [R·B]
        start = torch.cat([poses[j] for j in js])
        yaw, turn = pose_search.search(
            frames[:, 1].repeat(r, 1, 1, 1), torch.cat([refs[j] for j in js]),
            depth.repeat(r, 1, 1, 1), start.detach(), k.repeat(r, 1, 1), stride_kind,
        )  # fmt: skip
        adjusted = pose_search.adjust(start, yaw, turn).split(b)
        for j, p in zip(js, adjusted, strict=True):
            out[j] = p
        if stride_kind != "turn":
            found.append(turn)
    return out, float(torch.cat(found).abs().mean()) if found else 0.0


def batch_loss(
    depth_net: DepthNet,
    pose_net: PoseNet,
    batch: dict[str, torch.Tensor],
    weights: tuple[float, ...],
    depth_range: tuple[float, float],
    rng: np.random.Generator,
    pose_source: str = "odometry",
    gyro: float = 0.0,
    strides: tuple[int, ...] = (1,),
    long_poses: str = "compose",
    loss_res: str = "scale",
    target_crop: int = 0,
    search: tuple[str, float] = ("none", 0.0),
) -> tuple[torch.Tensor, dict[str, float]]:
    batch = flip_batch(batch, rng)
    frames = batch["frames"]  # [B,3,3,H,W], t−1, t, t+1
    inputs = color_augment(frames, rng)  # the networks see augmented frames
    crop = None
    if target_crop > 0:  # TrainConfig.target_crop: a window of the target, its references whole
        offsets = torch.from_numpy(rng.integers(0, target_crop + 1, len(frames)))
        crop = (offsets, frames.shape[-1] - target_crop)
    disps = depth_net(inputs[:, 1] if crop is None else crop_columns(inputs[:, 1], *crop))
    if pose_source.startswith("net"):  # fig. 3.7: direction and rotation learnt, |t| known
        poses = net_poses(pose_net, inputs, batch["t_norm"], strides, long_poses)
    elif pose_source == "straight":  # the known speed alone: straight ahead, no turn
        poses = straight_poses(batch["t_norm"])
    else:  # the UAV's odometry gives the whole relative motion (no depth ground truth)
        poses = list(batch["T_known"].unbind(1))  # one per reference
    stats, net_one_frame = {}, poses[:2]
    searching = search[0] != "none" and pose_source.startswith("net")
    if searching:
        poses, stats["search_turn_deg"] = searched_poses(disps[-1], frames, batch["K"], poses, depth_range, search[0])  # fmt: skip
    finest = len(disps) - 1
    at_frame = [loss_res == "frame" or (loss_res == "finest-frame" and i == finest) for i in range(len(disps))]  # fmt: skip
    per_scale = [
        scale_loss(d, frames, batch["K"], poses, depth_range, f, crop)
        for d, f in zip(disps, at_frame, strict=True)
    ]
    total = losses.multiscale_total([p[0] for p in per_scale], [p[1] for p in per_scale], weights)
    stats.update(loss=float(total.detach()), mask=float(per_scale[-1][2]))
    if gyro > 0 and pose_source.startswith("net"):  # the warm-up (TrainConfig.gyro_weight)
        rot = rotation_loss(poses, batch["T_known"])
        total = total + gyro * rot
        stats["rotation"] = float(rot.detach())
    if searching and search[1] > 0:
        searched = torch.stack([p.detach() for p in poses[:2]], 1)  # T_t→t−1, T_t→t+1
        taught = rotation_loss(net_one_frame, searched)
        total = total + search[1] * taught
        stats["search_teach"] = float(taught.detach())
    return total, stats


def build(config: TrainConfig) -> tuple[DepthNet, PoseNet, torch.optim.Optimizer]:
    torch.manual_seed(config.seed)
    depth_net = DepthNet(DepthNetConfig(width=config.width, full_res=config.full_res))
    # start at ≈5 m, not the 0.4 m a 0.5 sigmoid gives (a fifth stage's correction starts at 0)
    for head in depth_net.disp_heads:
        torch.nn.init.constant_(head.bias, -3.3)
    pose_net = PoseNet(pose_width(config), planar=config.pose == "net-planar")
    params = list(depth_net.parameters()) + list(pose_net.parameters())
    return depth_net, pose_net, torch.optim.Adam(params, lr=config.lr)


def load_init(depth_net: DepthNet, path: Path) -> None:
    """The depth net's weights from the model at `path`, which must have the same network;
    or the same without the full-resolution stage, which then starts fresh (at 0)."""
    start, meta = checkpoint.load_model(path)
    grows = meta.net == replace(depth_net.config, full_res=False) and depth_net.config.full_res
    if meta.net != depth_net.config and not grows:
        raise checkpoint.CheckpointError(f"{path}: its network {meta.net} is not this run's {depth_net.config} (give the same --width; --full-res grows a four-stage model, it does not shrink a five-stage one)")  # fmt: skip
    missing, unexpected = depth_net.load_state_dict(start.state_dict(), strict=not grows)
    if unexpected or any(not k.startswith("full_res.") for k in missing):
        raise checkpoint.CheckpointError(f"{path}: tensors do not fit ({missing or unexpected})")


def model_meta(config: TrainConfig, net: DepthNet, step: int, data_index: dict):
    return checkpoint.DepthMeta(
        net=net.config,
        height=int(data_index["height"]),
        width_px=int(data_index["width"]),
        min_depth=config.min_depth,
        max_depth=config.max_depth,
        version=f"w{config.width:g}-{config.weights}-s{step}",
        extra={"train": asdict(config), "step": step, "dataset": data_index.get("summary", {})},
    )


def train(
    config: TrainConfig, on_step: Callable[[int, dict], None] | None = None, resume: bool = True
) -> Path:
    """Train (resuming from `<out>/state.safetensors` if present); returns the model path."""
    if config.weights not in losses.SCALE_WEIGHTINGS:
        raise ValueError(
            f"weights {config.weights!r}: choose one of {', '.join(losses.SCALE_WEIGHTINGS)}"
        )
    if config.pose not in POSE_SOURCES:
        raise ValueError(f"pose {config.pose!r}: choose one of {', '.join(POSE_SOURCES)}")
    check_strides(config.strides)
    if config.long_poses not in LONG_POSES:
        raise ValueError(f"long_poses {config.long_poses!r}: {', '.join(LONG_POSES)}")
    if config.loss_res not in LOSS_RESOLUTIONS:
        raise ValueError(f"loss_res {config.loss_res!r}: {', '.join(LOSS_RESOLUTIONS)}")
    if config.pose_search != "none" and config.pose_search not in pose_search.SEARCHES:
        raise ValueError(f"pose_search {config.pose_search!r}: none, {', '.join(pose_search.SEARCHES)}")  # fmt: skip
    if config.pose_search != "none" and (not config.pose.startswith("net") or config.target_crop):
        raise ValueError("pose_search needs --pose net or net-planar, and no --target-crop")
    if config.search_teach < 0 or (config.search_teach > 0 and config.pose_search == "none"):
        raise ValueError("search_teach must be ≥ 0, and needs a pose_search")
    if config.gyro_weight < 0 or config.gyro_steps < 0:
        raise ValueError("gyro_weight and gyro_steps must be ≥ 0")
    torch.set_num_threads(config.torch_threads)
    out = Path(config.out)
    index = read_index(Path(config.data))
    if not 0 <= config.target_crop < int(index["width"]) // 2:
        raise ValueError(f"target_crop {config.target_crop}: from 0 to under half the frame's width ({index['width']} px)")  # fmt: skip
    depth_net, pose_net, opt = build(config)
    modules = {"depth": depth_net, "pose": pose_net}
    state_path, model_path = out / "state.safetensors", out / "depth.safetensors"
    step = 0
    if resume and state_path.is_file():
        saved = checkpoint.read_meta(state_path).net
        if saved != depth_net.config:
            raise checkpoint.CheckpointError(f"{state_path}: it trains {saved}, this run asks for {depth_net.config} (give the same --width and --full-res, or --restart)")  # fmt: skip
        step = int(checkpoint.load_training_state(state_path, modules, opt)["step"])
    elif config.init:  # fine-tuning: the depth net from a model, the pose net and Adam fresh
        load_init(depth_net, Path(config.init))
    sampler = TripletSampler(load_split(Path(config.data), "train"), config.seed + step, config.strides)  # fmt: skip
    rng = np.random.default_rng(config.seed + 7919 + step)
    weights = losses.scale_weights(config.weights, depth_net.scales)
    depth_range = (config.min_depth, config.max_depth)
    depth_net.train()
    pose_net.train()
    while step < config.steps:
        for group in opt.param_groups:
            group["lr"] = lr_at(config, step)
        t0 = time.perf_counter()
        loss, stats = batch_loss(
            depth_net, pose_net, sampler.batch(config.batch), weights, depth_range, rng,
            config.pose, gyro_weight_at(config, step), config.strides, config.long_poses,
            config.loss_res, config.target_crop, (config.pose_search, config.search_teach),
        )  # fmt: skip
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        step += 1
        stats["step_s"] = time.perf_counter() - t0
        if step % config.save_every == 0 or step == config.steps:
            meta = model_meta(config, depth_net, step, index)
            checkpoint.save_training_state(state_path, modules, opt, meta, {"step": step})
            checkpoint.save_model(model_path, depth_net, meta)
            if config.pose.startswith("net"):  # the learnt pose beside the depth, for pose-eval
                checkpoint.save_pose(out / "pose.safetensors", pose_net, pose_width(config), meta)
        if on_step is not None:
            on_step(step, stats)
    return model_path


def with_overrides(config: TrainConfig, **kw) -> TrainConfig:
    return replace(config, **{k: v for k, v in kw.items() if v is not None})
