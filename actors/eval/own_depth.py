"""`oda eval RUN` in the run's own modality: the depth source it trained on, and a depth
service of its own when that source is the service.

`oda up` records its depth source in `runs/<run>/up.json` (`depth`: gt or svc) and the
depth service's command line (`commands.depthsvc`: its `--backend`, any `--checkpoint`).
Without `--depth`, `oda eval` flies the targets' runs on that source; with `svc` and no
`--connect` / `--zenoh-config`, it starts `oda depthsvc` itself on a free loopback port
(the same backend and checkpoint as the run's), waits for it, and stops it at the end.
`--depth gt|svc` still overrides.

`service_depth_source` gives the recordings (`oda demos record`, `oda imitate`) the same:
the service at `--connect`, or one of their own.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from common.zenoh_setup import ZenohOptions, free_port, loopback, open_session

SERVICE_START_S = 180.0  # the shipped model's ONNX export on a loaded 2-vCPU machine
RUN_CONFIG = "up.json"


class OwnDepthError(RuntimeError):
    """The run's own depth source cannot be told or started; the message says what to do."""


def _run_folder(target: str) -> Path | None:
    """The run folder a target lies in (a run, a checkpoint, a weights file in a run)."""
    from actors.eval.targets import run_folders

    return next((f for f in run_folders(target) if (f / RUN_CONFIG).is_file()), None)


def run_config(target: str) -> dict | None:
    folder = _run_folder(target)
    if folder is None:
        return None
    try:
        doc = json.loads((folder / RUN_CONFIG).read_text())
    except (OSError, ValueError):
        return None
    return doc if isinstance(doc, dict) else None


def own_depth(targets: list[str]) -> tuple[str, str, dict | None]:
    """(depth source, why, the run's up.json) for the targets: their runs' own source when
    they say (and agree), else gt, the simulator's depth."""
    found = {}
    for t in targets:
        doc = run_config(t)
        if doc is not None and doc.get("depth") in ("gt", "svc"):
            found[t] = doc
    sources = {doc["depth"] for doc in found.values()}
    if len(sources) > 1:
        which = ", ".join(f"{t}: {d['depth']}" for t, d in found.items())
        raise OwnDepthError(f"the runs trained on different depth sources ({which}); give --depth")
    if not sources:
        return "gt", "the simulator's depth: no run says otherwise", None
    depth = sources.pop()
    target, doc = next(iter(found.items()))
    return depth, f"the run's own, from {_run_folder(target) / RUN_CONFIG}", doc


def service_args(doc: dict | None) -> list[str]:
    """The run's depth service's `--backend` and `--checkpoint`, from up.json's commands."""
    cmd = ((doc or {}).get("commands") or {}).get("depthsvc") or []
    out: list[str] = []
    for flag in ("--backend", "--checkpoint"):
        if flag in cmd and cmd.index(flag) + 1 < len(cmd):
            out += [flag, str(cmd[cmd.index(flag) + 1])]
    return out


def _wait_for_replica(endpoint: str, run: str, proc: subprocess.Popen, log: Path) -> None:
    from common.metrics import alive_components

    deadline = time.monotonic() + SERVICE_START_S
    with open_session(ZenohOptions(connect=(endpoint,), connect_timeout_s=SERVICE_START_S)) as s:
        while not any(c.startswith("depthsvc/") for c in alive_components(s, run, 0.5)):
            if proc.poll() is not None:
                raise OwnDepthError(f"the depth service exited (code {proc.returncode}); see {log}")
            if time.monotonic() >= deadline:
                raise OwnDepthError(
                    f"the depth service did not answer within {SERVICE_START_S:g} s; see {log}"
                )
            time.sleep(0.2)


@contextmanager
def local_depth_service(run: str, log: Path, extra: list[str]) -> Iterator[str]:
    """`oda depthsvc` on a free loopback port for `run`, until the block ends: its endpoint."""
    endpoint = loopback(free_port())
    cmd = [sys.executable, "-m", "common.app.cli", "depthsvc", "--run", run, "--replica", "eval-0"]
    cmd += ["--listen", endpoint, "--torch-threads", "1", *extra]
    log.parent.mkdir(parents=True, exist_ok=True)
    with log.open("ab") as out:
        proc = subprocess.Popen(cmd, stdout=out, stderr=subprocess.STDOUT, start_new_session=True)
    try:
        try:
            _wait_for_replica(endpoint, run, proc, log)
        except Exception as exc:  # a Zenoh error, say: the service's log says more
            if isinstance(exc, OwnDepthError):
                raise
            raise OwnDepthError(f"the depth service did not come up ({exc}); see {log}") from None
        yield endpoint
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
            try:
                proc.wait(10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()


@contextmanager
def service_depth_source(run: str, connect: list[str], log: Path, component: str) -> Iterator[Any]:
    """A `svc` depth source (actors/svc_depth.py) for a recording: the depth service at
    `connect`, or, when none is given, one started on loopback for as long as the block
    lasts (its output in `log`)."""
    from actors.svc_depth import ServiceDepth

    @contextmanager
    def endpoints() -> Iterator[list[str]]:
        if connect:
            yield connect
        else:
            with local_depth_service(run, log, []) as endpoint:
                yield [endpoint]

    with endpoints() as eps, open_session(ZenohOptions(connect=tuple(eps))) as session:
        source = ServiceDepth(session, run, component)
        try:
            yield source
        finally:
            source.close()


def eval_run_name() -> str:
    """The run name the evaluation's own service serves under (this process's alone)."""
    return f"eval-{os.getpid()}"
