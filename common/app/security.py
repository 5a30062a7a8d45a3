"""TLS, user/password authentication and access control for oda's Zenoh sessions.

Everything here produces *settings*: a flat map from a Zenoh config path
(`transport/link/tls/root_ca_certificate`) to its JSON value, so that the same settings
can be applied to a live `zenoh.Config` (`apply_settings`) or written out as a JSON5 file
(`as_document`). The config paths are those of eclipse-zenoh 1.10.2 (its default config
lists them: `transport/link/tls/*`, `transport/auth/usrpwd/*`, `access_control`).

Access control is enforced by the router that every other process connects to as a
client. Default deny; each identity may:

- everyone: receive anything under `oda/<run>/` from the router (egress), subscribe,
  query and watch liveliness (ingress) — asking is harmless, writing is what is guarded;
- `learner*`: put the weights, the credit acks, answer weights queries, its metrics;
- `depthsvc*`: declare and answer depth queryables, its metrics;
- `actor-<id>`: put only `exp/<id>`, `episodes/<id>` (and `<id>-<k>` for a process that
  runs several simulators under one credential), its own metrics and liveliness token;
- `observer*`: read only (`oda metrics`, `oda top`).

An identity is a usrpwd user name or a certificate common name (`identify_by`).
"""

from __future__ import annotations

import json
import secrets
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import zenoh

ALL_MESSAGES = (
    "put",
    "delete",
    "declare_subscriber",
    "query",
    "declare_queryable",
    "reply",
    "liveliness_token",
    "declare_liveliness_subscriber",
    "liveliness_query",
)
ASK_MESSAGES = ("declare_subscriber", "query", "declare_liveliness_subscriber", "liveliness_query")
SERVE_MESSAGES = ("declare_queryable", "reply")
ROLE_PREFIXES = ("learner", "depthsvc", "actor", "observer")
IDENTIFY_BY = {"username": "usernames", "cert": "cert_common_names"}

Settings = dict[str, Any]


@dataclass(frozen=True)
class TlsFiles:
    """The PEM files of one node's TLS identity (see `common.app.certs`)."""

    ca: Path
    """CA certificate that signs every oda node (verifies the other side)."""
    cert: Path | None = None
    """This node's certificate: needed to listen, and to connect under mutual TLS."""
    key: Path | None = None
    """This node's private key (PKCS#8 PEM)."""
    mutual: bool = False
    """Mutual TLS: a listener demands a CA-signed client certificate, and a connecting node
    presents its own (Zenoh sends no client certificate unless `enable_mtls` is true)."""
    verify_name: bool = True
    """A connecting node checks that the listener's certificate names the address dialled."""


@dataclass(frozen=True)
class AclRoles:
    """Who is who, by identity (usrpwd user or certificate common name)."""

    learners: tuple[str, ...] = ()
    depth_services: tuple[str, ...] = ()
    actors: tuple[str, ...] = ()
    observers: tuple[str, ...] = ()


def tls_settings(tls: TlsFiles) -> Settings:
    """Zenoh 1.10 TLS link settings; the same identity serves listening and connecting."""
    if (tls.cert is None) != (tls.key is None):
        raise ValueError("TLS: give both a certificate and its key, or neither")
    if tls.mutual and tls.cert is None:
        raise ValueError("mutual TLS needs this node's certificate and key")
    prefix = "transport/link/tls/"
    out: Settings = {
        prefix + "root_ca_certificate": str(tls.ca),
        prefix + "enable_mtls": tls.mutual,
        prefix + "verify_name_on_connect": tls.verify_name,
    }
    if tls.cert is not None:
        for side in ("listen", "connect"):
            out[f"{prefix}{side}_certificate"] = str(tls.cert)
            out[f"{prefix}{side}_private_key"] = str(tls.key)
    return out


def usrpwd_settings(
    user: str | None = None, password: str | None = None, users_file: Path | None = None
) -> Settings:
    """User/password authentication: a client's own credentials, a router's user file."""
    if (user is None) != (password is None):
        raise ValueError("usrpwd: give both a user and a password, or neither")
    prefix = "transport/auth/usrpwd/"
    out: Settings = {}
    if user is not None:
        out[prefix + "user"], out[prefix + "password"] = user, password
    if users_file is not None:
        out[prefix + "dictionary_file"] = str(users_file)
    return out


def write_users_file(path: Path, names: list[str]) -> dict[str, str]:
    """Write a Zenoh usrpwd dictionary (`user:password` lines, owner-only).

    Names already in the file keep their password (re-running never locks a host out);
    new names get a random one.
    """
    users = read_users_file(path) if path.exists() else {}
    users |= {name: secrets.token_urlsafe(18) for name in names if name not in users}
    path.parent.mkdir(parents=True, exist_ok=True)
    path.touch(mode=0o600, exist_ok=True)
    path.chmod(0o600)
    path.write_text("".join(f"{u}:{p}\n" for u, p in users.items()))
    return users


def read_users_file(path: Path) -> dict[str, str]:
    """Parse a usrpwd dictionary file into {user: password}."""
    users = {}
    for line in Path(path).read_text().splitlines():
        if line.strip():
            user, sep, password = line.partition(":")
            if not sep:
                raise ValueError(f"{path}: line {line!r} is not user:password")
            users[user.strip()] = password.strip()
    return users


def roles_from_names(names: list[str]) -> AclRoles:
    """Sort identities into roles by name: `learner*`, `depthsvc*`, `actor*`, `observer*`."""
    buckets: dict[str, list[str]] = {p: [] for p in ROLE_PREFIXES}
    for name in names:
        prefix = next((p for p in ROLE_PREFIXES if name.startswith(p)), None)
        if prefix is not None:  # other names (e.g. "router") get no permissions at all
            buckets[prefix].append(name)
    return AclRoles(*(tuple(buckets[p]) for p in ROLE_PREFIXES))


def _rule(rule_id: str, flows: list[str], messages: tuple[str, ...], keys: list[str]) -> dict:
    return {
        "id": rule_id,
        "permission": "allow",
        "flows": flows,
        "messages": list(messages),
        "key_exprs": keys,
    }


def _own(base: str, section: str, ident: str) -> list[str]:
    # `<id>-$*`: one credential for a process whose simulators are `<id>-0`, `<id>-1`, ...
    return [f"{base}/{section}/{ident}", f"{base}/{section}/{ident}-$*"]


def _identity_rules(base: str, roles: AclRoles) -> dict[str, list[dict]]:
    """Each identity's write rules (ingress), keyed by identity."""
    out: dict[str, list[dict]] = {}
    for name in roles.learners:
        out[name] = [
            _rule(
                f"{name}/put", ["ingress"], ("put", "delete"), [f"{base}/weights", f"{base}/ack/*"]
            ),
            _rule(
                f"{name}/serve",
                ["ingress"],
                SERVE_MESSAGES,
                [f"{base}/weights", f"{base}/metrics/learner/*"],
            ),
            _rule(f"{name}/alive", ["ingress"], ("liveliness_token",), [f"{base}/alive/learner/*"]),
        ]
    for name in roles.depth_services:
        out[name] = [
            _rule(
                f"{name}/serve",
                ["ingress"],
                SERVE_MESSAGES,
                [f"{base}/depth/*", f"{base}/metrics/depthsvc/*"],
            ),
            _rule(
                f"{name}/alive", ["ingress"], ("liveliness_token",), [f"{base}/alive/depthsvc/*"]
            ),
        ]
    for name in roles.actors:
        out[name] = [
            _rule(
                f"{name}/put",
                ["ingress"],
                ("put",),
                _own(base, "exp", name) + _own(base, "episodes", name),
            ),
            _rule(f"{name}/serve", ["ingress"], SERVE_MESSAGES, _own(base, "metrics/actor", name)),
            _rule(
                f"{name}/alive", ["ingress"], ("liveliness_token",), _own(base, "alive/actor", name)
            ),
        ]
    for name in roles.observers:
        out[name] = []
    return out


def access_control(run: str, roles: AclRoles, identify_by: str = "username") -> dict:
    """The router's `access_control` section for run `run` ("*": every run)."""
    if identify_by not in IDENTIFY_BY:
        raise ValueError(f"bad identify_by {identify_by!r}: one of {', '.join(IDENTIFY_BY)}")
    base = f"oda/{run}"
    common = [
        _rule("deliver", ["egress"], ALL_MESSAGES, [f"{base}/**"]),
        _rule("ask", ["ingress"], ASK_MESSAGES, [f"{base}/**"]),
    ]
    rules, subjects, policies = list(common), [], []
    for name, own_rules in _identity_rules(base, roles).items():
        rules += own_rules
        subjects.append({"id": name, IDENTIFY_BY[identify_by]: [name]})
        policies.append(
            {
                "id": name,
                "subjects": [name],
                "rules": ["deliver", "ask"] + [r["id"] for r in own_rules],
            }
        )
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    }


def acl_settings(run: str, roles: AclRoles, identify_by: str = "username") -> Settings:
    return {"access_control": access_control(run, roles, identify_by)}


def apply_settings(conf: zenoh.Config, settings: Settings) -> zenoh.Config:
    """Write each setting into a live Zenoh config (Zenoh checks the path and the type)."""
    for path, value in settings.items():
        try:
            conf.insert_json5(path, json.dumps(value))
        except zenoh.ZError as exc:
            raise ValueError(f"bad Zenoh setting {path}={value!r}: {exc}") from None
    return conf


def as_document(settings: Settings) -> dict:
    """Nest flat settings (`a/b/c: v`) into a config document (`{a: {b: {c: v}}}`)."""
    doc: dict = {}
    for path, value in settings.items():
        *parents, leaf = path.split("/")
        node = doc
        for part in parents:
            node = node.setdefault(part, {})
        node[leaf] = value
    return doc
