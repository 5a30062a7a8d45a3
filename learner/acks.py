"""Acks for the actors' credit windows (docs/PROTOCOL.md, "learner side").

For every chunk received from actor A (new or duplicate) the learner owes A an ack of the
highest seq received from A's current stream (incarnation), with A's credit (how many
chunks beyond it A may have in flight). Acks are cumulative, so one
`Ack{actor, seq, credit}` per actor per drain of the inbox is enough: `note` while
draining, `flush` after. A credit that changes without a new chunk (staged chunks went
into the replay buffer) is noted too, and `flush` skips an ack identical to the last one
sent unless a chunk asked for it (a resend must be answered even if nothing changed).
"""

from __future__ import annotations

import zenoh

from common import keys, wire

MAX_PUBLISHERS = 4096  # actors come and go: the cache of declared publishers stays bounded


class AckSender:
    def __init__(self, session: zenoh.Session, run: str) -> None:
        self.session, self.run = session, run
        self._pending: dict[str, tuple[int, int | None, bool]] = {}
        self._last: dict[str, tuple[int, int | None]] = {}
        self._pubs: dict[str, zenoh.Publisher] = {}
        self.sent = 0

    def note(self, actor: str, seq: int, credit: int | None = None, force: bool = True) -> None:
        """`actor`'s stream has now received every chunk up to `seq` (the latest note wins);
        `force`: send even if it repeats the last ack (a chunk arrived and awaits it)."""
        was = self._pending.get(actor)
        self._pending[actor] = (seq, credit, force or (was is not None and was[2]))

    def flush(self) -> None:
        """Put one cumulative ack per actor noted since the last flush."""
        for actor, (seq, credit, force) in self._pending.items():
            if not force and self._last.get(actor) == (seq, credit):
                continue
            pub = self._pubs.get(actor)
            if pub is None:
                if len(self._pubs) >= MAX_PUBLISHERS:
                    self.close()
                pub = self._pubs[actor] = self.session.declare_publisher(keys.ack(self.run, actor))
            pub.put(wire.encode(wire.Ack(actor=actor, seq=seq, credit=credit)))
            self._last[actor] = (seq, credit)
            self.sent += 1
        self._pending.clear()

    def close(self) -> None:
        for pub in self._pubs.values():
            pub.undeclare()
        self._pubs.clear()
        self._last.clear()
