"""`oda eval --depth svc`: validation flights whose depth comes from a real depth service
on loopback Zenoh (a real DepthService replica; its model is a fixed stand-in)."""

import json

import numpy as np
import torch
from depthsvc_support import loopback_sessions
from typer.testing import CliRunner

from actors.eval.depth import StackedDepth
from actors.eval.flights import EVAL_SEED_BASE, EvalConfig, make_eval_env
from actors.svc_depth import ServiceDepth
from common.app.cli import app
from common.depth_codec import quantize
from depthsvc.service import DepthService, ServiceConfig

torch.set_num_threads(1)
RUN = "evalsvc"


class ConstantDepth:
    """A stand-in model: every pixel 3 m away, so the observation's origin is visible."""

    version = "constant-3m"

    def predict(self, frames: np.ndarray) -> np.ndarray:  # [B,120,160,3] → [B,120,160]
        return np.full(frames.shape[:3], 3.0, dtype=np.float32)


def test_service_depth_hooks_build_the_observation_from_the_reply():
    env = make_eval_env("random", EvalConfig(depth="svc", max_steps=3))
    with (
        loopback_sessions(2) as (_, (svc_session, eval_session)),
        DepthService(svc_session, ConstantDepth(), ServiceConfig(run=RUN)),
    ):
        service = ServiceDepth(eval_session, RUN, "eval")
        source = StackedDepth(service)
        raw, info = env.reset(seed=EVAL_SEED_BASE)
        obs = source.reset(raw, info)
        assert obs["depth"].shape == (4, 120, 160) and obs["depth"].dtype == np.uint8
        assert np.all(obs["depth"] == quantize(np.array([3.0]))[0])
        np.testing.assert_array_equal(obs["goal"], raw["goal"])
        raw, *_, info = env.step(2)
        obs = source.step(raw, info)
        assert len(service.round_trip_ms) == 2 and all(ms > 0 for ms in service.round_trip_ms)
        service.close()
    env.close()


def test_oda_eval_depth_svc_end_to_end(tmp_path):
    out = tmp_path / "svc"
    with (
        loopback_sessions(1) as (endpoint, (svc_session,)),
        DepthService(svc_session, ConstantDepth(), ServiceConfig(run=RUN)),
    ):
        result = CliRunner().invoke(
            app,
            [
                "eval",
                "apf",
                "--no-baselines",
                "--depth",
                "svc",
                "--run",
                RUN,
                "--connect",
                endpoint,
                "--scenes",
                "crowded",
                "--flights",
                "2",
                "--max-steps",
                "3",
                "--out",
                str(out),
            ],
        )
    assert result.exit_code == 0, result.output
    row = json.loads((out / "results.json").read_text())["rows"][0]
    assert row["depth"] == "svc" and row["policy"] == "apf" and row["flights"] == 2
    # deciding includes the service's round trip: far slower than the APF alone (>10 kHz)
    assert 1.0 < row["decision_hz"] < 5000.0


def test_no_depth_service_is_a_clear_error(tmp_path):
    with loopback_sessions(0) as (endpoint, _):
        result = CliRunner().invoke(
            app,
            [
                "eval",
                "apf",
                "--no-baselines",
                "--depth",
                "svc",
                "--run",
                "nobody",
                "--connect",
                endpoint,
                "--flights",
                "1",
                "--max-steps",
                "2",
                "--out",
                str(tmp_path),
            ],
        )
    assert result.exit_code == 2
    assert "no depth-service replica answered" in result.output
