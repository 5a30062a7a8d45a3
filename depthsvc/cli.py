"""`oda depth ...` and `oda depthsvc`: depth model and inference-service commands."""

from __future__ import annotations

import typer

depth_app = typer.Typer(no_args_is_help=True)
depthsvc_app = typer.Typer()
