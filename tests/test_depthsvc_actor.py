"""`--depth svc`: the actor's depth source through the service, on real loopback Zenoh."""

from __future__ import annotations

import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
from waiting import wait_until

from actors.actor import Actor, ActorConfig
from actors.depth_source import make_depth_source
from actors.svc_depth import ServiceDepth
from common import keys, wire
from common.depth_client import DepthUnavailable
from common.depth_codec import quantize
from common.metrics import collect_metrics
from common.net_config import uav_net_config
from common.qnet import build_qnet
from common.weights import net_to_bytes
from depthsvc.batcher import BatcherConfig
from depthsvc.service import DepthService, ServiceConfig
from tests.depthsvc_support import expected_depth, filled_frame, loopback_sessions, tiny_predictor

RUN = "t-svc-actor"
CONFIG = ServiceConfig(run=RUN, replica="r0", batching=BatcherConfig(max_delay_s=0.001))
GOAL = np.array([0.5, 0.0, 12.0, 0.3], np.float32)


def obs(value: int) -> dict:
    return {"rgb": filled_frame(value), "goal": GOAL}


def test_svc_source_turns_rgb_into_the_quantised_service_depth() -> None:
    with loopback_sessions(2) as (_, (svc_session, actor_session)):
        source = make_depth_source("svc", oda_env=True, session=actor_session, run=RUN, actor="a0")
        assert isinstance(source, ServiceDepth) and source.obs_mode == "rgb"
        with DepthService(svc_session, tiny_predictor(), CONFIG):
            assert source.client.wait_for_replica(5)
            frames = [source.frame(obs(v), {}) for v in (10, 200)]
        snap = source.snapshot()
        source.close()
    for (frame, goal), v in zip(frames, (10, 200), strict=True):
        assert frame.dtype == np.uint8 and frame.shape == (120, 160)
        np.testing.assert_array_equal(frame, quantize(np.full((120, 160), expected_depth(v))))
        np.testing.assert_array_equal(goal, GOAL)
    assert snap["depth/requests"] == 2 and snap["depth/model_version"] == "tiny-mean"
    assert snap["depth/rtt_ms_p50"] > 0


def test_svc_source_waits_out_a_service_restart_then_resumes() -> None:
    with loopback_sessions(2) as (_, (svc_session, actor_session)):
        source = ServiceDepth(actor_session, RUN, "a0", timeout_s=0.5, outage_s=20.0)
        with DepthService(svc_session, tiny_predictor(), CONFIG):
            assert source.client.wait_for_replica(5)
            source.frame(obs(1), {})
        got: list[np.ndarray] = []
        asking = threading.Thread(target=lambda: got.append(source.frame(obs(50), {})[0]))
        asking.start()  # the service is down: the source keeps asking
        assert wait_until(lambda: source.failed_rounds > 0, 10) and not got
        with DepthService(svc_session, tiny_predictor("tiny-v2"), CONFIG):
            asking.join(10)
        source.close()
    assert not asking.is_alive() and len(got) == 1
    assert got[0][0, 0] == quantize(np.array(expected_depth(50)))
    assert source.outages == 1 and source.model_version == "tiny-v2"


def test_svc_source_gives_up_with_a_clear_error_after_the_outage_limit() -> None:
    with loopback_sessions(1) as (_, (actor_session,)):
        source = ServiceDepth(
            actor_session, RUN, "a0", timeout_s=0.2, outage_s=0.3, discovery_timeout_s=0.1
        )
        t0 = time.monotonic()
        with pytest.raises(DepthUnavailable, match="no depth-service replica"):
            source.frame(obs(1), {})
        source.close()
    assert time.monotonic() - t0 < 3.0


def test_actor_flies_on_service_depth_end_to_end() -> None:
    """The real env in rgb mode → service → 4-frame stack → the thesis Q-network → action."""
    steps = 12
    weights = wire.encode(
        wire.Weights(
            version=3, algo="dqn", net=uav_net_config().to_json(), step=10**6,
            data=net_to_bytes(build_qnet(uav_net_config())),
        )
    )  # fmt: skip
    cfg = ActorConfig(run=RUN, depth="svc", max_env_steps=steps, seed=0, drain_s=0.1)
    with (
        loopback_sessions(2) as (_, (svc_session, actor_session)),
        DepthService(svc_session, tiny_predictor(), CONFIG) as service,
    ):
        learner = svc_session.declare_queryable(  # stands in for the learner's "latest"
            keys.weights(RUN), lambda q: q.reply(keys.weights(RUN), weights)
        )
        deadline = time.monotonic() + 5  # the stand-in is visible from the actor's session
        while not list(actor_session.get(keys.weights(RUN), timeout=0.5)):
            assert time.monotonic() < deadline
        actor = Actor(cfg, actor_session)
        assert actor.source.name == "svc"
        snap = actor.run()
        served = service.metrics()["depthsvc/replies"]
        learner.undeclare()
    assert snap["charts/env_steps"] == steps and snap["depth"] == "svc"
    assert snap["policy_version"] == 3  # it acted with the Q-network (ε = 0.1 at this step)
    assert served >= steps + 1  # one frame at each reset and one per step
    assert snap["depth/requests"] == served


def _svc_actor(name: str, endpoint: str, outage_s: float) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "common.app.cli", "actor", "--run", RUN, "--name", name]
    cmd += ["--depth", "svc", "--depth-outage", str(outage_s), "--connect", endpoint]
    cmd += ["--connect-timeout", "20", "--torch-threads", "1"]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _failed_rounds(session, name: str) -> int:
    comps = collect_metrics(session, RUN, timeout_s=0.5)
    return next((c.values["depth/failed_rounds"] for c in comps if c.ident == name), 0)


@pytest.mark.slow
def test_actor_process_in_a_depth_outage_stops_on_sigterm_and_gives_up_in_one_line() -> None:
    """No depth service at all: one actor is SIGTERMed while it waits, one runs past its
    outage limit. Both processes start at once (their start-up dominates the test)."""
    with loopback_sessions(1) as (endpoint, (session,)):
        waiting = _svc_actor("a-wait", endpoint, 60.0)
        giving_up = _svc_actor("a-give-up", endpoint, 1.0)
        try:
            deadline = time.monotonic() + 25
            while _failed_rounds(session, "a-wait") == 0:
                assert time.monotonic() < deadline and waiting.poll() is None
            t0 = time.monotonic()
            waiting.send_signal(signal.SIGTERM)
            _, wait_err = waiting.communicate(timeout=10)
            stop_s = time.monotonic() - t0
            _, give_up_err = giving_up.communicate(timeout=25)
        finally:
            for p in (waiting, giving_up):
                p.kill()
                p.wait()
    # promptly, not after its 60 s outage limit: the bound leaves room for the interpreter's
    # shutdown with torch and OpenCV loaded, which took 2.4–5.8 s on a loaded 2-vCPU machine
    assert waiting.returncode == 0 and stop_s < 8.0, (stop_s, wait_err)
    assert "Traceback" not in wait_err
    assert giving_up.returncode == 1 and "Traceback" not in give_up_err, give_up_err
    last = give_up_err.strip().splitlines()[-1]
    assert last.startswith("error: actor a-give-up: no depth-service replica answered")
    assert last.endswith("gave up after 1 s")
