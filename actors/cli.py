"""`oda sim ...` and `oda actor`: the simulator's and the actors' commands."""

from __future__ import annotations

import typer

sim_app = typer.Typer(no_args_is_help=True)
actor_app = typer.Typer()
