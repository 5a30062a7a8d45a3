"""How wide is the photometric loss's basin in the yaw? Why the pose network (fig. 3.7) does
not learn the turn from the images (issue 22 part 1, docs/DEPTH.md "Learnt pose").

Takes training triplets, the shipped depth model's depth of the middle frame, and warps the
previous frame into it (eq. 3.1) with the flight's true relative pose T_t→t−1, then with
that pose turned by ±δ in yaw, and with its rotation inverted. Prints the mean photometric
error (eq. 3.18) of the turning and of the straight pairs beside the identity (no warp),
which is what the automask (eq. 3.10) compares against. A pose net can only follow the
loss's gradient to the true yaw from inside the basin around it. `--perturb direction`
turns only the translation, the rotation kept true: the basin a search of the sideways
drift works in (depthsvc/pose_search.py). One thread.

    .venv/bin/python bench/photometric_basin.py --data data/depth --out docs/depth/pose-width/basin.json
    .venv/bin/python bench/photometric_basin.py --data data/depth-dt01 --perturb direction --gap 4 \\
        --model runs/depth/odo-strides-from-straight/depth.safetensors --out docs/depth/pose-search/basin_direction_gap4.json
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

OFFSETS_DEG = (-20, -10, -5, -2, -1, 0, 1, 2, 5, 10, 20)
TURNING_DEG = 5.0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=Path("data/depth"))
    ap.add_argument("--model", type=Path, default=ROOT / "depthsvc/weights/depth.safetensors")
    ap.add_argument("--triplets", type=int, default=64)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument(
        "--downscale",
        type=int,
        default=1,
        help="warp at 1/N resolution (8: the coarsest loss scale)",
    )
    ap.add_argument("--perturb", choices=("yaw", "direction"), default="yaw",
                    help="what the offsets turn: the whole pose about the vertical axis, or only "
                    "its translation's direction (the rotation kept true)")  # fmt: skip
    ap.add_argument("--gap", type=int, default=1, help="frames between target and reference")
    ap.add_argument("--out", type=Path, help="results JSON")
    args = ap.parse_args()
    import torch
    import torch.nn.functional as F

    from depthsvc import checkpoint, layers, losses
    from depthsvc.data import TripletSampler, load_split
    from depthsvc.evaluate import yaw_deg

    torch.set_num_threads(1)
    net, meta = checkpoint.load_model(args.model)
    strides = (1,) if args.gap == 1 else (1, args.gap)
    batch = TripletSampler(load_split(args.data, "train"), args.seed, strides).batch(args.triplets)
    # the reference t−gap: frames t−1, t, t+1 (, t−gap, t+gap); poses t−1, t+1 (, t−gap, t+gap)
    frame_i, pose_i = (0, 0) if args.gap == 1 else (3, 2)
    target, ref = batch["frames"][:, 1], batch["frames"][:, frame_i]
    t_known = batch["T_known"][:, pose_i]
    with torch.no_grad():
        disp = net(target)[-1]  # the finest scale, upsampled to the frame as eq. 3.1 needs
        depth = F.interpolate(
            layers.disp_to_depth(disp, meta.min_depth, meta.max_depth),
            size=target.shape[-2:],
            mode="bilinear",
        )
    k = batch["K"]
    if args.downscale > 1:  # as depthsvc/train.py scale_loss resizes for a coarser scale
        size = (target.shape[-2] // args.downscale, target.shape[-1] // args.downscale)
        target, ref = (F.interpolate(x, size=size, mode="area") for x in (target, ref))
        depth = F.interpolate(depth, size=size, mode="bilinear")
        k = layers.scale_intrinsics(k, 1 / args.downscale, 1 / args.downscale)
    yaw = torch.from_numpy(yaw_deg(t_known[:, :3, :3].numpy()))
    turning = yaw.abs() >= TURNING_DEG

    def error(pose: torch.Tensor | None) -> dict[str, float]:
        warped = ref if pose is None else layers.warp(ref, depth, pose, k)
        with torch.no_grad():
            e = losses.photometric_error(warped, target).mean(dim=(1, 2, 3))
        return {"turning": float(e[turning].mean()), "straight": float(e[~turning].mean())}

    def turned(deg: float) -> torch.Tensor:
        c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
        yaw_m = torch.tensor([[c, 0, s, 0], [0, 1, 0, 0], [-s, 0, c, 0], [0, 0, 0, 1.0]])
        if args.perturb == "yaw":
            return yaw_m @ t_known
        out = t_known.clone()  # the translation alone turned: the same length, another direction
        out[:, :3, 3] = (yaw_m[:3, :3] @ t_known[:, :3, 3:]).squeeze(-1)
        return out

    inverted = t_known.clone()
    inverted[:, :3, :3] = t_known[:, :3, :3].transpose(1, 2)
    result = {
        "triplets": args.triplets,
        "downscale": args.downscale,
        "perturb": args.perturb,
        "gap": args.gap,
        "turning_pairs": int(turning.sum()),
        "turning_yaw_deg_mean": float(yaw[turning].abs().mean()),
        "offsets": {f"{d:+d}": error(turned(d)) for d in OFFSETS_DEG},
        "rotation_inverted": error(inverted),
        "identity": error(None),
    }
    print(f"{result['turning_pairs']} turning pairs of {args.triplets} (mean |yaw| "
          f"{result['turning_yaw_deg_mean']:.1f}°); photometric error, turning / straight:")  # fmt: skip
    for name, e in [*result["offsets"].items(), ("inverted", result["rotation_inverted"]),
                    ("identity", result["identity"])]:  # fmt: skip
        print(f"  {name:>8}: {e['turning']:.4f} / {e['straight']:.4f}")
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(result, indent=1) + "\n")


if __name__ == "__main__":
    main()
