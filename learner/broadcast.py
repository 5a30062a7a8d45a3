"""Weights out of the learner: a put on `oda/<run>/weights` every N updates, and a
queryable on the same key answering the latest, so a newly started actor acts at once.
With a signer, every message carries this learner's epoch (its start, ms) and an Ed25519
signature (common/signing.py) that actors check before loading."""

from __future__ import annotations

import time
from dataclasses import replace

import zenoh

from common import keys, wire
from common.signing import WeightsSigner


class WeightsBroadcaster:
    def __init__(
        self, session: zenoh.Session, run: str, signer: WeightsSigner | None = None
    ) -> None:
        self.run, self.key, self.signer = run, keys.weights(run), signer
        self.epoch = time.time_ns() // 1_000_000  # a restarted learner's outranks its last
        self.sign_s = 0.0  # seconds spent signing (bench/bench_signing.py)
        self._latest: bytes | None = None  # swapped whole: the queryable reads it lock-free
        self.version = -1
        self.published = 0
        self.queries = 0
        self._pub = session.declare_publisher(self.key)
        self._queryable = session.declare_queryable(self.key, self._answer)

    def publish(self, msg: wire.Weights) -> None:
        """Sign (if a signer), encode once, remember as the latest, put to every actor."""
        if self.signer is not None:
            t0 = time.perf_counter()
            msg = self.signer.sign(self.run, replace(msg, epoch=self.epoch))
            self.sign_s += time.perf_counter() - t0
        payload = wire.encode(msg)
        self._latest, self.version = payload, msg.version
        self._pub.put(payload)
        self.published += 1

    def _answer(self, query: zenoh.Query) -> None:  # on a Zenoh thread: reply and return
        latest = self._latest
        self.queries += 1
        if latest is not None:
            query.reply(self.key, latest)

    def close(self) -> None:
        self._queryable.undeclare()
        self._pub.undeclare()
