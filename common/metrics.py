"""Metrics over Zenoh: every process answers `oda/<run>/metrics/<role>/<id>` with JSON.

`serve_metrics` declares a process's metrics queryable (its reply: the JSON of a flat dict
from a snapshot callable) and its liveliness token `oda/<run>/alive/<role>/<id>`, and
undeclares both on exit. `collect_metrics` is `session.get("oda/<run>/metrics/**")` parsed
into one dict per component: what `oda metrics` prints. Any Zenoh client in any language
can do the same.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass

import zenoh

from common import keys

Snapshot = Callable[[], dict]


def to_json(snapshot: dict) -> bytes:
    """A metrics dict → JSON bytes; non-finite floats become null (JSON has no NaN)."""

    def clean(x: object) -> object:
        if isinstance(x, float) and not math.isfinite(x):
            return None
        if isinstance(x, dict):
            return {str(k): clean(v) for k, v in x.items()}
        if isinstance(x, (list, tuple)):
            return [clean(v) for v in x]
        return x

    return json.dumps(clean(snapshot), default=str).encode()


@contextmanager
def serve_metrics(
    session: zenoh.Session, run: str, role: str, ident: str, snapshot: Snapshot
) -> Iterator[None]:
    """Declare the metrics queryable and the liveliness token for one process.

    `snapshot` runs on a Zenoh thread for each query, so it must be quick and must not
    block (copy a few counters; take no lock the hot loop holds for long).
    """
    key = keys.metrics(run, role, ident)

    def answer(query: zenoh.Query) -> None:
        try:
            body = to_json({"role": role, "id": ident, "time": time.time(), **snapshot()})
        except Exception as exc:  # a broken snapshot must not kill Zenoh's thread
            body = to_json({"role": role, "id": ident, "error": repr(exc)})
        query.reply(key, body, encoding=zenoh.Encoding.APPLICATION_JSON)

    queryable = session.declare_queryable(key, answer)
    token = session.liveliness().declare_token(keys.alive(run, role, ident))
    try:
        yield
    finally:
        token.undeclare()
        queryable.undeclare()


@dataclass(frozen=True)
class ComponentMetrics:
    role: str
    ident: str
    values: dict


def collect_metrics(
    session: zenoh.Session, run: str, timeout_s: float = 2.0
) -> list[ComponentMetrics]:
    """Every component's metrics of `run`, sorted by (role, id); bad replies are skipped."""
    out = []
    replies = session.get(
        keys.metrics_all(run),
        timeout=timeout_s,
        consolidation=zenoh.QueryConsolidation(zenoh.ConsolidationMode.NONE),
    )
    for reply in replies:
        sample = reply.ok
        if sample is None:
            continue
        try:
            values = json.loads(sample.payload.to_bytes())
            role, ident = keys.role_and_id(str(sample.key_expr))
        except ValueError:
            continue
        if isinstance(values, dict):
            out.append(ComponentMetrics(role, ident, values))
    return sorted(out, key=lambda c: (c.role, c.ident))


def alive_components(session: zenoh.Session, run: str, timeout_s: float = 1.0) -> set[str]:
    """`<role>/<id>` of every live token under `oda/<run>/alive/**`."""
    found = set()
    for reply in session.liveliness().get(keys.alive_all(run), timeout=timeout_s):
        if reply.ok is not None:
            role, ident = keys.role_and_id(str(reply.ok.key_expr))
            found.add(f"{role}/{ident}")
    return found
