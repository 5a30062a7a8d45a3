"""`oda imitate`: the recipe that flies best bare here (docs/RESULTS.md "Imitation first"),
as one resumable pipeline — planner flights, a clone, then DAgger rounds.

    planner.safetensors   the privileged planner flies `flights` training layouts
    clone-0.safetensors   the thesis network cloned on them (learner/clone.py)
    dagger-R.safetensors  clone-(R−1) flies `round_flights` new layouts, the planner labels
    clone-R.safetensors   cloned again on every file so far (Ross et al. 2011's aggregation)
    td-ALGO.safetensors   with `td` algorithms: each trained offline on every file by its
                          own n-step TD loss plus the cloning cross-entropy as J_E
                          (learner/offline.py; the DQfD-ce runs of docs/RESULTS.md)

Every step writes one file into the output folder and is skipped when that file is
already there, so a stopped pipeline resumes where it stopped. Each step flies its own
block of training seeds. With `depth="svc"` the frames are the depth service's (the one
given, or one started for the pipeline), so the clones learn from what they will see.
With `memory` sectors every recording carries the map memory, so every clone (and every
student flying a round) has it.
"""

from __future__ import annotations

import json
from collections import deque
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path

from learner.clone import CloneConfig
from learner.dqn import DQNConfig

SUMMARY = "imitate.json"


@dataclass(frozen=True)
class ImitateConfig:
    out: Path
    flights: int = 500
    rounds: int = 3
    round_flights: int = 500
    seed_base: int = 0
    depth: str = "gt"
    scene: str = "train"
    reward: str = "thesis"
    memory: int = 0
    """Map-memory sectors in every recording (actors/map_memory.py): the clones get it."""
    clone: CloneConfig = field(default_factory=CloneConfig)
    td: tuple[str, ...] = ()
    """Algorithms (learner/dqn.py VARIANTS) trained offline on every file at the end."""
    td_updates: int = 17_000
    """Updates of each offline TD run (17,000: the clone's 12 epochs of the shipped files)."""
    td_weight: float = 64.0
    """λ_E of the cloning cross-entropy beside the TD loss (docs/RESULTS.md: 4, 16, 64)."""

    def td_config(self, algo: str) -> DQNConfig:
        """The offline run of docs/RESULTS.md: 3-step TD + λ_E · cross-entropy, lr 3·10⁻⁴;
        the online ring is never filled, so it is kept small."""
        return DQNConfig(algo=algo, lr=self.clone.lr, n_step=3, capacity=1_000,
                         demo_loss="ce", demo_weight=self.td_weight, memory=self.memory)  # fmt: skip


@dataclass(frozen=True)
class Step:
    kind: str  # "record", "clone" or "td"
    out: Path
    seed_base: int = 0
    flights: int = 0
    flown_by: Path | None = None  # record: the student that flies (None: the planner)
    inputs: tuple[Path, ...] = ()  # clone, td: the files it learns from
    algo: str = ""  # td: the algorithm

    @property
    def label(self) -> str:
        if self.kind == "clone":
            return f"clone {self.out.name} on {len(self.inputs)} file(s)"
        if self.kind == "td":
            return f"{self.out.name}: {self.algo} TD + cloning loss on {len(self.inputs)} file(s)"
        who = "the planner" if self.flown_by is None else self.flown_by.name
        return f"{self.out.name}: {self.flights} flights by {who}, seeds {self.seed_base}+"


def plan(cfg: ImitateConfig) -> list[Step]:
    """The pipeline's steps in order (what `run` does, and what it skips when done)."""
    out, seed = cfg.out, cfg.seed_base
    files = [out / "planner.safetensors"]
    steps = [Step("record", files[0], seed, cfg.flights)]
    steps.append(Step("clone", out / "clone-0.safetensors", inputs=tuple(files)))
    seed += cfg.flights
    for r in range(1, cfg.rounds + 1):
        files.append(out / f"dagger-{r}.safetensors")
        student = out / f"clone-{r - 1}.safetensors"
        steps.append(Step("record", files[-1], seed, cfg.round_flights, flown_by=student))
        steps.append(Step("clone", out / f"clone-{r}.safetensors", inputs=tuple(files)))
        seed += cfg.round_flights
    for algo in cfg.td:
        steps.append(Step("td", out / f"td-{algo}.safetensors", inputs=tuple(files), algo=algo))
    return steps


def final_policy(cfg: ImitateConfig) -> Path:
    return cfg.out / f"clone-{cfg.rounds}.safetensors"


def run(
    cfg: ImitateConfig,
    source=None,
    on_step: Callable[[Step, bool], None] | None = None,
    on_flight: Callable[[str, int], None] | None = None,
    on_epoch: Callable[[dict], None] | None = None,
    on_update: Callable[[int], None] | None = None,
) -> dict:
    """Run the steps not done yet; return the summary written to OUT/imitate.json.
    `source`: where the recordings' frames come from (an actors.depth_source source; None:
    the simulator's depth); `on_step(step, skipped)` before each step; `on_update(i)`
    after each offline TD update."""
    from actors.demos import record_demos
    from actors.policies import load_qnet_policy
    from common.demos import read_meta
    from learner.clone import clone

    cfg.out.mkdir(parents=True, exist_ok=True)
    summary = {"config": _jsonable(asdict(cfg)), "steps": []}
    for step in plan(cfg):
        done = step.out.is_file()
        if on_step is not None:
            on_step(step, done)
        if step.kind == "record":
            if not done:
                student = load_qnet_policy(step.flown_by) if step.flown_by else None
                record_demos(step.out, step.flights, step.seed_base, cfg.scene, cfg.reward,
                             on_flight, source=source, memory=cfg.memory, student=student)  # fmt: skip
            summary["steps"].append({"file": str(step.out), **read_meta(step.out)})
        elif step.kind == "td":
            if not done:
                _train_td(step, cfg, on_update)
            side = json.loads(step.out.with_suffix(".json").read_text())
            summary["steps"].append({"file": str(step.out), **{k: side[k] for k in ("algo", "records", "updates", "train_cpu_s")}})  # fmt: skip
        else:
            if not done:
                result = clone(list(step.inputs), cfg.clone, on_epoch)
                result.save(step.out, cfg.clone.algo, [str(p) for p in step.inputs])
            side = json.loads(step.out.with_suffix(".json").read_text())
            last = side["epochs"][-1] if side.get("epochs") else {}
            summary["steps"].append({"file": str(step.out), "transitions": side.get("transitions"),
                                     "train_cpu_s": side.get("train_cpu_s"),
                                     "val_accuracy": last.get("val_accuracy")})  # fmt: skip
    (cfg.out / SUMMARY).write_text(json.dumps(summary, indent=1))
    return summary


def _train_td(step: Step, cfg: ImitateConfig, on_update: Callable[[int], None] | None) -> None:
    """One offline TD run: `<out>.json` (files, records, CPU, the config, the mean loss of
    the last 100 updates), then the weights."""
    from learner.offline import train_offline

    dqn = cfg.td_config(step.algo)
    losses: deque[float] = deque(maxlen=100)

    def note(i: int, st) -> None:
        losses.append(st.loss)
        if on_update is not None:
            on_update(i)

    result = train_offline(list(step.inputs), dqn, cfg.td_updates, on_update=note)
    side = {"algo": step.algo, "demos": [str(p) for p in step.inputs], "records": result.records,
            "updates": result.agent.updates, "train_cpu_s": round(result.cpu_s, 1),
            "loss_last_100": sum(losses) / max(len(losses), 1), "dqn": dqn.to_json()}  # fmt: skip
    step.out.with_suffix(".json").write_text(json.dumps(side, indent=1))
    step.out.write_bytes(result.weights())  # last: its presence marks the step done


def _jsonable(d: dict) -> dict:
    return {k: (str(v) if isinstance(v, Path) else v) for k, v in d.items()}
