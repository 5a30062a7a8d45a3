"""`oda validate` (actors/eval/validate.py): every new checkpoint of a run flown bare on the
validation seeds, one log line each, the best by mean success kept, a restart flying only
what is new, a checkpoint still being written left alone — real flights (PyBullet)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
from typer.testing import CliRunner

from actors.eval.validate import BEST_NAME, ValidateConfig, Validator, mean_success
from common.app.cli import app

POLICIES = Path(__file__).resolve().parents[1] / "docs" / "policies"
CFG = ValidateConfig(flights=2, scenes=("random",))


def checkpoint(run_dir: Path, n: int, weights: str, complete: bool = True) -> Path:
    ckpt = run_dir / "checkpoints" / f"ckpt-{n:09d}"
    ckpt.mkdir(parents=True)
    shutil.copy(POLICIES / weights, ckpt / "model.safetensors")
    if complete:  # the learner writes state.json last
        (ckpt / "state.json").write_text(json.dumps({"counters": {"updates": n}}))
    return ckpt


def test_each_checkpoint_is_flown_once_and_the_best_kept(tmp_path):
    run = tmp_path / "r"
    checkpoint(run, 10, "dqn-fast.safetensors")
    checkpoint(run, 20, "dqn-gt.safetensors")
    checkpoint(run, 30, "dqn-gt.safetensors", complete=False)  # still being written
    v = Validator(run, CFG)
    records = v.step()
    assert [r["checkpoint"] for r in records] == ["ckpt-000000010", "ckpt-000000020"]
    assert [r["updates"] for r in records] == [10, 20]
    assert all(0 <= r["success"]["random"] <= 100 and r["flights"] == 2 for r in records)
    lines = (run / "validation.jsonl").read_text().splitlines()
    assert [json.loads(x)["checkpoint"] for x in lines] == ["ckpt-000000010", "ckpt-000000020"]
    best = max(records, key=mean_success)  # max keeps the first of equals, as the validator
    assert v.best["checkpoint"] == best["checkpoint"]
    kept = run / "validation" / f"{best['checkpoint']}.safetensors"
    assert (run / BEST_NAME).read_bytes() == kept.read_bytes()
    # a restarted validator reads its log back: nothing is flown twice
    again = Validator(run, CFG)
    assert again.pending() == [] and again.best == v.best


def test_the_validation_seeds_are_the_policies_tuning_seeds_and_bad_settings_are_refused():
    assert CFG.seed_base == 1_000_000_000
    with pytest.raises(ValueError, match="scenes must be among"):
        ValidateConfig(scenes=("train",))
    with pytest.raises(ValueError, match="flights"):
        ValidateConfig(flights=0)


def test_oda_validate_once_prints_a_line_per_checkpoint(tmp_path):
    run = tmp_path / "r"
    checkpoint(run, 10, "dqn-fast.safetensors")
    res = CliRunner().invoke(
        app, ["validate", "r", "--runs-dir", str(tmp_path), "--once", "--flights", "1", "--scenes", "random"]
    )  # fmt: skip
    assert res.exit_code == 0, res.output
    assert "ckpt-000000010 (updates 10): random" in res.output
    assert f"best: ckpt-000000010 → {run / BEST_NAME}" in res.output.replace("\n", "")
    missing = CliRunner().invoke(app, ["validate", "nope", "--runs-dir", str(tmp_path), "--once"])
    assert missing.exit_code != 0 and "no checkpoints" in missing.output
