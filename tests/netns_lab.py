"""A small network of "hosts" made of Linux network namespaces (needs root and `ip netns`).

Each host is a namespace with one veth interface; the other ends sit in a switch
namespace, enslaved to a bridge. Cutting a host's link sets its switch-side end down:
the host keeps its address and its processes, exactly as when a cable is pulled.
"""

from __future__ import annotations

import os
import shutil
import subprocess
from collections.abc import Sequence

SUBNET = "10.77.{tag}.{host}"


def _ip(*args: str, ns: str | None = None) -> None:
    cmd = ["ip", "netns", "exec", ns, "ip", *args] if ns else ["ip", *args]
    subprocess.run(cmd, check=True, capture_output=True, text=True)


def unavailable_reason() -> str | None:
    """Why this machine cannot build the lab (None when it can)."""
    if os.geteuid() != 0:
        return "network namespaces need root"
    if shutil.which("ip") is None:
        return "the `ip` tool (iproute2) is not installed"
    probe = f"odaprobe{os.getpid() % 100000}"
    try:
        _ip("netns", "add", probe)
    except subprocess.CalledProcessError as exc:
        return f"`ip netns add` is not permitted here: {exc.stderr.strip()}"
    _ip("netns", "del", probe)
    return None


class Lab:
    """Hosts on one bridged /24; `popen` runs a command inside a host."""

    def __init__(self, hosts: Sequence[str]) -> None:
        self.tag = os.getpid() % 200 + 1  # third octet and name suffix: parallel runs differ
        self.switch = f"odasw{self.tag}"
        self.hosts = {h: f"oda{h}{self.tag}" for h in hosts}
        self.addrs = {h: SUBNET.format(tag=self.tag, host=i + 1) for i, h in enumerate(hosts)}
        self.procs: list[subprocess.Popen] = []

    def _port(self, host: str) -> str:
        return f"os{host}{self.tag}"  # switch-side veth end (<= 15 characters)

    def __enter__(self) -> Lab:
        try:
            _ip("netns", "add", self.switch)
            _ip("link", "add", "br0", "type", "bridge", ns=self.switch)
            _ip("link", "set", "br0", "up", ns=self.switch)
            for host, ns in self.hosts.items():
                _ip("netns", "add", ns)
                _ip(
                    "link",
                    "add",
                    "eth0",
                    "netns",
                    ns,
                    "type",
                    "veth",
                    "peer",
                    "name",
                    self._port(host),
                    "netns",
                    self.switch,
                )
                _ip("link", "set", self._port(host), "master", "br0", "up", ns=self.switch)
                _ip("addr", "add", f"{self.addrs[host]}/24", "dev", "eth0", ns=ns)
                _ip("link", "set", "eth0", "up", ns=ns)
                _ip("link", "set", "lo", "up", ns=ns)
        except BaseException:
            self.close()
            raise
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def popen(self, host: str, argv: Sequence[str], **kw) -> subprocess.Popen:
        proc = subprocess.Popen(["ip", "netns", "exec", self.hosts[host], *argv], **kw)
        self.procs.append(proc)
        return proc

    def cut(self, host: str) -> None:
        _ip("link", "set", self._port(host), "down", ns=self.switch)

    def restore(self, host: str) -> None:
        _ip("link", "set", self._port(host), "up", ns=self.switch)

    def close(self) -> None:
        for proc in self.procs:
            if proc.poll() is None:
                proc.terminate()
        for proc in self.procs:
            try:
                proc.wait(5)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        for ns in [*self.hosts.values(), self.switch]:
            subprocess.run(["ip", "netns", "del", ns], capture_output=True)
