"""Weights out of the learner: a put on `oda/<run>/weights` every N updates, and a
queryable on the same key answering the latest, so a newly started actor acts at once."""

from __future__ import annotations

import zenoh

from common import keys, wire


class WeightsBroadcaster:
    def __init__(self, session: zenoh.Session, run: str) -> None:
        self.key = keys.weights(run)
        self._latest: bytes | None = None  # swapped whole: the queryable reads it lock-free
        self.version = -1
        self.published = 0
        self.queries = 0
        self._pub = session.declare_publisher(self.key)
        self._queryable = session.declare_queryable(self.key, self._answer)

    def publish(self, msg: wire.Weights) -> None:
        """Encode once, remember as the latest, put to every subscribed actor."""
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
