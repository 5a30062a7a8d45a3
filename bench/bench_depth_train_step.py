"""What `--loss-res` and `--target-crop` cost a training step (docs/DEPTH.md "Training").

One optimiser step of `oda depth train` (batch 8, the depth net at width 0.25, odometry
poses, the given strides) under each setting, interleaved round by round so that the
machine's noise falls on all of them alike; the median of each setting's steps, and its
ratio to the default (`scale`, no crop). One thread.

    .venv/bin/python bench/bench_depth_train_step.py --data data/depth-thin-close-dt025-tex960w
    .venv/bin/python bench/bench_depth_train_step.py   # without a data set: renders 6 short flights
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

SETTINGS = (("scale", 0), ("finest-frame", 0), ("frame", 0), ("scale", 32), ("finest-frame", 32))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument(
        "--data",
        type=Path,
        help="a data set with a train split (default: 6 short flights rendered to a temp folder)",
    )
    ap.add_argument("--scenes", type=int, default=40, help="training scenes loaded (memory)")
    ap.add_argument("--strides", default="1,2,4")
    ap.add_argument("--rounds", type=int, default=6, help="steps per setting, interleaved")
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "bench_depth_train_step.json")
    args = ap.parse_args()

    import torch

    torch.set_num_threads(1)
    from depthsvc import losses
    from depthsvc.data import TripletSampler, load_split
    from depthsvc.train import TrainConfig, batch_loss, build

    strides = tuple(int(s) for s in args.strides.split(","))
    if args.data is None:  # timing needs real frames, not these particular ones
        import tempfile

        from actors.sim.dataset import DatasetConfig, build_dataset

        scratch = tempfile.TemporaryDirectory()  # removed when the bench exits
        args.data = Path(scratch.name) / "data"
        frames = 2 * max(strides) + 4
        build_dataset(DatasetConfig(str(args.data), train_scenes=6, val_scenes=1, test_scenes=1, frames=frames, dt=0.25))  # fmt: skip
    depth_net, pose_net, opt = build(TrainConfig(data=str(args.data), out="", strides=strides))
    sampler = TripletSampler(load_split(args.data, "train")[: args.scenes], 0, strides)
    weights = losses.scale_weights("weighted", depth_net.scales)
    rng = np.random.default_rng(0)
    times: dict[tuple[str, int], list[float]] = {s: [] for s in SETTINGS}
    for r in range(args.rounds + 1):  # the first round warms up and is not counted
        for loss_res, crop in SETTINGS:
            batch = sampler.batch(8)
            t0 = time.perf_counter()
            loss, _ = batch_loss(depth_net, pose_net, batch, weights, (0.2, 40.0), rng,
                                 strides=strides, loss_res=loss_res, target_crop=crop)  # fmt: skip
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            if r > 0:
                times[(loss_res, crop)].append(time.perf_counter() - t0)
    base = float(np.median(times[SETTINGS[0]]))
    rows = [
        {
            "loss_res": lr,
            "target_crop": c,
            "median_step_s": float(np.median(t)),
            "ratio": float(np.median(t)) / base,
        }
        for (lr, c), t in times.items()
    ]
    result = {
        "data": str(args.data),
        "strides": list(strides),
        "rounds": args.rounds,
        "steps": rows,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n")
    for row in rows:
        print(f"--loss-res {row['loss_res']:<12} --target-crop {row['target_crop']:>2}: "
              f"{row['median_step_s']:.3f} s a step, {row['ratio']:.2f}× the default")  # fmt: skip


if __name__ == "__main__":
    main()
