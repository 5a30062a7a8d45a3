"""`oda eval RUN` flies with the depth source the run trained on: a run that says
`depth: svc` gets a real depth service (the shipped model, started and stopped by the
evaluation); `--depth gt` still overrides."""

from __future__ import annotations

import json
import shutil

import pytest
from typer.testing import CliRunner

from actors.eval.own_depth import OwnDepthError, own_depth, service_args
from common.app.cli import app

POLICY = "docs/policies/dqn-fast.safetensors"


def make_run(folder, depth: str, backend: str = "eager"):
    folder.mkdir(parents=True)
    shutil.copy(POLICY, folder / "model.safetensors")
    cmd = ["python", "-m", "common.app.cli", "depthsvc", "--run", "r", "--backend", backend]
    doc = {"env": "oda/UavNav-v0", "depth": depth, "commands": {"depthsvc": cmd}}
    (folder / "up.json").write_text(json.dumps(doc))
    return folder


def test_the_depth_source_is_the_runs_own_and_runs_must_agree(tmp_path):
    svc, gt = make_run(tmp_path / "svc", "svc", "onnx"), make_run(tmp_path / "gt", "gt")
    depth, why, doc = own_depth([str(svc)])
    assert depth == "svc" and str(svc / "up.json") in why
    assert service_args(doc) == ["--backend", "onnx"]
    assert own_depth([str(svc / "model.safetensors"), "apf"])[0] == "svc"
    assert own_depth(["apf", POLICY])[0] == "gt"  # no run says: the simulator's depth
    with pytest.raises(OwnDepthError, match="different depth sources"):
        own_depth([str(svc), str(gt)])


def test_oda_eval_run_starts_the_depth_service_the_run_trained_with(tmp_path):
    run = make_run(tmp_path / "svcrun", "svc")  # eager: the quickest service to start
    out = tmp_path / "eval"
    args = ["eval", str(run), "--no-baselines", "--scenes", "random", "--flights", "1"]
    result = CliRunner().invoke(app, [*args, "--max-steps", "2", "--out", str(out)])
    assert result.exit_code == 0, result.output
    meta = json.loads((out / "results.json").read_text())["meta"]
    assert meta["depth"] == "svc" and "a depth service started for it" in meta["depth_why"]
    assert "starting a depth service" in result.output
    log = (out / "depthsvc.log").read_text()
    assert "serving oda/eval-" in log and "(eager)" in log and "stopped" in log  # and stopped
    gt = CliRunner().invoke(app, [*args, "--max-steps", "1", "--depth", "gt", "--out", str(out)])
    assert gt.exit_code == 0, gt.output
    meta = json.loads((out / "results.json").read_text())["meta"]
    assert (meta["depth"], meta["depth_why"]) == ("gt", "--depth")


def test_oda_demos_record_with_service_depth_starts_its_own_service(tmp_path):
    """Without --connect, `oda demos record --depth svc` starts a depth service of its own
    (the shipped model), records its frames, and stops it."""
    from common.demos import read_demos

    out = tmp_path / "svc.safetensors"
    args = ["demos", "record", str(out), "--flights", "1", "--seed-base", "3", "--depth", "svc"]
    result = CliRunner().invoke(app, [*args, "--run", "rec"])
    assert result.exit_code == 0, result.output
    assert "starting a depth service for the recording" in result.output
    demos = read_demos(out)
    assert demos.meta["depth"] == "svc" and int(demos.meta["flights"]) == 1
    log = out.with_suffix(".depthsvc.log").read_text()
    assert "serving oda/rec/depth/" in log and "stopped" in log
