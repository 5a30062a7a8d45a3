"""`oda learner`: the replay-buffer learner's command."""

from __future__ import annotations

import typer

learner_app = typer.Typer()
