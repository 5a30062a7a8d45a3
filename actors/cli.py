"""The actors package's commands: `oda sim ...` (sim_cli) and `oda actor` (actor_cli)."""

from actors.actor_cli import actor_app
from actors.sim_cli import sim_app

__all__ = ["actor_app", "sim_app"]
