"""Can the pose network (fig. 3.7) read the UAV's turn from two frames at all? A supervised
diagnostic for issue 22 part 1: the pose net is trained on the recorded flights' own
relative poses (rotation and translation direction, what a gyro and an ideal odometry give),
no photometric loss, and scored on the test split's consecutive pairs with
`depthsvc.evaluate.evaluate_pose` (the numbers `oda depth pose-eval` prints). If it cannot
learn the turn here, the joint depth + pose training cannot either.

Runs several widths side by side, one after the other on the same batches, seed and steps,
so the width is the only difference. One thread. `--gap K` trains and scores the pairs K
frames apart instead of consecutive ones: can the net read a longer baseline's motion?

    .venv/bin/python bench/pose_probe.py --data data/depth --widths 0.25,1.0 --steps 1500 \\
        --out runs/pose-probe
    .venv/bin/python bench/pose_probe.py --data data/depth-dt01 --widths 1.0 --steps 3000 \\
        --gap 4 --out runs/pose-probe-dt01-gap4
    .venv/bin/python bench/pose_probe.py --data data/depth-dt01-tex240 --score-data data/depth-dt01 \\
        --widths 1.0 --steps 3000 --gap 4 --out runs/pose-probe-dt01-tex240-gap4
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
    ap.add_argument("--data", type=Path, default=Path("data/depth"))
    ap.add_argument("--widths", default="0.25,1.0", help="pose-net width multipliers to compare")
    ap.add_argument("--steps", type=int, default=1500)
    ap.add_argument("--batch", type=int, default=8, help="triplets a step (2 pairs each)")
    ap.add_argument("--lr", type=float, default=2e-4)
    ap.add_argument("--planar", action=argparse.BooleanOptionalAction, default=True)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--gap", type=int, default=1, help="frames between the two of each pair")
    ap.add_argument("--score-data", type=Path, default=None,
                    help="data set whose test split scores the net (default: --data)")  # fmt: skip
    ap.add_argument(
        "--out", type=Path, required=True, help="folder: pose-W.safetensors, probe.json"
    )
    args = ap.parse_args()
    import numpy as np
    import torch

    from depthsvc import checkpoint
    from depthsvc.data import TripletSampler, flip_batch, load_split
    from depthsvc.evaluate import evaluate_pose
    from depthsvc.networks import PoseNet
    from depthsvc.train import net_poses, rotation_loss

    torch.set_num_threads(1)
    args.out.mkdir(parents=True, exist_ok=True)
    scenes = load_split(args.data, "train")
    results = {}
    for width in (float(w) for w in args.widths.split(",")):
        torch.manual_seed(args.seed)
        # the same batches for every width; with a gap the references t∓gap alone are kept
        sampler = TripletSampler(scenes, args.seed, (1,) if args.gap == 1 else (1, args.gap))
        rng = np.random.default_rng(args.seed)
        net = PoseNet(width, planar=args.planar)
        opt = torch.optim.Adam(net.parameters(), lr=args.lr)
        t0 = time.process_time()
        for step in range(1, args.steps + 1):
            batch = flip_batch(sampler.batch(args.batch), rng)
            if args.gap > 1:  # frames t−1, t, t+1, t−gap, t+gap → t−gap, t, t+gap
                batch = {**batch, "frames": batch["frames"][:, [3, 1, 4]],
                         "t_norm": batch["t_norm"][:, 2:], "T_known": batch["T_known"][:, 2:]}  # fmt: skip
            poses = net_poses(net, batch["frames"], batch["t_norm"])
            rot = rotation_loss(poses, batch["T_known"])
            # translation direction: the known |t| is imposed, so this compares directions
            direction = torch.stack(
                [
                    (p[:, :3, 3] - batch["T_known"][:, i, :3, 3]).abs().mean()
                    for i, p in enumerate(poses)
                ]
            ).mean()
            loss = rot + direction
            opt.zero_grad()
            loss.backward()
            opt.step()
            if step % 100 == 0:
                print(
                    f"width {width:g} step {step}: rotation {float(rot):.4f} direction {float(direction):.4f}",
                    flush=True,
                )
        cpu_s = time.process_time() - t0
        probe = {k: str(v) if isinstance(v, Path) else v for k, v in vars(args).items()}
        meta = checkpoint.DepthMeta(version=f"pose-probe-w{width:g}", extra={"train": probe})
        path = args.out / f"pose-w{width:g}.safetensors"
        checkpoint.save_pose(path, net, width, meta)
        scored = evaluate_pose(path, args.score_data or args.data, "test", gap=args.gap)
        results[f"w{width:g}"] = {"params": sum(p.numel() for p in net.parameters()),
                                  "train_cpu_s": round(cpu_s, 1), **scored}  # fmt: skip
        turning = scored["net_turning"] or {}
        print(f"width {width:g}: {cpu_s:.0f} CPU-s; test rotation error all "
              f"{scored['net']['rotation_err_deg_mean']:.1f}° / turning "
              f"{turning.get('rotation_err_deg_mean', float('nan')):.1f}° "
              f"(prior {scored['straight_flight_prior']['rotation_err_deg_mean']:.1f}°), direction "
              f"{scored['net']['translation_dir_err_deg_median']:.1f}° median", flush=True)  # fmt: skip
    (args.out / "probe.json").write_text(json.dumps(results, indent=1) + "\n")


if __name__ == "__main__":
    main()
