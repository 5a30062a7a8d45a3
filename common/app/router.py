"""`oda router`: a Zenoh router inside oda's own process, for sites without `zenohd`.

The Python Zenoh API opens a session in router mode: it listens, routes between every
client and peer that connects, and, with the settings from `common.app.security`, is the
place where TLS, user/password authentication and access control are enforced. Other
oda processes connect to it as clients (`--mode client --connect tls/<host>:7447`) and
wait for it when it is not up yet (`common.zenoh_setup`).
"""

from __future__ import annotations

import json
import signal
import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import zenoh

from common.app import security
from common.zenoh_setup import ZenohOptions, ZenohSetupError, build_config

DEFAULT_LISTEN = ("tcp/0.0.0.0:7447",)


@dataclass(frozen=True)
class RouterOptions:
    """What `oda router` was asked for."""

    config_file: Path | None = None
    """A Zenoh JSON5 config file (e.g. deploy/router.json5), applied first."""
    listen: tuple[str, ...] = ()
    """Endpoints to listen on; none here and none in the file: tcp/0.0.0.0:7447."""
    security: security.Settings = field(default_factory=dict)
    """TLS / usrpwd / access-control settings, applied over the file's."""


def _file_listens(config_file: Path | None) -> bool:
    if config_file is None:
        return False
    conf = zenoh.Config.from_file(str(config_file))
    raw = json.loads(conf.get_json("listen/endpoints"))
    # Zenoh's default is the per-mode map {router: [...], peer: [...]}; a file's own list is a list.
    return isinstance(raw, list) and bool(raw)


def router_config(opts: RouterOptions) -> zenoh.Config:
    """The file, then oda's defaults, then --listen, router mode and the security settings."""
    listen = opts.listen or (() if _file_listens(opts.config_file) else DEFAULT_LISTEN)
    conf = build_config(
        ZenohOptions(
            config_file=opts.config_file, listen=listen, mode="router", connect_timeout_s=0
        )
    )
    # Read-only admin space, so that the router can tell where it really listens (port 0).
    conf.insert_json5(
        "adminspace", json.dumps({"enabled": True, "permissions": {"read": True, "write": False}})
    )
    return security.apply_settings(conf, opts.security)


def open_router(opts: RouterOptions) -> zenoh.Session:
    """Open the router session (raises ZenohSetupError with Zenoh's reason on failure)."""
    conf = router_config(opts)
    try:
        return zenoh.open(conf)
    except zenoh.ZError as exc:
        raise ZenohSetupError(f"cannot start the router: {exc}") from None


def listening_locators(session: zenoh.Session, conf_listen: tuple[str, ...] = ()) -> list[str]:
    """Where the router listens, from its own admin space (real ports, even for port 0)."""
    try:
        for reply in session.get(f"@/{session.zid()}/router", timeout=2.0):
            if reply.ok is not None:
                return list(json.loads(reply.ok.payload.to_string()).get("locators", []))
    except zenoh.ZError:
        pass
    return list(conf_listen)


def describe_security(settings: security.Settings) -> str:
    """One line saying which protections are on."""
    parts = []
    if "transport/link/tls/root_ca_certificate" in settings:
        mutual = settings.get("transport/link/tls/enable_mtls")
        parts.append("TLS (mutual)" if mutual else "TLS")
    if "transport/auth/usrpwd/dictionary_file" in settings:
        parts.append("user/password")
    acl = settings.get("access_control")
    if acl:
        parts.append(f"access control ({len(acl['subjects'])} identities, default deny)")
    return ", ".join(parts) or "none (plain links, anyone may connect)"


def run_router(
    opts: RouterOptions,
    announce: Callable[[str], None] = print,
    stop: threading.Event | None = None,
) -> None:
    """Run until SIGINT/SIGTERM (or `stop` is set), announcing where it listens."""
    stop = stop or threading.Event()
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, lambda *_: stop.set())
    session = open_router(opts)
    try:
        for locator in listening_locators(session, opts.listen):
            announce(f"oda router listening on {locator}")
        announce(f"zid {session.zid()}; security: {describe_security(opts.security)}")
        announce("connect with: --mode client --connect <one of the endpoints above>; Ctrl-C stops")
        while not stop.wait(0.5):
            pass
    finally:
        session.close()
        announce("oda router stopped")
