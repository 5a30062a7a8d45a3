"""Acks for the actors' credit windows (docs/PROTOCOL.md, "learner side").

For every chunk taken from actor A (new or duplicate) the learner owes A an ack of the
highest seq taken from A's current stream (incarnation). Acks are cumulative, so one `Ack{actor, seq}` per actor per drain
of the inbox is enough: `note` while draining, `flush` after.
"""

from __future__ import annotations

import zenoh

from common import keys, wire

MAX_PUBLISHERS = 4096  # actors come and go: the cache of declared publishers stays bounded


class AckSender:
    def __init__(self, session: zenoh.Session, run: str) -> None:
        self.session, self.run = session, run
        self._pending: dict[str, int] = {}
        self._pubs: dict[str, zenoh.Publisher] = {}
        self.sent = 0

    def note(self, actor: str, seq: int) -> None:
        """`actor`'s stream has now taken every chunk up to `seq` (the latest note wins)."""
        self._pending[actor] = seq

    def flush(self) -> None:
        """Put one cumulative ack per actor noted since the last flush."""
        for actor, seq in self._pending.items():
            pub = self._pubs.get(actor)
            if pub is None:
                if len(self._pubs) >= MAX_PUBLISHERS:
                    self.close()
                pub = self._pubs[actor] = self.session.declare_publisher(keys.ack(self.run, actor))
            pub.put(wire.encode(wire.Ack(actor=actor, seq=seq)))
            self.sent += 1
        self._pending.clear()

    def close(self) -> None:
        for pub in self._pubs.values():
            pub.undeclare()
        self._pubs.clear()
