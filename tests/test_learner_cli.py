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
    assert "sqrt" in runner.invoke(app, ["learner", "--frame-scale", "sqrt"]).output
    res = runner.invoke(app, ["learner", "--demo-loss", "hinge"], env={"COLUMNS": "200"})
    assert res.exit_code == 2 and "'hinge' is not one of margin, ce" in res.output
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


def test_the_options_build_one_config_and_call_run_learner(monkeypatch, tmp_path):
    import learner.main
    from learner.config import LearnerConfig
    from learner.dqn import DQNConfig

    seen = []
    monkeypatch.setattr(learner.main, "run_learner", lambda *a: seen.append(a) or 0)
    args = ["learner", "--resume", "r7", "--algo", "double-dueling", "--env", "CartPole-v1"]
    args += ["--runs-dir", str(tmp_path), "--gamma", "0.9", "--lr", "0.001", "--per"]
    args += ["--target-sync", "33", "--grad-clip", "0", "--frame-stack", "2", "--id", "l2"]
    args += ["--checkpoint-every", "0", "--max-updates", "5", "--frame-scale", "log"]
    args += ["--listen", "tcp/127.0.0.1:7005", "--torch-threads", "2", "--compile"]
    res = runner.invoke(app, args)
    assert res.exit_code == 0 and len(seen) == 1, res.output
    cfg, zopts, threads = seen[0]
    dqn = DQNConfig(
        algo="double-dueling", gamma=0.9, lr=0.001, prioritized=True, target_sync_every=33,
        grad_clip_norm=0.0, frame_scale="log", compile=True,
    )  # fmt: skip
    assert cfg == LearnerConfig(
        run="r7", env_id="CartPole-v1", runs_dir=tmp_path, dqn=dqn, frame_stack=2,
        resume=True, checkpoint_every_s=0.0, ident="l2", max_updates=5,
    )  # fmt: skip
    assert zopts.listen == ("tcp/127.0.0.1:7005",) and threads == 2
