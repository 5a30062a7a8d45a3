"""The depth service in-process on real loopback Zenoh: batching, bad input, overload, metrics."""

from __future__ import annotations

import json
import threading
import time

import numpy as np
import pytest
from waiting import wait_until

from common import keys, wire
from common.depth_client import DepthClient, DepthClientConfig, DepthUnavailable
from common.metrics import collect_metrics
from depthsvc.batcher import BatcherConfig
from depthsvc.service import DepthService, ServiceConfig
from tests.depthsvc_support import (
    GatedPredictor,
    expected_depth,
    filled_frame,
    loopback_sessions,
    tiny_predictor,
)

RUN = "t-svc"


def service_config(**batching: float) -> ServiceConfig:
    return ServiceConfig(run=RUN, replica="r0", batching=BatcherConfig(**batching))


def ready_client(session, actor: str, **cfg: float) -> DepthClient:
    client = DepthClient(session, actor, DepthClientConfig(run=RUN, **cfg))
    assert client.wait_for_replica(5.0), "the service's liveliness token never arrived"
    return client


def raw_get(session, payload: bytes) -> wire.DepthReply | wire.DepthError:
    replies = list(session.get(keys.depth(RUN, "r0"), payload=payload, timeout=5.0))
    assert len(replies) == 1 and replies[0].ok is not None
    return wire.decode(replies[0].ok.payload.to_bytes(), wire.DepthReply, wire.DepthError)


def test_concurrent_clients_each_get_the_depth_of_their_own_frame() -> None:
    n_clients, n_requests = 8, 6
    with loopback_sessions(3) as (_, (svc_session, s1, s2)):
        config = service_config(max_batch=8, max_delay_s=0.02, queue_size=64)
        with DepthService(svc_session, tiny_predictor(), config) as service:
            clients = [ready_client((s1, s2)[i % 2], f"actor-{i}") for i in range(n_clients)]
            got: dict[tuple[int, int], np.ndarray] = {}
            errors: list[BaseException] = []

            def fly(i: int) -> None:
                try:
                    for j in range(n_requests):
                        value = 1 + i + n_clients * j  # unique per (client, request)
                        got[(i, j)] = clients[i].depth(filled_frame(value)).depth
                except BaseException as exc:
                    errors.append(exc)

            threads = [threading.Thread(target=fly, args=(i,)) for i in range(n_clients)]
            for t in threads:
                t.start()
            for t in threads:
                t.join(30)
            metrics = service.metrics()
            for c in clients:
                c.close()
    assert not errors
    assert len(got) == n_clients * n_requests
    for (i, j), depth in got.items():
        assert depth.shape == (120, 160) and depth.dtype == np.float32
        np.testing.assert_allclose(depth, expected_depth(1 + i + n_clients * j), rtol=1e-4)
    assert metrics["depthsvc/replies"] == n_clients * n_requests
    assert metrics["depthsvc/batch_size_mean"] > 1.5  # concurrent requests did share forward passes
    assert metrics["depthsvc/batches"] < n_clients * n_requests


def test_malformed_requests_get_bad_request_and_service_keeps_serving() -> None:
    good = wire.encode(wire.DepthRequest(filled_frame(7)))
    wrong_shape = wire.encode(wire.DepthRequest(np.zeros((60, 80, 3), np.uint8)))
    wrong_kind = wire.encode(wire.Ack(actor="x", seq=1))
    with (
        loopback_sessions(2) as (_, (svc_session, cli_session)),
        DepthService(svc_session, tiny_predictor(), service_config()) as service,
    ):
        client = ready_client(cli_session, "actor-0")
        for bad in (b"\xc1garbage", wrong_shape, wrong_kind, b""):
            reply = raw_get(cli_session, bad)
            assert isinstance(reply, wire.DepthError) and reply.error == "bad_request"
        reply = raw_get(cli_session, good)
        assert isinstance(reply, wire.DepthReply) and reply.model_version == "tiny-mean"
        np.testing.assert_allclose(reply.depth, expected_depth(7), rtol=1e-4)
        assert client.depth(filled_frame(9)).depth[0, 0] == pytest.approx(expected_depth(9))
        metrics = service.metrics()
        client.close()
    assert metrics["depthsvc/errors/bad_request"] == 4
    assert metrics["depthsvc/replies"] == 2


def test_overload_is_answered_explicitly_and_the_queue_stays_bounded() -> None:
    gated = GatedPredictor()
    config = service_config(max_batch=1, max_delay_s=0.0, queue_size=2)
    payloads = [wire.encode(wire.DepthRequest(filled_frame(v))) for v in range(1, 9)]
    with (
        loopback_sessions(2) as (_, (svc_session, cli_session)),
        DepthService(svc_session, gated, config) as service,
    ):
        ready_client(cli_session, "actor-0").close()
        key = keys.depth(RUN, "r0")
        pending = [cli_session.get(key, payload=payloads[0], timeout=10.0)]
        assert gated.entered.wait(5), "the first request never reached the model"
        pending += [cli_session.get(key, payload=p, timeout=10.0) for p in payloads[1:]]
        overloaded_early = [_decode(pending[i].recv()) for i in (3, 4, 5, 6, 7)]
        depth_while_held = service.metrics()["depthsvc/queue_depth"]
        gated.gate.set()
        answered = [_decode(h.recv()) for h in pending[:3]]
        metrics = service.metrics()
    # 1 in the model + 2 queued; the other 5 are refused at once, while the model is held
    assert all(m.error == "overloaded" for m in overloaded_early)
    assert depth_while_held == 2
    assert all(isinstance(m, wire.DepthReply) for m in answered)
    assert [float(m.depth[0, 0]) for m in answered] == pytest.approx(
        [expected_depth(v) for v in (1, 2, 3)], rel=1e-4
    )
    assert metrics["depthsvc/errors/overloaded"] == 5 and metrics["depthsvc/replies"] == 3


def _decode(reply) -> wire.DepthReply | wire.DepthError:
    assert reply.ok is not None
    return wire.decode(reply.ok.payload.to_bytes(), wire.DepthReply, wire.DepthError)


def test_metrics_queryable_reports_batches_latency_and_errors() -> None:
    with (
        loopback_sessions(2) as (_, (svc_session, cli_session)),
        DepthService(svc_session, tiny_predictor(), service_config(max_delay_s=0.001)),
    ):
        client = ready_client(cli_session, "actor-0")
        for v in range(5):
            client.depth(filled_frame(v))
        raw_get(cli_session, b"junk")
        found = collect_metrics(cli_session, RUN, timeout_s=3.0)
        client.close()
    [svc] = [c for c in found if c.role == "depthsvc"]
    m = svc.values
    assert svc.ident == "r0" and m["depthsvc/model_version"] == "tiny-mean"
    assert m["depthsvc/requests"] == 6 and m["depthsvc/replies"] == 5 and m["depthsvc/batches"] == 5
    assert m["depthsvc/batch_size_mean"] == 1.0 and m["depthsvc/queue_depth"] == 0
    assert m["depthsvc/errors/bad_request"] == 1 and m["depthsvc/errors/overloaded"] == 0
    assert 0 < m["depthsvc/infer_ms_p50"] <= m["depthsvc/infer_ms_p99"]
    assert 0 <= m["depthsvc/queue_ms_p50"] <= m["depthsvc/queue_ms_p99"]
    assert m["depthsvc/requests_per_s"] > 0
    json.dumps(m)  # the reply was JSON; it still is


def test_client_without_any_replica_raises_a_clear_error_quickly() -> None:
    with loopback_sessions(1) as (_, (cli_session,)):
        client = DepthClient(cli_session, "a", DepthClientConfig(run=RUN, discovery_timeout_s=0.3))
        t0 = time.monotonic()
        with pytest.raises(DepthUnavailable, match="no depth-service replica answered"):
            client.depth(filled_frame(1))
        client.close()
    assert time.monotonic() - t0 < 2.0


def test_client_refuses_a_frame_of_the_wrong_shape_before_sending() -> None:
    with loopback_sessions(1) as (_, (cli_session,)):
        client = DepthClient(cli_session, "a", DepthClientConfig(run=RUN))
        with pytest.raises(ValueError, match=r"uint8 \[120, 160, 3\]"):
            client.depth(np.zeros((120, 160), np.uint8))
        client.close()


class PoisonPredictor:
    """The tiny model, except that a frame filled with 13 makes it raise (a model bug)."""

    def __init__(self) -> None:
        self.inner = tiny_predictor()
        self.version = self.inner.version

    def predict(self, frames: np.ndarray) -> np.ndarray:
        if (frames == 13).all(axis=(1, 2, 3)).any():
            raise RuntimeError("poisoned frame")
        return self.inner.predict(frames)


def test_a_model_failure_is_an_internal_error_reply_and_serving_goes_on() -> None:
    with (
        loopback_sessions(2) as (_, (svc_session, cli_session)),
        DepthService(svc_session, PoisonPredictor(), service_config()) as service,
    ):
        ready_client(cli_session, "actor-0").close()
        failed = raw_get(cli_session, wire.encode(wire.DepthRequest(filled_frame(13))))
        ok = raw_get(cli_session, wire.encode(wire.DepthRequest(filled_frame(14))))
        metrics = service.metrics()
    assert isinstance(failed, wire.DepthError) and failed.error == "internal"
    assert "poisoned frame" in failed.detail
    assert isinstance(ok, wire.DepthReply)
    assert float(ok.depth[5, 5]) == pytest.approx(expected_depth(14), rel=1e-4)
    assert metrics["depthsvc/errors/internal"] == 1 and metrics["depthsvc/replies"] == 1


def test_stopping_answers_the_running_batch_and_everything_still_queued() -> None:
    gated = GatedPredictor()
    config = service_config(max_batch=1, max_delay_s=0.0, queue_size=4)
    payloads = [wire.encode(wire.DepthRequest(filled_frame(v))) for v in (1, 2, 3)]
    with loopback_sessions(2) as (_, (svc_session, cli_session)):
        service = DepthService(svc_session, gated, config).__enter__()
        ready_client(cli_session, "actor-0").close()
        key = keys.depth(RUN, "r0")
        pending = [cli_session.get(key, payload=payloads[0], timeout=10.0)]
        assert gated.entered.wait(5)
        pending += [cli_session.get(key, payload=p, timeout=10.0) for p in payloads[1:]]
        assert wait_until(lambda: service.metrics()["depthsvc/queue_depth"] >= 2, 5)
        stopping = threading.Thread(target=service.__exit__, args=(None, None, None))
        stopping.start()  # the batch in the model is still held
        assert wait_until(lambda: service.stopping, 5, 0.005)
        gated.gate.set()
        replies = [_decode(h.recv()) for h in pending]
        stopping.join(10)
    assert isinstance(replies[0], wire.DepthReply)  # the running batch finished and replied
    assert [(r.error, r.detail) for r in replies[1:]] == [
        ("overloaded", "replica shutting down")
    ] * 2
