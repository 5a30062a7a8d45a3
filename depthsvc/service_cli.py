"""`oda depthsvc`: the batched depth-inference service."""

from __future__ import annotations

import typer

depthsvc_app = typer.Typer()
