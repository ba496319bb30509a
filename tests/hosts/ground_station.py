"""A ground station on each vehicle host of :mod:`hosts_swarm`: a UDP socket on the host's
own 127.0.0.1:14550 (made inside its network namespace), where the SITL's ground-station
links send, as PX4 SITL's do; it keeps every HEARTBEAT: the autopilots' own word on their mode."""

from __future__ import annotations

import select
import socket
import threading
import time

from companion.lib.mavlink.codec import new_codec, reset_parser

GCS_PORT = 14550  # where each SITL's ground-station links send (inside its host's namespace)


class GroundStation:
    """A ground station on each vehicle host (a UDP socket on the host's 14550, bound inside
    its namespace): every HEARTBEAT the SITL's ground-station links send, as (wall time,
    custom_mode, armed) per (host, system id): the autopilots' own word on their mode."""

    def __init__(self, net, hosts):
        self.heartbeats: dict[tuple, list] = {}
        self._socks = {}
        for host in hosts:
            with net.hosts[host].inside():
                sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            sock.bind(("127.0.0.1", GCS_PORT))
            self._socks[sock] = (host, new_codec(255, 190))
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            readable, _, _ = select.select(list(self._socks), [], [], 0.05)
            for sock in readable:
                data = sock.recv(65536)
                host, mav = self._socks[sock]
                now = time.time()
                try:
                    msgs = mav.parse_buffer(data) or []
                except Exception:  # noqa: BLE001 - a bad frame: not ours to judge here
                    msgs = []
                reset_parser(mav)
                with self._lock:
                    for m in msgs:
                        if m.get_type() == "HEARTBEAT":
                            self.heartbeats.setdefault((host, m.get_srcSystem()), []).append(
                                (now, m.custom_mode, bool(m.base_mode & 128)))

    def modes(self, host: str, system: int, after: float = 0.0) -> list:
        """(wall time, custom_mode, armed) of the heartbeats of ``system`` on ``host`` seen after ``after``."""
        with self._lock:
            return [hb for hb in self.heartbeats.get((host, system), []) if hb[0] >= after]

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2)
        for sock in self._socks:
            sock.close()
