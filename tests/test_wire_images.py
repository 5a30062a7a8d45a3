"""Images on the wire, on the real things: JPEG camera frames through a real depth service
(the shipped model) on loopback, replies as float16 / uint8 code, and PNG depth frames from
a real flight through the actor's sender into a real learner's replay, bit for bit; a
malformed PNG is rejected and counted while the good chunks go on."""

from __future__ import annotations

import gymnasium as gym
import msgpack
import numpy as np
import pytest
import torch
from waiting import wait_for

import actors.sim  # noqa: F401  (registers oda/UavNav-v0)
from actors.experience import ChunkBuilder, CreditSender
from common import image_codec, keys, wire
from common import zenoh_setup as zs
from common.depth_client import DepthClient, DepthClientConfig
from common.depth_codec import quantize
from common.metrics import collect_metrics
from common.task import ENV_ID
from depthsvc.predictor import DepthPredictor
from depthsvc.service import DepthService, ServiceConfig
from learner.dqn import DQNConfig
from tests.depthsvc_support import loopback_sessions
from tests.test_learner import running_learner

torch.set_num_threads(1)
RUN = "t-img"


@pytest.fixture(scope="module")
def flight() -> tuple[np.ndarray, np.ndarray]:
    """RGB frames and the simulator's uint8 depth of 12 steps of a real flight."""
    env = gym.make("oda/UavNav-v0", scene="random", obs_mode="rgb")
    obs, info = env.reset(seed=3)
    rgbs, depths = [obs["rgb"]], [quantize(info["depth_m"])]
    for _ in range(11):
        obs, _, term, trunc, info = env.step(2)  # straight on
        rgbs.append(obs["rgb"])
        depths.append(quantize(info["depth_m"]))
        if term or trunc:
            obs, info = env.reset(seed=4)
    env.close()
    return np.stack(rgbs), np.stack(depths)


def test_png_is_lossless_and_headers_are_checked_before_decoding(flight) -> None:
    _, depths = flight
    data = image_codec.encode(depths[0], "png")
    assert len(data) < depths[0].nbytes / 4  # a smooth depth map compresses well
    assert np.array_equal(image_codec.decode(data, "png", depths[0].shape), depths[0])
    with pytest.raises(image_codec.ImageError, match="160×120"):  # the header, not the pixels
        image_codec.decode(image_codec.encode(depths[0][:60], "png"), "png", (120, 160))
    rgb = flight[0][0]
    jpeg = image_codec.encode(rgb, "jpeg", 90)
    back = image_codec.decode(jpeg, "jpeg", rgb.shape).astype(int)
    assert np.abs(back - rgb).mean() < 8  # lossy, but close (7.5 KB instead of 57.6 KB)
    means = rgb.reshape(-1, 3).mean(0)
    np.testing.assert_allclose(back.reshape(-1, 3).mean(0), means, atol=1.5)  # RGB kept RGB
    assert np.ptp(means) > 5  # the channels differ, so a BGR swap would show
    with pytest.raises(image_codec.ImageError, match="3 components; expected 160×120 with 1"):
        image_codec.decode(jpeg, "jpeg", (120, 160))  # 3 components where 1 is declared
    with pytest.raises(image_codec.ImageError):
        image_codec.decode(b"\xff\xd8" + bytes(200), "jpeg", rgb.shape)


def test_jpeg_frames_through_a_real_depth_service(flight) -> None:
    rgbs, _ = flight
    predictor = DepthPredictor.load(torch_threads=1, backend="eager")
    want = predictor.predict(rgbs[:4])  # the raw frames' depth, float32 metres
    config = ServiceConfig(run=RUN, replica="r0")
    with (
        loopback_sessions(2) as (_, (svc_session, session)),
        DepthService(svc_session, predictor, config),
    ):
        raw = DepthClient(session, "a-raw", DepthClientConfig(run=RUN))
        jpeg = DepthClient(session, "a-jpeg", DepthClientConfig(run=RUN, jpeg_quality=90))
        code = DepthClient(
            session, "a-code", DepthClientConfig(run=RUN, jpeg_quality=90, reply_dtype="uint8")
        )
        half = DepthClient(session, "a-f16", DepthClientConfig(run=RUN, reply_dtype="float16"))
        assert raw.wait_for_replica(5.0)
        # an old client's request (raw frame, no reply_dtype) is answered in float32 as before
        old = raw.depth(rgbs[0])
        assert old.reply.depth.dtype == np.float32
        np.testing.assert_allclose(old.depth, want[0], rtol=1e-4)
        # JPEG in: the service decoded exactly the bytes sent (OpenCV both sides), and the
        # depth stays within a few % of the raw frame's (Abs Rel: bench/bench_codecs.py)
        want_jpeg = predictor.predict(np.stack([jpeg_round_trip(f) for f in rgbs[:4]]))
        for i, result in enumerate(jpeg.depth_many(list(rgbs[:4]))):
            np.testing.assert_allclose(result.depth, want_jpeg[i], rtol=1e-3)
            assert np.mean(np.abs(result.depth - want[i]) / want[i]) < 0.05
        # the uint8 code back: what an actor stacks, quantised by the service
        coded = code.depth(rgbs[1])
        assert coded.reply.depth.dtype == np.uint8 and coded.code.shape == (120, 160)
        from_jpeg = predictor.predict(jpeg_round_trip(rgbs[1])[None])[0]
        assert np.mean(coded.code.astype(int) != quantize(from_jpeg)) < 0.01  # ≤ 1 % of pixels
        f16 = half.depth(rgbs[2])
        assert f16.reply.depth.dtype == np.float16
        np.testing.assert_allclose(f16.depth, want[2], rtol=2e-3)  # float16: 11-bit mantissa
        # a JPEG of the wrong size is refused by name, not decoded
        small = wire.encode(wire.DepthRequest(rgbs[0][:60, :80], codec="jpeg"))
        d = msgpack.unpackb(small)
        d["frame"]["shape"] = [120, 160, 3]  # lie about the shape
        replies = list(session.get(keys.depth(RUN, "r0"), payload=msgpack.packb(d), timeout=5))
        msg = wire.decode(replies[0].ok.payload.to_bytes(), wire.DepthReply, wire.DepthError)
        assert isinstance(msg, wire.DepthError) and msg.error == "bad_request"
        assert "bad_image" in msg.detail and "80×60" in msg.detail
        d = msgpack.unpackb(wire.encode(wire.DepthRequest(rgbs[0])))
        d["reply_dtype"] = "int64"  # a form the service does not offer
        replies = list(session.get(keys.depth(RUN, "r0"), payload=msgpack.packb(d), timeout=5))
        msg = wire.decode(replies[0].ok.payload.to_bytes(), wire.DepthReply, wire.DepthError)
        assert isinstance(msg, wire.DepthError) and "reply_dtype" in msg.detail
        with pytest.raises(ValueError, match="reply_dtype"):
            DepthClientConfig(run=RUN, reply_dtype="float64")
        for c in (raw, jpeg, code, half):
            c.close()


def jpeg_round_trip(rgb: np.ndarray) -> np.ndarray:
    return image_codec.decode(image_codec.encode(rgb, "jpeg", 90), "jpeg", rgb.shape)


def uav_learner(tmp_path, port):
    """A real learner for oda/UavNav-v0 frames that only ingests (min_fill never reached)."""
    dqn = DQNConfig(batch_size=8, min_fill=1000, capacity=1000)
    return running_learner(tmp_path, port, run=RUN, env_id=ENV_ID, dqn=dqn)


def test_png_chunks_reach_the_replay_bit_identical_and_bad_png_is_counted(flight, tmp_path) -> None:
    _, depths = flight
    port = zs.free_port()
    opts = zs.ZenohOptions(connect=(zs.loopback(port),), connect_timeout_s=10)
    with uav_learner(tmp_path, port) as learner, zs.open_session(opts) as s:
        builder = ChunkBuilder("a-png", chunk_steps=4)
        sender = CreditSender(s, RUN, "a-png")
        sent = []
        goal = np.zeros(4, np.float32)
        for i, frame in enumerate(depths):
            builder.add(frame, goal, first=i == 0, policy_version=0, action=2, reward=0.1)
            if builder.full:
                chunk = builder.take()
                payload = msgpack.unpackb(wire.encode(chunk))
                assert payload["frames"]["codec"] == "png"  # what travelled
                assert sum(map(len, payload["frames"]["data"])) < chunk.frames.nbytes / 4
                sent.append(chunk)
                sender.submit(chunk)
        # a chunk whose second PNG is corrupt (its header kept, its data cut)
        bad = msgpack.unpackb(wire.encode(builder_chunk(depths[:4])))
        bad["frames"]["data"][1] = bad["frames"]["data"][1][:40]
        s.put(keys.exp(RUN, "a-bad"), msgpack.packb(bad))
        wait_for(lambda: sender.drain(0.2), what="every PNG chunk acked", timeout_s=20)

        def counted():
            m = [c.values for c in collect_metrics(s, RUN, 1.0) if c.role == "learner"]
            done = m and m[0].get("delivery/chunks_received") == len(sent)
            return done and m[0].get("rejected/bad_image") == 1 and m[0]

        m = wait_for(counted, what="the PNG chunks and the malformed one counted", timeout_s=20)
        assert m["rejected"] == 1 and m["replay/size"] == len(depths)
        r = learner.replay
        assert r.total == len(depths)  # the bad chunk added nothing
        stored = r.frames[: r.total]
        assert stored.dtype == np.uint8 and np.array_equal(stored, depths)  # bit for bit
        sender.close()


def builder_chunk(frames: np.ndarray) -> wire.ExpChunk:
    b = ChunkBuilder("a-bad", chunk_steps=len(frames))
    for i, f in enumerate(frames):
        b.add(f, np.zeros(4, np.float32), first=i == 0, policy_version=0)
    return b.take()
