"""Zenoh session set-up in one place (zenoh 1.x Python API).

`build_config` reads an optional JSON5 file, then applies `--connect/--listen/--mode`
overrides; multicast scouting is off unless the file turns it on (oda's peers find each
other through explicit endpoints). `open_session` is a context manager that always closes
the session (an unclosed session with callbacks hangs the interpreter at exit) and, when
endpoints to connect are given, waits up to `connect_timeout_s` for a peer that is not up
yet. Lost links are re-dialled by Zenoh itself (connect/retry), so a process whose peer
restarts reconnects without help.
"""

from __future__ import annotations

import json
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import json5
import zenoh

MODES = ("peer", "client", "router")
PROTOCOLS = ("tcp", "udp", "tls", "quic", "ws", "unixsock-stream")
# Re-dial a lost or absent peer quickly: a restarted learner is back within about a second.
# Where the learner listens and actors connect when neither a config file nor
# --connect/--listen says otherwise: one machine, loopback (oda up uses a free port instead).
DEFAULT_PORT = 7447
DEFAULT_ENDPOINT = f"tcp/127.0.0.1:{DEFAULT_PORT}"
RETRY = {"period_init_ms": 100, "period_max_ms": 1000, "period_increase_factor": 2}


class ZenohSetupError(RuntimeError):
    """A bad option or a peer that did not come up in time (message names the value)."""


@dataclass(frozen=True)
class ZenohOptions:
    """Everything a command line says about the Zenoh session."""

    config_file: Path | None = None
    """A Zenoh JSON5 config file, applied first."""
    connect: tuple[str, ...] = ()
    """Endpoints to connect to (override the file's), e.g. tcp/10.0.0.5:7447."""
    listen: tuple[str, ...] = ()
    """Endpoints to listen on (override the file's), e.g. tcp/0.0.0.0:7447."""
    mode: str | None = None
    """peer, client or router; None keeps the file's (Zenoh's default: peer)."""
    connect_timeout_s: float = 10.0
    """With connect endpoints: how long `open_session` waits for the first peer (0: no wait)."""

    @classmethod
    def from_cli(
        cls,
        config_file: Path | None = None,
        connect: list[str] | None = None,
        listen: list[str] | None = None,
        mode: str | None = None,
        connect_timeout_s: float = 10.0,
        default_connect: tuple[str, ...] = (),
        default_listen: tuple[str, ...] = (),
    ) -> ZenohOptions:
        """From the shared CLI options (common/options.py); checks endpoints and mode.

        `default_connect` / `default_listen` apply only when neither a config file nor
        --connect/--listen is given (learner: listen on DEFAULT_ENDPOINT; actors and
        `oda metrics`: connect to it).
        """
        if config_file is None and not connect and not listen:
            connect, listen = list(default_connect), list(default_listen)
        opts = cls(config_file, tuple(connect or ()), tuple(listen or ()), mode, connect_timeout_s)
        build_config(opts)  # raises ZenohSetupError naming a bad value, before anything starts
        return opts


def check_endpoint(endpoint: str) -> str:
    """Return `endpoint` if it looks like `<proto>/<address>`, else raise naming it."""
    proto, _, addr = endpoint.partition("/")
    if proto not in PROTOCOLS or not addr:
        raise ZenohSetupError(
            f"bad Zenoh endpoint {endpoint!r}: expected <proto>/<address>, e.g. tcp/127.0.0.1:7447"
        )
    return endpoint


def _file_settings(path: Path) -> dict:
    try:
        data = json5.loads(Path(path).read_text())
    except (OSError, ValueError) as exc:
        raise ZenohSetupError(f"cannot read Zenoh config {path}: {exc}") from None
    if not isinstance(data, dict):
        raise ZenohSetupError(f"Zenoh config {path} is not a JSON5 object")
    return data


def build_config(opts: ZenohOptions) -> zenoh.Config:
    """File first, then oda's defaults where the file is silent, then the CLI overrides."""
    file = _file_settings(opts.config_file) if opts.config_file else {}
    conf = zenoh.Config.from_file(str(opts.config_file)) if opts.config_file else zenoh.Config()
    if "multicast" not in file.get("scouting", {}):
        conf.insert_json5("scouting/multicast/enabled", "false")
    if "retry" not in file.get("connect", {}):
        conf.insert_json5("connect/retry", json.dumps(RETRY))
    if opts.mode is not None:
        if opts.mode not in MODES:
            raise ZenohSetupError(f"bad Zenoh mode {opts.mode!r}: one of {', '.join(MODES)}")
        conf.insert_json5("mode", json.dumps(opts.mode))
    if opts.connect:
        conf.insert_json5(
            "connect/endpoints", json.dumps([check_endpoint(e) for e in opts.connect])
        )
    if opts.listen:
        conf.insert_json5("listen/endpoints", json.dumps([check_endpoint(e) for e in opts.listen]))
    mode = opts.mode or file.get("mode", "peer")
    if (
        mode == "client"
        and opts.connect_timeout_s > 0
        and "timeout_ms" not in file.get("connect", {})
    ):
        # A client's open fails at once when its router is absent; let Zenoh keep trying.
        # A config file's own timeout (deploy/: -1, wait for ever) wins over the CLI default.
        conf.insert_json5("connect/timeout_ms", json.dumps(int(opts.connect_timeout_s * 1000)))
    return conf


def has_peer(session: zenoh.Session) -> bool:
    """Whether the session is linked to at least one other peer or router."""
    info = session.info
    return bool(info.peers_zid() or info.routers_zid())


def wait_for_peer(session: zenoh.Session, timeout_s: float, poll_s: float = 0.02) -> bool:
    """Poll until the session has a peer or router; False after `timeout_s`."""
    deadline = time.monotonic() + timeout_s
    while not has_peer(session):
        if time.monotonic() >= deadline:
            return False
        time.sleep(poll_s)
    return True


def _configured_connect(conf: zenoh.Config) -> list[str]:
    raw = conf.get_json("connect/endpoints")
    value = json.loads(raw) if isinstance(raw, str) else raw
    if isinstance(value, dict):  # per-mode form {peer: [...], client: [...]}
        value = [e for v in value.values() for e in (v or [])]
    return list(value or [])


@contextmanager
def open_session(opts: ZenohOptions) -> Iterator[zenoh.Session]:
    """Open a session from `opts`, wait for a peer if it has somewhere to connect, always close."""
    conf = build_config(opts)
    try:
        session = zenoh.open(conf)
    except zenoh.ZError as exc:
        raise ZenohSetupError(f"cannot open Zenoh session: {exc}") from None
    try:
        endpoints = _configured_connect(conf)
        if (
            endpoints
            and opts.connect_timeout_s > 0
            and not wait_for_peer(session, opts.connect_timeout_s)
        ):
            raise ZenohSetupError(
                f"no peer reachable at {', '.join(endpoints)} within {opts.connect_timeout_s:g} s"
            )
        yield session
    finally:
        session.close()


def loopback(port: int) -> str:
    """The loopback TCP endpoint on `port` (oda up's embedded default)."""
    return f"tcp/127.0.0.1:{port}"


def free_port() -> int:
    """A TCP port free on loopback right now (for tests and `oda up`)."""
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])
