"""`oda learner` options: bad values are named in a one-line error, never a traceback."""

from typer.testing import CliRunner

from common import zenoh_setup as zs
from common.app.cli import app

runner = CliRunner()


def test_bad_algo_is_named():
    res = runner.invoke(app, ["learner", "--algo", "rainbow"])
    assert res.exit_code == 2 and "rainbow" in res.output


def test_bad_loss_and_device_are_named():
    assert "huberish" in runner.invoke(app, ["learner", "--loss", "huberish"]).output
    res = runner.invoke(app, ["learner", "--device", "tpu"])
    assert res.exit_code == 2 and "tpu" in res.output


def test_run_and_resume_must_agree():
    res = runner.invoke(app, ["learner", "--run", "a", "--resume", "b"])
    assert res.exit_code == 2 and "different runs" in res.output


def test_resume_without_checkpoint_exits_2(tmp_path):
    port = zs.free_port()
    args = ["learner", "--resume", "ghost", "--runs-dir", str(tmp_path), "--env", "CartPole-v1"]
    res = runner.invoke(app, [*args, "--listen", zs.loopback(port)])
    assert res.exit_code == 2 and "no checkpoint" in res.output


def test_unknown_env_exits_2(tmp_path):
    port = zs.free_port()
    args = [
        "learner",
        "--env",
        "NoSuchEnv-v9",
        "--runs-dir",
        str(tmp_path),
        "--listen",
        zs.loopback(port),
    ]
    res = runner.invoke(app, args)
    assert res.exit_code == 2 and "NoSuchEnv-v9" in res.output
