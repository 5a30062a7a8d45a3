"""The root `oda` command: the one place that wires the packages together.

Each package keeps its commands in its own `cli.py`, which imports only typer at module
level, so `oda --help` answers without importing torch or pybullet.
"""

from __future__ import annotations

import typer

from actors.cli import actor_app
from actors.demos_cli import demos_app
from actors.eval.cli import compare_command, eval_command, validate_command
from actors.sim.cli import dataset_command, sim_app
from common.app.deploy_cli import certs_command, router_command
from common.app.imitate_cli import imitate_command
from common.app.run_cli import metrics_command, up_command
from depthsvc.cli import depth_app, depthsvc_app
from learner.cli import learner_app
from learner.clone_cli import clone_command

app = typer.Typer(
    name="oda",
    help="Distributed training of monocular-vision obstacle avoidance for UAVs.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_show_locals=False,
)
app.add_typer(
    sim_app, name="sim", help="The PyBullet UAV simulator: fly baselines, look at scenes."
)
app.add_typer(
    depth_app, name="depth", help="Self-supervised depth: data set, training, evaluation."
)
app.add_typer(depthsvc_app, name="depthsvc", help="The batched depth-inference service.")
app.add_typer(learner_app, name="learner", help="The replay-buffer learner (DQN family).")
app.add_typer(actor_app, name="actor", help="Simulation actors that publish experience.")
app.add_typer(
    demos_app,
    name="demos",
    help="Planner demonstrations on file, for pre-training a learner (DQfD or cloning).",
)
app.command("router", help="A Zenoh router in this process (TLS, auth, access control).")(
    router_command
)
app.command("certs", help="Make a CA, per-role certificates and passwords.")(certs_command)
app.command("eval", help="Validation flights: the thesis's tables 4.4–4.6 for runs and baselines.")(
    eval_command
)
app.command("compare", help="One table and one figure across runs.")(compare_command)
app.command("validate", help="Fly a run's checkpoints on unseen layouts; keep the best.")(
    validate_command
)
app.command("up", help="Train on this machine: the learner and N actors, with live progress.")(
    up_command
)
app.command("imitate", help="Planner flights, a clone, DAgger rounds: the best bare policy.")(
    imitate_command
)
app.command("metrics", help="Every component's metrics (oda/<run>/metrics/**) as one table.")(
    metrics_command
)


depth_app.command("dataset")(dataset_command)
# the learner's side of the demonstrations: recorded by actors, cloned here
demos_app.command("clone")(clone_command)


def main() -> None:
    app()


if __name__ == "__main__":
    main()
