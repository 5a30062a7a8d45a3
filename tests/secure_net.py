"""Test helpers: an in-process oda router and clients on loopback, with security settings."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from pathlib import Path

import zenoh

from common.app import certs, security
from common.app.router import RouterOptions, listening_locators, open_router
from common.zenoh_setup import ZenohOptions, build_config

RUN = "t"


@contextlib.contextmanager
def router(settings: security.Settings, proto: str = "tcp") -> Iterator[tuple[zenoh.Session, str]]:
    """A router on a free loopback port; yields (session, the endpoint clients dial)."""
    session = open_router(RouterOptions(listen=(f"{proto}/127.0.0.1:0",), security=settings))
    try:
        locators = [loc for loc in listening_locators(session) if loc.startswith(proto)]
        assert locators, "the router reported no locator"
        yield session, locators[0]
    finally:
        session.close()


def client_config(
    endpoint: str, settings: security.Settings, timeout_s: float = 5.0
) -> zenoh.Config:
    conf = build_config(
        ZenohOptions(mode="client", connect=(endpoint,), connect_timeout_s=timeout_s)
    )
    return security.apply_settings(conf, settings)


@contextlib.contextmanager
def client(
    endpoint: str, settings: security.Settings, timeout_s: float = 5.0
) -> Iterator[zenoh.Session]:
    session = zenoh.open(client_config(endpoint, settings, timeout_s))
    try:
        yield session
    finally:
        session.close()


def cannot_connect(endpoint: str, settings: security.Settings, timeout_s: float = 1.0) -> bool:
    """True when a client with `settings` is refused (its open fails or it never links).

    Zenoh keeps retrying until `timeout_s`, so a refusal only means something beside a
    client that did connect within the same `timeout_s`: every test pairs the two.
    """
    try:
        session = zenoh.open(client_config(endpoint, settings, timeout_s))
    except zenoh.ZError:
        return True
    try:
        return not session.info.routers_zid()
    finally:
        session.close()


def site(tmp: Path, actors: int = 2) -> dict[str, certs.CertPair]:
    names = ["router", "learner", "depthsvc", "intruder"] + [f"actor-{i}" for i in range(actors)]
    return certs.make_site(tmp, names)


def tls_of(pairs: dict[str, certs.CertPair], name: str | None, mutual: bool) -> security.Settings:
    pair = pairs[name] if name else None
    return security.tls_settings(
        security.TlsFiles(pairs["ca"].cert, pair and pair.cert, pair and pair.key, mutual=mutual)
    )
