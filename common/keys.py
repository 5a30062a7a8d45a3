"""Every Zenoh key expression oda uses, spelled once (DESIGN.md "Key expressions").

All keys live under `oda/<run>/`. Functions that take an `<actor>`, `<replica>` or `<id>`
build the concrete key; the `*_all` functions build the wildcard a subscriber, a
`session.get` or a liveliness query uses. `ack` is oda's addition to DESIGN.md for the
experience credit window (docs/PROTOCOL.md): the learner puts the highest chunk `seq` it
has taken from an actor on `oda/<run>/ack/<actor>`.
"""

from __future__ import annotations

import re

ROOT = "oda"
ROLES = ("actor", "learner", "depthsvc", "supervisor")  # supervisor: oda up, oda actor --count N

# One key chunk: no '/', no wildcards or Zenoh's reserved characters ('*', '$', '?', '#').
_CHUNK = re.compile(r"^[A-Za-z0-9_.\-:@+=,]+$")


def check_name(name: str, what: str = "name") -> str:
    """Return `name` if it is a valid single key chunk, else raise ValueError naming it."""
    if not isinstance(name, str) or not _CHUNK.match(name):
        raise ValueError(
            f"bad {what} {name!r}: use letters, digits and _ . - : @ + = , (no '/', '*', '$', '?', '#')"
        )
    return name


def _base(run: str) -> str:
    return f"{ROOT}/{check_name(run, 'run')}"


def exp(run: str, actor: str) -> str:
    """Experience chunks of one actor (put, actor → learner)."""
    return f"{_base(run)}/exp/{check_name(actor, 'actor')}"


def exp_all(run: str) -> str:
    return f"{_base(run)}/exp/*"


def episodes(run: str, actor: str) -> str:
    """Finished-episode summaries of one actor (put, actor → anyone)."""
    return f"{_base(run)}/episodes/{check_name(actor, 'actor')}"


def episodes_all(run: str) -> str:
    return f"{_base(run)}/episodes/*"


def weights(run: str) -> str:
    """Q-network weights: put by the learner, and its queryable answering the latest."""
    return f"{_base(run)}/weights"


def ack(run: str, actor: str) -> str:
    """Credit-window acknowledgements for one actor (put, learner → actor)."""
    return f"{_base(run)}/ack/{check_name(actor, 'actor')}"


def depth(run: str, replica: str) -> str:
    """One depth-service replica's queryable (request → reply)."""
    return f"{_base(run)}/depth/{check_name(replica, 'replica')}"


def depth_all(run: str) -> str:
    return f"{_base(run)}/depth/*"


def _check_role(role: str) -> str:
    if role not in ROLES:
        raise ValueError(f"bad role {role!r}: one of {', '.join(ROLES)}")
    return role


def metrics(run: str, role: str, ident: str) -> str:
    """One process's metrics queryable (JSON reply)."""
    return f"{_base(run)}/metrics/{_check_role(role)}/{check_name(ident, 'id')}"


def metrics_all(run: str) -> str:
    return f"{_base(run)}/metrics/**"


def alive(run: str, role: str, ident: str) -> str:
    """One process's liveliness token."""
    return f"{_base(run)}/alive/{_check_role(role)}/{check_name(ident, 'id')}"


def alive_all(run: str, role: str | None = None) -> str:
    if role is None:
        return f"{_base(run)}/alive/**"
    return f"{_base(run)}/alive/{_check_role(role)}/*"


def last_chunk(key: str) -> str:
    """The last chunk of a key (`oda/r/exp/actor-3` → `actor-3`): who sent it."""
    return str(key).rsplit("/", 1)[-1]


def role_and_id(key: str) -> tuple[str, str]:
    """`oda/<run>/metrics/<role>/<id>` (or `alive/...`) → (role, id)."""
    parts = str(key).split("/")
    if len(parts) < 5:
        raise ValueError(f"not a metrics/alive key: {key!r}")
    return parts[-2], parts[-1]
