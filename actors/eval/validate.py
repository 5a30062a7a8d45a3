"""Checkpoints chosen on unseen layouts: every new checkpoint of a run flown on validation seeds.

The learner's `best.safetensors` is chosen by its training window's success, which cannot
see a policy that flies its training layouts well and the validation scenes badly; the
learning benchmark saw bare success fall from 93 / 90 to 20 / 40 % between two
checkpoints of one run while its TD loss fell (docs/RESULTS.md "Learning"). `oda validate
RUN` (what SB3's `EvalCallback` does in-process) watches `runs/<run>/checkpoints/`, copies
each new complete checkpoint's online net to `runs/<run>/validation/` (the learner keeps
only its last two), flies it bare on the simulator's depth, `flights` per validation scene
on the validation seeds 1,000,000,000 + i (the seeds policies are tuned on; never a
held-out base), appends one line to `runs/<run>/validation.jsonl`, and keeps the one with
the highest mean success as `runs/<run>/best_validation.safetensors` (ties: the earlier).
A restarted validator reads the lines back and flies only what is new.
"""

from __future__ import annotations

import json
import shutil
import threading
import time
from dataclasses import dataclass
from pathlib import Path

from actors.eval.flights import (
    EVAL_SEED_BASE,
    VALIDATION_SCENES,
    EvalConfig,
    evaluate_cell,
    make_eval_env,
)
from actors.sim.scenes import SCENES

BEST_NAME = "best_validation.safetensors"
LOG_NAME = "validation.jsonl"
FLOWN_SCENES = tuple(s for s in SCENES if s != "train")  # what a validation flight may fly


@dataclass(frozen=True)
class ValidateConfig:
    """`oda validate` / `oda up --validate-flights`."""

    flights: int = 10
    """Bare flights per scene and checkpoint (each is a bare flight of up to 200 steps)."""
    scenes: tuple[str, ...] = VALIDATION_SCENES
    seed_base: int = EVAL_SEED_BASE
    """Flight i of every scene flies seed seed_base + i: the validation seeds."""
    poll_s: float = 10.0
    """How often the checkpoints folder is looked at while watching."""

    def __post_init__(self) -> None:
        if self.flights < 1:
            raise ValueError(f"flights must be ≥ 1, got {self.flights}")
        unknown = [s for s in self.scenes if s not in FLOWN_SCENES]
        if unknown or not self.scenes:
            raise ValueError(f"scenes must be among {', '.join(FLOWN_SCENES)}: got {', '.join(self.scenes) or 'none'}")  # fmt: skip


def mean_success(record: dict) -> float:
    return sum(record["success"].values()) / len(record["success"])


def bare_success(policy, scenes: tuple[str, ...], flights: int, seed_base: int) -> dict[str, float]:
    """Bare success % per scene on the simulator's depth, flight i on seed seed_base + i."""
    cfg = EvalConfig(scenes=scenes, flights=flights, seed_base=seed_base, keep_paths=0)
    return {s: evaluate_cell(make_eval_env, policy, s, cfg).summary.success_pct for s in scenes}


class Validator:
    """Flies the run's checkpoints not flown yet; keeps the log and the best net."""

    def __init__(self, run_dir: Path, cfg: ValidateConfig | None = None) -> None:
        self.run_dir, self.cfg = Path(run_dir), cfg or ValidateConfig()
        self.log_path = self.run_dir / LOG_NAME
        self.kept = self.run_dir / "validation"
        self.records = [json.loads(line) for line in self._log_lines()]
        self.done = {r["checkpoint"] for r in self.records}

    def _log_lines(self) -> list[str]:
        if not self.log_path.is_file():
            return []
        return [ln for ln in self.log_path.read_text(encoding="utf-8").splitlines() if ln.strip()]

    @property
    def best(self) -> dict | None:
        """The record with the highest mean success (max keeps the earlier of a tie)."""
        return max(self.records, key=mean_success, default=None)

    def pending(self) -> list[Path]:
        """Complete checkpoints (their state.json written last) not flown yet, oldest first."""
        found = sorted((self.run_dir / "checkpoints").glob("ckpt-*/state.json"))
        return [p.parent for p in found if p.parent.name not in self.done]

    def validate(self, ckpt: Path) -> dict | None:
        """Fly one checkpoint; None if the learner removed it before it could be copied."""
        self.kept.mkdir(parents=True, exist_ok=True)
        model = self.kept / f"{ckpt.name}.safetensors"
        try:
            shutil.copy2(ckpt / "model.safetensors", model)
            state = json.loads((ckpt / "state.json").read_text())
        except (FileNotFoundError, json.JSONDecodeError):
            return None  # rotated away meanwhile (the learner keeps two)
        from actors.policies import load_qnet_policy

        c = self.cfg
        success = bare_success(load_qnet_policy(model), c.scenes, c.flights, c.seed_base)
        record = {
            "checkpoint": ckpt.name,
            "updates": (state.get("counters") or {}).get("updates"),
            "flights": self.cfg.flights,
            "seed_base": self.cfg.seed_base,
            "success": success,
            "time": time.time(),
        }
        self.records.append(record)
        self.done.add(ckpt.name)
        with self.log_path.open("a", encoding="utf-8") as f:
            f.write(json.dumps(record) + "\n")
        if self.best is record:  # strictly better than every earlier one
            shutil.copy2(model, self.run_dir / BEST_NAME)
        return record

    def step(self) -> list[dict]:
        """Fly every pending checkpoint once; the records made."""
        return [r for ckpt in self.pending() if (r := self.validate(ckpt)) is not None]

    def watch(self, stop: threading.Event, on_record=None) -> None:
        """Fly each checkpoint as it appears, until `stop` is set."""
        while not stop.is_set():
            for record in self.step():
                if on_record is not None:
                    on_record(record)
                if stop.is_set():
                    return
            stop.wait(self.cfg.poll_s)
