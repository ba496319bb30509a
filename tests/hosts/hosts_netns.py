"""Hosts made of Linux network namespaces, with veth links between them: real network
hops (a kernel TCP/IP stack per host, addresses only inside the namespaces).

Needs root and iproute2's ``ip``; :func:`cannot_make_namespaces` says why not.
Every name carries a per-run token, so runs side by side do not collide, and
:meth:`Network.close` removes what was made (processes first, then the namespaces,
whose veth ends go with them), also after a failure half-way through.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import secrets
import shutil
import signal
import subprocess
import time

CLONE_NEWNET = 0x40000000
_libc = ctypes.CDLL(None, use_errno=True)


def _ip(*args: str) -> None:
    r = subprocess.run(["ip", *args], capture_output=True, text=True, timeout=10)
    if r.returncode != 0:
        raise OSError(f"ip {' '.join(args)}: {r.stderr.strip() or r.returncode}")


def cannot_make_namespaces() -> str | None:
    """None if network namespaces can be made here, else the reason."""
    if os.geteuid() != 0:
        return "network namespaces need root (ip netns add); run the hosts tests as root"
    if shutil.which("ip") is None:
        return "no 'ip' command (iproute2) to make network namespaces"
    name = f"qsprobe{secrets.token_hex(3)}"
    try:
        _ip("netns", "add", name)
    except OSError as exc:
        return f"cannot make a network namespace: {exc}"
    with contextlib.suppress(OSError):
        _ip("netns", "del", name)
    return None


@contextlib.contextmanager
def _inside(netns: str):
    """The calling thread in ``netns`` (processes it starts stay there), then back."""
    own = os.open("/proc/thread-self/ns/net", os.O_RDONLY)
    target = os.open(f"/run/netns/{netns}", os.O_RDONLY)
    try:
        if _libc.setns(target, CLONE_NEWNET) != 0:
            raise OSError(ctypes.get_errno(), f"setns into {netns}")
        try:
            yield
        finally:
            if _libc.setns(own, CLONE_NEWNET) != 0:  # never leave the test runner elsewhere
                raise OSError(ctypes.get_errno(), "setns back to the test's own namespace")
    finally:
        os.close(target)
        os.close(own)


class Host:
    def __init__(self, name: str, netns: str):
        self.name, self.netns = name, netns
        self.addresses: dict[str, str] = {}  # the other host's name -> this host's address on that link

    @contextlib.contextmanager
    def inside(self):
        """Processes started in this block run on this host (its network namespace)."""
        with _inside(self.netns):
            yield

    def pids(self) -> list[int]:
        r = subprocess.run(["ip", "netns", "pids", self.netns], capture_output=True, text=True, timeout=10)
        return [int(p) for p in r.stdout.split()]


class Network:
    """Hosts by name, each a namespace with loopback up; :meth:`link` joins two."""

    def __init__(self):
        self.token = secrets.token_hex(3)
        self.hosts: dict[str, Host] = {}
        self._links = 0

    def add_host(self, name: str) -> Host:
        netns = f"qs{self.token}{name.lower()}"
        _ip("netns", "add", netns)
        host = self.hosts[name] = Host(name, netns)
        _ip("-n", netns, "link", "set", "lo", "up")
        return host

    def link(self, a: str, b: str) -> str:
        """A veth pair between hosts a and b on subnet 10.77.k.0/24 (b is .1, a is .2); the
        interfaces are made inside the namespaces, never in the test's own."""
        self._links += 1
        k = self._links
        ha, hb = self.hosts[a], self.hosts[b]
        ia, ib = f"qs{self.token}{k}a", f"qs{self.token}{k}b"
        _ip("link", "add", ia, "netns", ha.netns, "type", "veth", "peer", "name", ib, "netns", hb.netns)
        for host, ifname, addr in ((ha, ia, f"10.77.{k}.2"), (hb, ib, f"10.77.{k}.1")):
            _ip("-n", host.netns, "addr", "add", f"{addr}/24", "dev", ifname)
            _ip("-n", host.netns, "link", "set", ifname, "up")
        ha.addresses[b], hb.addresses[a] = f"10.77.{k}.2", f"10.77.{k}.1"
        return hb.addresses[a]

    def close(self) -> None:
        """Stop what still runs on the hosts (our own children: TERM, then KILL after 5 s),
        then remove the namespaces and with them their veth ends."""
        for host in self.hosts.values():
            for pid in host.pids():
                with contextlib.suppress(ProcessLookupError):
                    os.kill(pid, signal.SIGTERM)
        deadline = time.monotonic() + 5
        for host in self.hosts.values():
            while host.pids() and time.monotonic() < deadline:
                time.sleep(0.05)
            for pid in host.pids():
                with contextlib.suppress(ProcessLookupError):
                    os.kill(pid, signal.SIGKILL)
        errors = []
        for host in self.hosts.values():
            try:
                _ip("netns", "del", host.netns)
            except OSError as exc:
                errors.append(str(exc))
        if errors:
            raise OSError("; ".join(errors))
