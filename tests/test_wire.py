"""The wire codec: round trips, and every kind of bad message → WireError(reason)."""

from __future__ import annotations

import msgpack
import numpy as np
import pytest

from common import keys, wire
from common.wire import WireError


def make_chunk(n: int = 3, seq: int = 7) -> wire.ExpChunk:
    rng = np.random.default_rng(0)
    return wire.ExpChunk(
        actor="a-1",
        seq=seq,
        policy_version=4,
        frames=rng.integers(0, 256, (n, 120, 160), dtype=np.uint8),
        vecs=rng.normal(size=(n, 4)).astype(np.float32),
        first=np.array([True] + [False] * (n - 1)),
        actions=np.arange(n, dtype=np.int64),
        rewards=np.linspace(-1, 1, n, dtype=np.float32),
        terminated=np.array([False] * (n - 1) + [True]),
        truncated=np.zeros(n, dtype=bool),
    )


def reason(payload: bytes, *kinds) -> str:
    with pytest.raises(WireError) as err:
        wire.decode(payload, *kinds)
    return err.value.reason


def test_exp_chunk_round_trip_keeps_every_array_bit_exact():
    c = make_chunk()
    back = wire.decode(wire.encode(c), wire.ExpChunk)
    assert (back.actor, back.seq, back.policy_version, len(back)) == ("a-1", 7, 4, 3)
    for name in ("frames", "vecs", "first", "actions", "rewards", "terminated", "truncated"):
        a, b = getattr(c, name), getattr(back, name)
        assert a.dtype == b.dtype and a.shape == b.shape and np.array_equal(a, b), name


def test_exp_chunk_incarnation_round_trips_and_is_required():
    big = 2**64 - 1  # the largest an actor draws (secrets.randbits(64))
    c = wire.ExpChunk(**{**make_chunk().__dict__, "incarnation": big})
    d = msgpack.unpackb(wire.encode(c))
    assert d["incarnation"] == big and wire.decode(wire.encode(c), wire.ExpChunk).incarnation == big
    del d["incarnation"]
    assert reason(msgpack.packb(d), wire.ExpChunk) == "missing_field"
    assert reason(msgpack.packb({**d, "incarnation": -1}), wire.ExpChunk) == "bad_value"
    assert reason(msgpack.packb({**d, "incarnation": "x"}), wire.ExpChunk) == "bad_field"
    assert reason(msgpack.packb({**d, "incarnation": True}), wire.ExpChunk) == "bad_field"


def test_arrays_travel_little_endian_raw_bytes():
    packed = wire.pack_array(np.array([1.0, 2.0], dtype=">f4"))  # big-endian in memory
    assert packed == {"dtype": "float32", "shape": [2], "data": np.array([1, 2], "<f4").tobytes()}


def test_vector_obs_chunk_with_empty_vecs():
    c = make_chunk()
    c = wire.ExpChunk(
        **{
            **c.__dict__,
            "frames": np.ones((3, 4), np.float32),
            "vecs": np.zeros((3, 0), np.float32),
        }
    )
    back = wire.decode(wire.encode(c), wire.ExpChunk)
    assert back.frames.shape == (3, 4) and back.vecs.shape == (3, 0)


def test_other_messages_round_trip():
    ep = wire.Episode("a", 3, 712.5, 64, "goal", True, 9, 0.1, "random", 1234)
    w = wire.Weights(
        version=2, algo="double", net={"kind": "conv", "n_actions": 5}, step=99, data=b"\x00st"
    )
    req = wire.DepthRequest(np.full((120, 160, 3), 7, np.uint8))
    rep = wire.DepthReply(np.full((120, 160), 2.5, np.float32), "m1", 1.5, 3.0)
    assert wire.decode(wire.encode(ep), wire.Episode) == ep
    assert wire.decode(wire.encode(w), wire.Weights) == w
    assert wire.decode(wire.encode(wire.Ack("a", 5)), wire.Ack) == wire.Ack("a", 5)
    assert np.array_equal(wire.decode(wire.encode(req), wire.DepthRequest).frame, req.frame)
    back = wire.decode(wire.encode(rep), wire.DepthReply, wire.DepthError)
    assert isinstance(back, wire.DepthReply) and float(back.depth[0, 0]) == 2.5
    err = wire.DepthError("overloaded", "queue full")
    assert wire.decode(wire.encode(err), wire.DepthReply, wire.DepthError) == err
    assert wire.encode(ep) and msgpack.unpackb(wire.encode(ep))["return"] == 712.5


def test_garbage_truncated_and_not_a_map():
    good = wire.encode(make_chunk())
    assert reason(b"\xc1\xff garbage", wire.ExpChunk) == "not_msgpack"
    assert reason(good[: len(good) // 2], wire.ExpChunk) == "not_msgpack"
    assert reason(msgpack.packb([1, 2, 3]), wire.ExpChunk) == "not_a_map"
    assert reason(b"", wire.ExpChunk) == "not_msgpack"


def test_wrong_version_and_kind():
    d = msgpack.unpackb(wire.encode(make_chunk()))
    assert reason(msgpack.packb({**d, "v": 2}), wire.ExpChunk) == "bad_version"
    assert reason(msgpack.packb({**d, "v": True}), wire.ExpChunk) == "bad_version"
    assert (
        reason(msgpack.packb({k: v for k, v in d.items() if k != "v"}), wire.ExpChunk)
        == "bad_version"
    )
    assert reason(wire.encode(make_chunk()), wire.Weights) == "bad_kind"


def _tamper(name: str, **arr) -> bytes:
    d = msgpack.unpackb(wire.encode(make_chunk()))
    d[name] = {**d[name], **arr}
    return msgpack.packb(d)


def test_wrong_dtype_shape_size_and_non_finite():
    n = 3
    assert reason(_tamper("actions", dtype="float64"), wire.ExpChunk) == "bad_dtype"
    assert reason(_tamper("actions", dtype="object"), wire.ExpChunk) == "bad_dtype"
    assert reason(_tamper("rewards", shape=[n + 1], data=b"\0" * 16), wire.ExpChunk) == "bad_shape"
    assert reason(_tamper("rewards", shape=[-1]), wire.ExpChunk) == "bad_shape"
    assert reason(_tamper("rewards", data=b"\0" * 5), wire.ExpChunk) == "bad_size"
    nan = np.array([0.0, np.nan, 1.0], np.float32).tobytes()
    assert reason(_tamper("rewards", data=nan), wire.ExpChunk) == "non_finite"
    inf = np.full((n, 4), np.inf, np.float32).tobytes()
    assert reason(_tamper("vecs", data=inf), wire.ExpChunk) == "non_finite"


def test_missing_and_bad_fields():
    d = msgpack.unpackb(wire.encode(make_chunk()))
    assert (
        reason(msgpack.packb({k: v for k, v in d.items() if k != "seq"}), wire.ExpChunk)
        == "missing_field"
    )
    assert reason(msgpack.packb({**d, "seq": "7"}), wire.ExpChunk) == "bad_field"
    assert reason(msgpack.packb({**d, "seq": -1}), wire.ExpChunk) == "bad_value"
    ep = msgpack.unpackb(wire.encode(wire.Episode("a", 1, 1.0, 1, "goal", True, 0, 1.0, "s", 1)))
    assert reason(msgpack.packb({**ep, "return": float("nan")}), wire.Episode) == "non_finite"
    err = {"v": 1, "kind": "error", "error": "boom", "detail": ""}
    assert reason(msgpack.packb(err), wire.DepthError) == "bad_value"


def test_depth_request_shape_is_checked():
    bad = wire.encode(wire.DepthRequest(np.zeros((60, 80, 3), np.uint8)))
    assert reason(bad, wire.DepthRequest) == "bad_shape"


def test_size_limit():
    assert reason(b"\0" * (wire.MAX_MESSAGE_BYTES + 1), wire.ExpChunk) == "too_large"


def test_keys_are_spelled_once_and_names_checked():
    assert keys.exp("r", "a1") == "oda/r/exp/a1"
    assert keys.ack("r", "a1") == "oda/r/ack/a1"
    assert keys.metrics("r", "learner", "0") == "oda/r/metrics/learner/0"
    assert keys.alive_all("r", "actor") == "oda/r/alive/actor/*"
    assert keys.role_and_id("oda/r/metrics/actor/a-2") == ("actor", "a-2")
    for bad in ("a/b", "x*", "", "q?"):
        with pytest.raises(ValueError, match="bad actor"):
            keys.exp("r", bad)


def test_episode_log_line_is_the_wire_map():
    ep = wire.Episode("a0", 3, 12.5, 40, "goal", True, 7, 0.1, "train", 900)
    line = ep.as_json()
    assert line["v"] == 1 and line["kind"] == "episode" and "KIND" not in line
    assert line["return"] == 12.5
    assert "KIND" not in wire.decode_map(wire.encode(ep))


def test_ack_credit_is_optional_and_validated():
    """An ack without `credit` (a learner before issue 18) decodes as None; a credit must be
    an integer in 0..MAX_CREDIT."""
    old = msgpack.packb({"v": 1, "kind": "ack", "actor": "a", "seq": 3})
    assert wire.decode(old, wire.Ack) == wire.Ack("a", 3, None)
    assert wire.decode(wire.encode(wire.Ack("a", 3, 0)), wire.Ack).credit == 0
    assert "credit" not in msgpack.unpackb(wire.encode(wire.Ack("a", 3)))
    for credit, reason in (
        (-1, "bad_value"),
        (wire.Ack.MAX_CREDIT + 1, "bad_value"),
        (1.5, "bad_field"),
    ):
        bad = msgpack.packb({"v": 1, "kind": "ack", "actor": "a", "seq": 3, "credit": credit})
        with pytest.raises(wire.WireError) as err:
            wire.decode(bad, wire.Ack)
        assert err.value.reason == reason
