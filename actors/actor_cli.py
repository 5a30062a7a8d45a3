"""`oda actor`: launch simulation actors that publish experience."""

from __future__ import annotations

import typer

actor_app = typer.Typer()
