"""Running `oda eval` in-process for a test: the one way the CLI tests fly it."""

from __future__ import annotations

import json
from pathlib import Path

from typer.testing import CliRunner

from common.app.cli import app


def eval_results(out: Path, *args: str) -> dict:
    """`oda eval ARGS --out OUT`, which must succeed → its results.json."""
    result = CliRunner().invoke(app, ["eval", *args, "--out", str(out)])
    assert result.exit_code == 0, result.output
    return json.loads((out / "results.json").read_text())
