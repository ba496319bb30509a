"""Helpers for tests over real sockets on loopback: free ports, waits with deadlines, a pymavlink client."""

import os
import random
import socket
import time

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402


def free_port_base(span: int = 50) -> int:
    """A base port with ``span`` free UDP and TCP ports above it."""
    for _ in range(200):
        base = random.randrange(20000, 60000 - span)
        try:
            socks = []
            for p in (base, base + 40):
                for kind in (socket.SOCK_DGRAM, socket.SOCK_STREAM):
                    s = socket.socket(socket.AF_INET, kind)
                    s.bind(("127.0.0.1", p))
                    socks.append(s)
            for s in socks:
                s.close()
            return base
        except OSError:
            for s in socks:
                s.close()
    raise RuntimeError("no free ports")


def wait_for(condition, timeout_s: float, what: str, poll=None):
    """Poll ``condition`` (calling ``poll`` between tries) until true or the deadline."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = condition()
        if value:
            return value
        if poll is not None:
            poll()
        else:
            time.sleep(0.01)
    raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")


class Client:
    """A pymavlink client on the companion's side of one vehicle endpoint."""

    def __init__(self, port: int):
        self.conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=1,
                                               source_component=191)
        self.msgs = []

    def pump(self, timeout=0.02):
        m = self.conn.recv_match(blocking=True, timeout=timeout)
        if m is not None and m.get_type() != "BAD_DATA":
            self.msgs.append(m)
        return m

    def expect(self, mtype, timeout_s=5.0, where=lambda m: True, since=None):
        """The first ``mtype`` message matching ``where`` received from now (or from index ``since``)."""
        start = len(self.msgs) if since is None else since

        def found():
            for m in self.msgs[start:]:
                if m.get_type() == mtype and where(m):
                    return m
            return None
        return wait_for(found, timeout_s, mtype, poll=self.pump)

    def command(self, cmd, *params, timeout_s=5.0):
        """The MAVLink command protocol: resend (confirmation + 1) until acknowledged."""
        p = list(params) + [0.0] * (7 - len(params))
        deadline = time.monotonic() + timeout_s
        for confirmation in range(256):
            self.conn.mav.command_long_send(1, 1, cmd, confirmation, *p)
            try:
                return self.expect("COMMAND_ACK", min(0.5, max(0.05, deadline - time.monotonic())),
                                   where=lambda m: m.command == cmd)
            except AssertionError:
                if time.monotonic() >= deadline:
                    raise
        raise AssertionError("unreachable")

    def close(self):
        self.conn.close()
