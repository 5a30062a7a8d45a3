"""Zenoh set-up: config overrides, two peers on loopback, a peer that comes up late."""

from __future__ import annotations

import json
import threading
import time

import pytest
from waiting import wait_until

from common import metrics
from common import zenoh_setup as zs


def _get(conf, key):
    raw = conf.get_json(key)
    return json.loads(raw) if isinstance(raw, str) else raw


def test_defaults_turn_multicast_off_and_overrides_win(tmp_path):
    conf = zs.build_config(zs.ZenohOptions())
    assert _get(conf, "scouting/multicast/enabled") is False
    cfg = tmp_path / "z.json5"
    cfg.write_text(
        "{ mode: 'peer', // a comment: JSON5\n"
        "  connect: { endpoints: ['tcp/10.0.0.1:7447'] },\n"
        "  scouting: { multicast: { enabled: true } } }"
    )
    file_only = zs.build_config(zs.ZenohOptions(config_file=cfg))
    assert _get(file_only, "connect/endpoints") == ["tcp/10.0.0.1:7447"]
    assert _get(file_only, "scouting/multicast/enabled") is True  # the file's word stands
    over = zs.build_config(
        zs.ZenohOptions(
            config_file=cfg,
            connect=("tcp/127.0.0.1:9",),
            listen=("tcp/127.0.0.1:8",),
            mode="client",
        )
    )
    assert _get(over, "connect/endpoints") == ["tcp/127.0.0.1:9"]
    assert _get(over, "listen/endpoints") == ["tcp/127.0.0.1:8"]
    assert _get(over, "mode") == "client"


@pytest.mark.parametrize(
    "opts, match",
    [
        (zs.ZenohOptions(mode="server"), "bad Zenoh mode 'server'"),
        (zs.ZenohOptions(connect=("127.0.0.1:7447",)), "bad Zenoh endpoint '127.0.0.1:7447'"),
        (zs.ZenohOptions(listen=("tcp/",)), "bad Zenoh endpoint 'tcp/'"),
    ],
)
def test_bad_options_name_the_bad_value(opts, match):
    with pytest.raises(zs.ZenohSetupError, match=match):
        zs.build_config(opts)


def test_two_peers_on_loopback_put_and_query():
    port = zs.free_port()
    got = threading.Event()
    with (
        zs.open_session(zs.ZenohOptions(listen=(zs.loopback(port),))) as a,
        zs.open_session(zs.ZenohOptions(connect=(zs.loopback(port),), connect_timeout_s=5)) as b,
    ):
        assert zs.has_peer(b) and zs.wait_for_peer(a, 5)
        sub = b.declare_subscriber(
            "t/x", lambda s: got.set() if s.payload.to_bytes() == b"hi" else None
        )
        with metrics.serve_metrics(a, "t", "learner", "0", lambda: {"updates": 3}):
            deadline = time.monotonic() + 5
            while not got.is_set() and time.monotonic() < deadline:
                a.put("t/x", b"hi")  # until the subscription has propagated
                got.wait(0.05)
            assert got.is_set()
            comps = metrics.collect_metrics(b, "t")
            assert [(c.role, c.ident, c.values["updates"]) for c in comps] == [("learner", "0", 3)]
            assert metrics.alive_components(b, "t") == {"learner/0"}
        sub.undeclare()


def test_waits_for_a_peer_that_comes_up_late():
    port = zs.free_port()
    opened = {}

    def late_listener():
        time.sleep(0.7)  # the point of the test: the peer is not up yet
        with zs.open_session(zs.ZenohOptions(listen=(zs.loopback(port),))) as s:
            opened["listener"] = True
            wait_until(lambda: opened.get("done"), 10)
            s.info.zid()

    t = threading.Thread(target=late_listener)
    t.start()
    start = time.monotonic()
    try:
        with zs.open_session(
            zs.ZenohOptions(connect=(zs.loopback(port),), connect_timeout_s=8)
        ) as s:
            waited = time.monotonic() - start
            assert opened.get("listener") and zs.has_peer(s)
            assert 0.5 < waited < 8
    finally:
        opened["done"] = True
        t.join()


def test_connect_timeout_names_the_endpoint():
    port = zs.free_port()
    with (
        pytest.raises(zs.ZenohSetupError, match=f"tcp/127.0.0.1:{port}"),
        zs.open_session(zs.ZenohOptions(connect=(zs.loopback(port),), connect_timeout_s=0.3)),
    ):
        pass


def test_a_config_files_connect_timeout_wins_over_the_cli_default(tmp_path):
    waits_for_ever = tmp_path / "client.json5"
    waits_for_ever.write_text("{ mode: 'client', connect: { timeout_ms: -1 } }")
    conf = zs.build_config(zs.ZenohOptions(config_file=waits_for_ever, connect_timeout_s=30))
    assert _get(conf, "connect/timeout_ms") == -1
    silent = tmp_path / "silent.json5"
    silent.write_text("{ mode: 'client' }")
    conf = zs.build_config(zs.ZenohOptions(config_file=silent, connect_timeout_s=30))
    assert _get(conf, "connect/timeout_ms") == 30_000
