"""`oda depth ...`: train and evaluate the self-supervised depth model."""

from __future__ import annotations

import typer

depth_app = typer.Typer(no_args_is_help=True)
