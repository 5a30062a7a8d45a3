"""Does a search of the photometric error find the translation direction the pose network
cannot read? (issue 22 part 1, `depthsvc/pose_search.py`)

On every `--every`-th pair `--gap` frames apart of a split's flights: the pose network's
T_t→t−gap with the known |t| (read from the pair, or with `--compose` the one-frame pose
raised to the gap's power, as training composes it; without `--pose`, the straight-flight
prior), then the same pose adjusted by `pose_search.search` with `--model`'s depth of the
later frame. Prints the rotation and translation-direction errors (degrees) before and
after the search, the search's CPU time, and how often the found pose explains the pair
at least as well as the true one (below 1: the search stops short; near 1 with large
errors: the depth makes a wrong pose look right). One thread.

    .venv/bin/python bench/direction_search.py --data data/depth-dt01 --gap 4 --compose \\
        --model runs/depth/search-t0-from-straight/depth-s4800.safetensors \\
        --pose runs/depth/search-t0-from-straight/pose-s4800.safetensors
    .venv/bin/python bench/direction_search.py --data data/depth-dt01 --split val --gap 4 \\
        --true-rotation --model runs/depth/odo-strides-from-straight/depth-s2400.safetensors
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=Path("data/depth-dt01"))
    ap.add_argument("--split", default="test")
    ap.add_argument("--model", type=Path, required=True, help="depth model whose depth warps")
    ap.add_argument("--pose", type=Path, default=None, help="pose network (default: the prior)")
    ap.add_argument("--true-rotation", action="store_true",
                    help="keep the flights' own rotation (what a gyro gives): the direction alone is searched")  # fmt: skip
    ap.add_argument("--gap", type=int, default=1)
    ap.add_argument("--compose", action="store_true",
                    help="the gap's pose composed from the net's one-frame pose, (T_t→t−1)^gap, as training composes it")  # fmt: skip
    ap.add_argument(
        "--search", default="turn-direction", help="a depthsvc.pose_search.SEARCHES name"
    )
    ap.add_argument("--downscale", type=int, default=4,
                    help="compare the found and the true pose's error at 1/N of the frame")  # fmt: skip
    ap.add_argument("--every", type=int, default=4, help="score every N-th pair of a flight")
    ap.add_argument("--out", type=Path, default=None, help="results JSON")
    args = ap.parse_args()
    import numpy as np
    import torch
    import torch.nn.functional as F

    from depthsvc import checkpoint, layers
    from depthsvc.data import load_split, relative_pose
    from depthsvc.evaluate import direction_angle_deg, rotation_angle_deg
    from depthsvc.pose_search import adjust, search, warp_cost

    torch.set_num_threads(1)
    depth_net, meta = checkpoint.load_model(args.model)
    pose_net = checkpoint.load_pose(args.pose)[0] if args.pose else None
    err, rot = {"before": [], "after": []}, {"before": [], "after": []}
    below = []  # 1 where the found pose explains the pair at least as well as the true one
    search_s = 0.0
    for sc in load_split(args.data, args.split):
        frames = torch.from_numpy(sc.rgb).permute(0, 3, 1, 2).float() / 255.0
        ts = list(range(args.gap, len(frames), args.every))
        rel = torch.from_numpy(np.stack([relative_pose(sc.poses, t, t - args.gap) for t in ts]))
        norms = rel[:, :3, 3].norm(dim=1)
        target, ref = frames[ts], frames[[t - args.gap for t in ts]]
        k = torch.from_numpy(sc.k).float().expand(len(ts), 3, 3)
        with torch.no_grad():
            if pose_net is None:  # the prior: no turn, straight ahead
                pose = layers.pose_to_matrix(torch.tensor([[0.0, 0, 0, 0, 0, 1]]).expand(len(ts), 6), norms)  # fmt: skip
            elif args.compose:  # (T_t→t−1)^gap with the gap's |t|
                one = torch.from_numpy(np.stack([relative_pose(sc.poses, t, t - 1) for t in ts]))
                step = layers.pose_to_matrix(pose_net(target, frames[[t - 1 for t in ts]]), one[:, :3, 3].norm(dim=1))  # fmt: skip
                pose = layers.with_translation_norm(torch.linalg.matrix_power(step, args.gap), norms)  # fmt: skip
            else:
                pose = layers.pose_to_matrix(pose_net(target, ref), norms)
            if args.true_rotation:
                pose = layers.rigid(rel[:, :3, :3], pose[:, :3, 3:])
            depth = layers.disp_to_depth(depth_net(target)[-1], meta.min_depth, meta.max_depth)
        t0 = time.process_time()
        found = adjust(pose, *search(target, ref, depth, pose, k, args.search))
        search_s += time.process_time() - t0
        # is the search short of the true pose's error, or past it? (at 1/--downscale)
        h, w = (s // args.downscale for s in frames.shape[-2:])
        small = [F.interpolate(x, size=(h, w), mode="area") for x in (target, ref)]
        d = F.interpolate(depth, size=(h, w), mode="bilinear", align_corners=False)
        k_s = layers.scale_intrinsics(k, h / frames.shape[-2], w / frames.shape[-1])
        with torch.no_grad():
            below.append((warp_cost(*small, d, found, k_s) <= warp_cost(*small, d, rel, k_s)).float().numpy())  # fmt: skip
        for name, p in (("before", pose), ("after", found)):
            err[name].append(direction_angle_deg(p[:, :3, 3].numpy(), rel[:, :3, 3].numpy()))
            rot[name].append(
                rotation_angle_deg(p[:, :3, :3].transpose(1, 2).numpy() @ rel[:, :3, :3].numpy())
            )

    def stats(v: list) -> dict:
        return {
            "median": float(np.median(np.concatenate(v))),
            "mean": float(np.mean(np.concatenate(v))),
        }

    result = {"direction_err_deg": {k: stats(v) for k, v in err.items()},
              "rotation_err_deg": {k: stats(v) for k, v in rot.items()}}  # fmt: skip
    result.update(found_at_or_below_true_error=float(np.concatenate(below).mean()), pairs=int(sum(len(v) for v in err["before"])), search_cpu_s=round(search_s, 2),
                  gap=args.gap, search=args.search, downscale=args.downscale, model=str(args.model), pose=str(args.pose))  # fmt: skip
    print(json.dumps(result, indent=1))
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(result, indent=1) + "\n")


if __name__ == "__main__":
    main()
