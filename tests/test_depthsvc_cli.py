"""`oda depthsvc` refuses bad input with a clear message (exit 2), never a traceback."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

from typer.testing import CliRunner

from depthsvc.service_cli import default_replica, depthsvc_app

runner = CliRunner(env={"COLUMNS": "200", "NO_COLOR": "1"})  # error boxes unwrapped


def test_bad_replica_name_is_named_in_the_error() -> None:
    result = runner.invoke(depthsvc_app, ["--replica", "a/b"])
    assert result.exit_code == 2
    assert "'a/b'" in result.output and "Traceback" not in result.output


def test_missing_checkpoint_is_refused() -> None:
    result = runner.invoke(depthsvc_app, ["--checkpoint", "/nonexistent/depth.safetensors"])
    assert result.exit_code == 2 and "does not exist" in result.output


def test_corrupt_checkpoint_gives_a_one_line_error(tmp_path: Path) -> None:
    bad = tmp_path / "bad.safetensors"
    bad.write_bytes(b"not a safetensors file")
    result = runner.invoke(depthsvc_app, ["--checkpoint", str(bad)])
    assert result.exit_code == 2
    assert "cannot load depth checkpoint" in result.output
    assert "Traceback" not in result.output


def test_out_of_range_batching_options_are_refused() -> None:
    for args in (["--max-batch", "0"], ["--max-delay-ms", "-1"], ["--queue-size", "0"]):
        result = runner.invoke(depthsvc_app, args)
        assert result.exit_code == 2, args


def test_default_replica_is_host_and_pid() -> None:
    assert default_replica().rsplit("-", 1)[-1] == str(os.getpid())


def test_oda_up_starts_one_depth_replica_on_its_endpoint() -> None:
    from common.app.run_cli import _depthsvc_command

    cmd = _depthsvc_command("onnx")("r1", "tcp/127.0.0.1:7447")
    assert cmd[:4] == [sys.executable, "-m", "common.app.cli", "depthsvc"]
    for opt, value in (("--run", "r1"), ("--connect", "tcp/127.0.0.1:7447"), ("--replica", "up-0")):
        assert cmd[cmd.index(opt) + 1] == value
    assert cmd[cmd.index("--backend") + 1] == "onnx"
    eager = _depthsvc_command("eager")("r1", "tcp/127.0.0.1:7447")
    assert eager[eager.index("--backend") + 1] == "eager"


def test_the_depth_client_and_the_svc_source_import_no_torch() -> None:
    """An actor host on the service never loads torch for its depth (STYLE.md)."""
    code = (
        "import sys, common.depth_client, actors.svc_depth; "
        "assert 'torch' not in sys.modules, 'torch was imported'"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
