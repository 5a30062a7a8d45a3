"""Success on unseen layouts against training CPU-hours: oda's recipes beside SB3's DQN.

Each configuration trains on this machine for the same CPU budget (CPU-seconds of its
whole process tree, read with psutil, so a busy machine changes the wall time, not the
budget), checkpointing as it goes; afterwards every checkpoint flies `--flights` bare
flights per validation scene on the bench's own seed base (docs/RESULTS.md names it; no
setting is tuned on it) with the simulator's depth, and the curve of success against the
CPU-hours spent up to that checkpoint is plotted:

    .venv/bin/python bench/bench_learning.py --budget-cpu-h 0.5 --configs thesis,recipe,sb3

- `thesis`: `oda up --depth gt --recipe thesis` (the learner's defaults, thesis table
  4.3: 1-step, uniform replay), one actor;
- `recipe`: `oda up --depth gt --recipe fast` (3-step returns, prioritized replay, DrQ, a
  planner teacher's demonstrations with DQfD's margin loss, the annealed training shield);
- `memory`: `recipe` with the map memory (`--memory 16`, actors/map_memory.py): 16 bearing
  sectors of remembered surfaces beside the goal;
- `recipe-dagger`: `recipe` with DAgger (`--dagger-every 2`: the planner labels every
  second state a student visits; DQfD's margin loss on the label);
- `recipe-dueling`, `recipe-double`, `memory-dueling`, `memory-double`: `recipe` and
  `memory` with Dueling / Double DQN;
- `recipe-route`, `recipe-dueling-route`, `recipe-double-route`: `recipe` (DQN, Dueling, Double) with the route-progress
  reward (`--reward route`, actors/route_reward.py: progress on the true layout's route,
  training only);
- `recipe-log`, `recipe-dueling-log`, `recipe-double-log`: `recipe` with the log frame scale
  (`--frame-scale log`: the net feeds ln(1 + q) / ln 256 of the inverse-depth codes to its
  first conv, so that what lies beyond 5 m, all in codes 0–8, is told apart);
- `recipe-no-demos`, `-no-shield`, `-no-per`, `-no-nstep`, `-no-drq` (and the same after
  `memory-`): the ablation, one part of the recipe taken out;
- `sb3`: Stable-Baselines3's DQN on `oda/UavNav-v0`, one process (MultiInputPolicy,
  its Atari-style defaults scaled to this budget), the peer a user would pick instead.

Writes docs/bench_learning.json and docs/figures/learning_per_cpu_hour.png.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import psutil

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

BENCH_SEED_BASE = 3_000_000_000  # the bench's layouts: never tuned on (docs/RESULTS.md)
SCENES = ("random", "crowded", "horizontal")
LOG_SCALE = "--learner-arg=--frame-scale=log"
# recorded planner flights (`oda demos record`, training seeds 0–999); made if missing,
# their recording's CPU charged to every point of the configs that use them
DEMO_FILES = {"runs/demos/planner-a.safetensors": 0, "runs/demos/planner-b.safetensors": 500}
DEMO_FLIGHTS = 500  # per file, from the seed base above
PRETRAIN = [
    *(f"--learner-arg=--demos={f}" for f in DEMO_FILES),
    "--learner-arg=--demo-capacity=60000",
    "--learner-arg=--pretrain-updates=6000",
    "--actor-arg=--eps-start=0.2",
]
BC_PRETRAIN = [
    *(a for a in PRETRAIN if "--pretrain-updates" not in a),
    "--learner-arg=--pretrain-updates=8000",
    "--learner-arg=--pretrain-loss=bc",
]
# the recipes are `oda up --recipe` presets (common/app/up.py RECIPES): one home for them
CONFIGS: dict[str, list[str]] = {
    "thesis": ["--recipe", "thesis"],  # learner defaults (thesis table 4.3), one actor
    "recipe": ["--recipe", "fast"],  # + 3-step, PER, DrQ, a planner teacher, the shield
    "recipe-small": ["--recipe", "fast-small"],  # + the 60×80 input (cheaper updates)
    "recipe-dueling": ["--recipe", "fast", "--algo", "dueling"],
    "recipe-double": ["--recipe", "fast", "--algo", "double"],
    # + DAgger: every 2nd student step labelled by the planner (margin loss on the label)
    "recipe-dagger": ["--recipe", "fast", "--dagger-every", "2"],
    # + progress on the true layout's shortest route instead of the straight line
    "recipe-route": ["--recipe", "fast", "--reward", "route"],
    "recipe-dueling-route": ["--recipe", "fast", "--algo", "dueling", "--reward", "route"],
    "recipe-double-route": ["--recipe", "fast", "--algo", "double", "--reward", "route"],
    # + the log frame scale: ln(1 + q) / ln 256 into the first conv (the far range spread)
    "recipe-log": ["--recipe", "fast", LOG_SCALE],
    "recipe-dueling-log": ["--recipe", "fast", "--algo", "dueling", LOG_SCALE],
    "recipe-double-log": ["--recipe", "fast", "--algo", "double", LOG_SCALE],
    # + DQfD's pre-training: 6,000 updates on 1,000 recorded planner flights (DEMO_FILES)
    # before online learning, whose students then start at ε 0.2 (DQfD flies ε 0.01)
    "recipe-pretrain": ["--recipe", "fast", *PRETRAIN],
    "recipe-dueling-pretrain": ["--recipe", "fast", "--algo", "dueling", *PRETRAIN],
    "recipe-double-pretrain": ["--recipe", "fast", "--algo", "double", *PRETRAIN],
    # the same files, pre-trained by behaviour cloning (cross-entropy; bench/imitation_probe.py
    # measures what it alone flies) for 8,000 updates, then the recipe online
    "recipe-bc": ["--recipe", "fast", *BC_PRETRAIN],
    "recipe-dueling-bc": ["--recipe", "fast", "--algo", "dueling", *BC_PRETRAIN],
    "memory": ["--recipe", "fast", "--memory", "16"],  # + the map memory (memory for traps)
    "memory-dueling": ["--recipe", "fast", "--memory", "16", "--algo", "dueling"],
    "memory-double": ["--recipe", "fast", "--memory", "16", "--algo", "double"],
}
# the ablation: `recipe` (or `memory`) with one part taken out (which parts pay, issue 17)
ABLATIONS: dict[str, list[str]] = {
    "no-demos": ["--teachers", "0", "--learner-arg=--demo-capacity=0"],
    "no-shield": ["--no-train-shield"],
    "no-per": ["--learner-arg=--no-per"],
    "no-nstep": ["--learner-arg=--n-step=1"],
    "no-drq": ["--learner-arg=--no-augment"],
}
CONFIGS |= {
    f"{b}-{k}": [*CONFIGS[b], *v] for b in ("recipe", "memory") for k, v in ABLATIONS.items()
}


def tree_cpu_s(proc: psutil.Process) -> float:
    """CPU-seconds (user + system) of a process and every live descendant."""
    total = 0.0
    for p in [proc, *proc.children(recursive=True)]:
        try:
            t = p.cpu_times()
            total += t.user + t.system + t.children_user + t.children_system
        except psutil.Error:
            pass
    return total


def train_oda(name: str, flags: list[str], budget_s: float, runs: Path, ckpt_every_s: int):
    """`oda up --run name` until its tree has used `budget_s` CPU-seconds; returns the CPU samples."""
    cmd = [
        str(ROOT / ".venv/bin/oda"), "up", "--run", name, "--runs-dir", str(runs),
        "--depth", "gt", "--actors", "1", "--minutes", "600",
        f"--learner-arg=--checkpoint-every={ckpt_every_s}", *flags,
    ]  # fmt: skip
    log = open(runs / f"{name}.log", "w")  # noqa: SIM115  (closed below)
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env=env, cwd=ROOT)
    ps, samples, peak = psutil.Process(proc.pid), [], 0.0
    try:
        while proc.poll() is None:
            peak = max(peak, tree_cpu_s(ps))  # children that exit take their time along
            samples.append((time.time(), peak))
            keep_models(runs / name)
            if peak >= budget_s:
                proc.send_signal(signal.SIGINT)  # actors drain, the learner checkpoints
                proc.wait(timeout=300)
                break
            time.sleep(5)
    finally:
        if proc.poll() is None:
            proc.kill()
        log.close()
    if proc.returncode not in (0, -signal.SIGINT, 130) and peak < budget_s:
        raise RuntimeError(f"{name}: oda up exited {proc.returncode} early; see {log.name}")
    return samples


def demo_cost_s(flags: list[str]) -> float:
    """CPU-seconds that recording the demonstration files `flags` load cost (recorded
    now, one after another, where missing)."""
    from common.demos import read_demos

    total = 0.0
    for path, seed_base in DEMO_FILES.items():
        if not any(f"--demos={path}" in f for f in flags):
            continue
        if not (ROOT / path).is_file():
            cmd = [str(ROOT / ".venv/bin/oda"), "demos", "record", path,
                   "--flights", str(DEMO_FLIGHTS), "--seed-base", str(seed_base)]  # fmt: skip
            subprocess.run(cmd, cwd=ROOT, check=True)
        total += float(read_demos(ROOT / path).meta["cpu_s"])
    return total


def keep_models(run_dir: Path) -> None:
    """Copy each new checkpoint's online net to run_dir/curve/ (the learner keeps only its
    last two checkpoints; the curve needs them all), keeping the checkpoint's mtime."""
    curve = run_dir / "curve"
    for model in (run_dir / "checkpoints").glob("ckpt-*/model.safetensors"):
        kept = curve / f"{model.parent.name}.safetensors"
        if not kept.exists():
            curve.mkdir(exist_ok=True)
            shutil.copy2(model, kept)


def oda_checkpoints(run_dir: Path, samples: list[tuple[float, float]]):
    """(cpu_s, model path) for every checkpoint, its CPU read off the samples at its mtime."""
    keep_models(run_dir)
    times = np.array([t for t, _ in samples])
    cpus = np.array([c for _, c in samples])
    models = sorted((run_dir / "curve").glob("ckpt-*.safetensors"))
    return [(float(np.interp(m.stat().st_mtime, times, cpus)), m) for m in models]


class Sb3Policy:
    """An SB3 model as an oda evaluation policy (greedy)."""

    def __init__(self, model, name: str) -> None:
        self.model, self.name = model, name

    def reset(self, seed: int) -> None:
        pass

    def act(self, obs) -> int:
        action, _ = self.model.predict(obs, deterministic=True)
        return int(action)

    def q_values(self, batch):
        return None


def train_sb3(budget_s: float, points: int, flights: int, seed_base: int) -> list[dict]:
    """SB3 DQN in this process; evaluated in-process at `points` CPU marks (the flights'
    own CPU is not charged to the budget)."""
    import gymnasium as gym
    import torch
    from stable_baselines3 import DQN
    from stable_baselines3.common.callbacks import BaseCallback

    import actors.eval.flights  # imported now: the code may change on disk meanwhile
    import actors.sim  # noqa: F401  (registers oda/UavNav-v0)
    from actors.eval.validate import bare_success
    from actors.sim.spec import ENV_ID

    torch.set_num_threads(1)
    env = gym.make(ENV_ID, scene="train")
    model = DQN(
        "MultiInputPolicy", env, buffer_size=60_000, learning_starts=2_000, batch_size=64,
        learning_rate=1e-4, gamma=0.99, target_update_interval=1_000, train_freq=4,
        exploration_fraction=0.1, exploration_final_eps=0.1, verbose=0, seed=0,
    )  # fmt: skip
    marks = [budget_s * (i + 1) / points for i in range(points)]
    rows: list[dict] = []

    class Marks(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self.charged = 0.0  # CPU spent flying, not training
            self.t0 = time.process_time()

        def _on_step(self) -> bool:
            spent = time.process_time() - self.t0 - self.charged
            if marks and spent >= marks[0]:
                marks.pop(0)
                t = time.process_time()
                success = bare_success(Sb3Policy(self.model, "sb3"), SCENES, flights, seed_base)
                self.charged += time.process_time() - t
                rows.append({"cpu_h": spent / 3600, "success": success,
                             "env_steps": int(self.num_timesteps)})  # fmt: skip
                print(f"sb3 at {spent / 3600:.2f} CPU-h: {success}", flush=True)
            return bool(marks)

    model.learn(total_timesteps=10**9, callback=Marks())
    return rows


def plot(results: dict[str, list[dict]], out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 4, figsize=(16, 4.4), sharey=True)
    colours = plt.get_cmap("tab20").colors  # more configurations than the default 10 colours
    for k, (name, rows) in enumerate(results.items()):
        x = [r["cpu_h"] for r in rows]
        mean = [np.mean(list(r["success"].values())) for r in rows]
        style = {"color": colours[k % len(colours)], "label": name}
        axes[0].plot(x, mean, "o-", **style)
        for ax, s in zip(axes[1:], SCENES, strict=True):
            ax.plot(x, [r["success"][s] for r in rows], "o-", **style)
    for ax, title in zip(axes, ("mean of the three scenes", *SCENES), strict=True):
        ax.set_title(title)
        ax.set_xlabel("training CPU-hours")
        ax.set_xlim(left=0.0)
        ax.set_ylim(-2, 102)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("bare success % (unseen layouts)")
    fig.legend(*axes[0].get_legend_handles_labels(), loc="lower center", ncol=7, fontsize=8)
    fig.tight_layout(rect=(0, 0.14, 1, 1))
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--configs", default="thesis,recipe,sb3", help="comma-separated")
    ap.add_argument("--budget-cpu-h", type=float, default=0.5, help="CPU-hours each")
    ap.add_argument("--points", type=int, default=3, help="checkpoints evaluated per config")
    ap.add_argument("--flights", type=int, default=30, help="flights per scene and point")
    ap.add_argument("--seed-base", type=int, default=BENCH_SEED_BASE)
    ap.add_argument(
        "--resume",
        action="append",
        default=[],
        metavar="CONFIG=RUN",
        help="continue CONFIG's earlier run RUN (oda up --resume) for the budget, its curve "
        "points added to CONFIG's after the CPU-hours it had spent (repeatable)",
    )
    ap.add_argument("--runs-dir", type=Path, default=ROOT / "runs" / "bench-learning")
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "bench_learning.json")
    ap.add_argument(
        "--figure", type=Path, default=ROOT / "docs" / "figures" / "learning_per_cpu_hour.png"
    )
    args = ap.parse_args()
    import torch

    torch.set_num_threads(1)
    budget_s = args.budget_cpu_h * 3600
    args.runs_dir.mkdir(parents=True, exist_ok=True)
    results: dict[str, list[dict]] = {}
    resumed = dict(r.split("=", 1) for r in args.resume)
    earlier = json.loads(args.out.read_text()).get("results", {}) if args.out.is_file() else {}
    for name in args.configs.split(","):
        if name == "sb3":
            results[name] = train_sb3(budget_s, args.points, args.flights, args.seed_base)
        else:
            from actors.eval.validate import bare_success
            from actors.policies import load_qnet_policy

            run = resumed.get(name) or f"bench-{name}-{int(time.time())}"
            flags = [*CONFIGS[name], *(["--resume"] if name in resumed else [])]
            spent_s = 3600 * max((p["cpu_h"] for p in earlier.get(name, [])), default=0.0)
            spent_s = spent_s if name in resumed else demo_cost_s(flags)  # CPU before it
            every = max(30, int(budget_s / 2 / args.points))  # wall ≈ CPU / 2 cores
            start = time.time()
            samples = train_oda(run, flags, budget_s, args.runs_dir, every)
            ckpts = [c for c in oda_checkpoints(args.runs_dir / run, samples) if c[1].stat().st_mtime >= start]  # fmt: skip
            ends_last = np.linspace(len(ckpts) - 1, 0, args.points)[::-1]  # 1 point: the last
            picks = [ckpts[round(i)] for i in ends_last]
            results[name] = list(earlier.get(name, [])) if name in resumed else []
            for cpu_s, model in dict.fromkeys(picks):
                cpu_s += spent_s
                success = bare_success(
                    load_qnet_policy(model), SCENES, args.flights, args.seed_base
                )
                results[name].append(
                    {"cpu_h": cpu_s / 3600, "success": success, "checkpoint": str(model)}
                )
                print(f"{name} at {cpu_s / 3600:.2f} CPU-h: {success}", flush=True)
        if args.out.is_file():  # other configs measured before (or beside) this one stay
            results = {**json.loads(args.out.read_text()).get("results", {}), **results}
        doc = {
            "command": "python bench/bench_learning.py " + " ".join(sys.argv[1:]),
            "budget_cpu_h": args.budget_cpu_h,
            "flights_per_scene": args.flights,
            "seed_base": args.seed_base,
            "depth": "gt (simulator)",
            "results": results,
        }
        args.out.write_text(json.dumps(doc, indent=1))
        plot(results, args.figure)
    print(json.dumps(results, indent=1))


if __name__ == "__main__":
    main()
