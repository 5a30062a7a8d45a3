"""Stand-in learner / actor / depth service / attacker processes for the multi-host test.

They speak the real keys over a real, secured Zenoh client session (common.zenoh_setup +
common.app.security) but carry tiny msgpack payloads, so that a 2-core machine can run five
of them while the test cuts links. Each writes its counters to a JSON status file
(atomically) that the test reads.

    python tests/multihost_roles.py ROLE --connect EP --settings S.json --status OUT.json [--name N]
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import os
import signal
import threading
from pathlib import Path

import msgpack
import zenoh

from common import keys
from common.app import security
from common.zenoh_setup import ZenohOptions, build_config

RUN = "mh"
FORGED_VERSION = 10**6  # the attacker's marker: an actor that adopts it has been fooled


def _write_status(path: Path, status: dict) -> None:
    try:
        text = json.dumps(status)
    except RuntimeError:  # another thread added a key meanwhile: the next tick writes it
        return
    tmp = path.with_suffix(".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def _open(args: argparse.Namespace, timeout_s: float = 20.0) -> zenoh.Session:
    conf = build_config(
        ZenohOptions(mode="client", connect=(args.connect,), connect_timeout_s=timeout_s)
    )
    settings = json.loads(Path(args.settings).read_text())
    return zenoh.open(security.apply_settings(conf, settings))


def learner(session: zenoh.Session, stop: threading.Event, status: dict) -> None:
    actors: dict[str, dict] = {}
    lock = threading.Lock()

    def on_exp(sample: zenoh.Sample) -> None:
        seq = msgpack.unpackb(sample.payload.to_bytes())["seq"]
        with lock:
            a = actors.setdefault(
                keys.last_chunk(sample.key_expr), {"chunks": 0, "lost": 0, "last": seq - 1}
            )
            a["lost"] += max(0, seq - a["last"] - 1)  # a gap in seq: chunks lost in transit
            a["chunks"], a["last"] = a["chunks"] + 1, max(a["last"], seq)

    latest = {"version": 0}
    session.declare_subscriber(keys.exp_all(RUN), on_exp)
    session.declare_queryable(
        keys.weights(RUN), lambda q: q.reply(keys.weights(RUN), msgpack.packb(dict(latest)))
    )
    while not stop.wait(0.25):
        latest["version"] += 1
        session.put(keys.weights(RUN), msgpack.packb(dict(latest)))
        with lock:
            status.update(version=latest["version"], actors={k: dict(v) for k, v in actors.items()})


def actor(session: zenoh.Session, stop: threading.Event, status: dict, name: str) -> None:
    state = {"version": 0, "adopted": 0, "forged_adopted": 0}

    def adopt(payload: bytes) -> None:
        version = msgpack.unpackb(payload)["version"]
        if version > state["version"]:
            state["version"], state["adopted"] = version, state["adopted"] + 1
            state["forged_adopted"] += version >= FORGED_VERSION

    session.declare_subscriber(keys.weights(RUN), lambda s: adopt(s.payload.to_bytes()))
    for reply in session.get(keys.weights(RUN), timeout=2.0):  # the latest, on start
        if reply.ok is not None:
            adopt(reply.ok.payload.to_bytes())
    seq, depth_ok, depth_fail = 0, 0, 0
    while not stop.wait(0.05):
        session.put(keys.exp(RUN, name), msgpack.packb({"seq": seq}))
        seq += 1
        if seq % 4 == 0:
            replies = [r for r in session.get(keys.depth_all(RUN), timeout=0.5) if r.ok is not None]
            depth_ok, depth_fail = depth_ok + bool(replies), depth_fail + (not replies)
        status.update(seq=seq, depth_ok=depth_ok, depth_fail=depth_fail, **state)


def depth(session: zenoh.Session, stop: threading.Event, status: dict) -> None:
    served = [0]

    def serve(query: zenoh.Query) -> None:
        served[0] += 1
        query.reply(keys.depth(RUN, "r0"), b"depth")

    session.declare_queryable(keys.depth(RUN, "r0"), serve)
    while not stop.wait(0.2):
        status.update(served=served[0])


def attacker(session: zenoh.Session, stop: threading.Event, status: dict, every_s: float) -> None:
    """Forge weights with actor credentials: a copy of the learner's latest real message
    (once one has been seen) with a huge version, else a stand-in payload."""
    from common import wire

    seen: dict = {}

    def keep(sample: zenoh.Sample) -> None:
        with contextlib.suppress(wire.WireError):  # a stand-in learner's payload
            seen["real"] = wire.decode(sample.payload.to_bytes(), wire.Weights)

    session.declare_subscriber(keys.weights(RUN), keep)
    puts, well_formed = 0, 0
    while not stop.wait(every_s):
        version = FORGED_VERSION + puts
        if "real" in seen:  # perfectly valid, only not from the learner
            payload = wire.encode(dataclasses.replace(seen["real"], version=version))
            well_formed += 1
        else:
            payload = msgpack.packb({"version": version})
        session.put(keys.weights(RUN), payload)
        puts += 1
        status.update(puts=puts, well_formed=well_formed)


def observer(session: zenoh.Session, stop: threading.Event, status: dict) -> None:
    """What `oda metrics` sees from this host: every component's metrics, by role/id."""
    from common.metrics import collect_metrics

    while not stop.wait(0.5):
        found = collect_metrics(session, RUN, timeout_s=1.0)
        status["metrics"] = {f"{c.role}/{c.ident}": c.values for c in found}


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument(
        "role", choices=["learner", "actor", "depth", "attacker", "nocreds", "observer"]
    )
    parser.add_argument("--connect", required=True)
    parser.add_argument("--settings", required=True)
    parser.add_argument("--status", required=True, type=Path)
    parser.add_argument("--name", default="actor-0")
    parser.add_argument("--every", type=float, default=0.05, help="attacker: seconds between puts")
    args = parser.parse_args()
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    status: dict = {"role": args.role, "up": False}
    if args.role == "nocreds":
        try:
            _open(args, timeout_s=3.0).close()
            status["connected"] = True
        except zenoh.ZError as exc:
            status.update(connected=False, error=str(exc)[:200])
        _write_status(args.status, status)
        return
    session = _open(args)
    status["up"] = True
    writer = threading.Thread(
        target=lambda: [
            _write_status(args.status, status) for _ in iter(lambda: stop.wait(0.2), True)
        ]
    )
    writer.start()
    try:
        if args.role == "attacker":
            attacker(session, stop, status, args.every)
        elif args.role == "actor":
            actor(session, stop, status, args.name)
        else:
            {"learner": learner, "depth": depth, "observer": observer}[args.role](
                session, stop, status
            )
    finally:
        stop.set()
        writer.join()
        _write_status(args.status, status | {"exited": "clean"})
        session.close()


if __name__ == "__main__":
    main()
