"""Free loopback ports for runs side by side (tests, benchmarks)."""

from __future__ import annotations

import errno
import os
import random
import socket


class PortInUseError(OSError):
    """A port the run needs is taken (by another SITL, a ground station, a second run)."""

    def __init__(self, port: int, what: str, kind: str = "UDP"):
        super().__init__(f"{kind} port {port} ({what}) is already in use by another program "
                         f"(a PX4 SITL or a second run?); choose other ports with --port-base PORT")
        self.port = port


def check_free(ports) -> None:
    """Raise :class:`PortInUseError` for the first of ``ports`` ((port, "udp"|"tcp", what), ...)
    that cannot be bound on loopback now."""
    for port, kind, what in ports:
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM if kind == "udp" else socket.SOCK_STREAM)
        if kind != "udp":  # as a listener binds (Zenoh's does): a closed run's TIME_WAIT is no owner
            s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind(("127.0.0.1", port))
        except OSError as exc:
            if exc.errno == errno.EADDRINUSE:
                raise PortInUseError(port, what, kind.upper()) from None
            raise
        finally:
            s.close()


def port_plan_problem(n: int, offboard: int, local: int, gcs: tuple[int, int] | None,
                      from_port_base: bool = False) -> str | None:
    """Why the UDP ports of an ``n``-vehicle run collide, naming the mission fields, or
    None: the companions listen on offboard + i, the SITL sends from local + i and, with
    ``gcs`` = (gcs_port_base, gcs_remote_port), from gcs_port_base + i to the one
    ground-station port. ``from_port_base``: offboard and local came from --port-base."""
    comp = range(offboard, offboard + n)
    where = "--port-base" if from_port_base else "sitl.offboard_port_base"
    if gcs is not None and gcs[1] in comp:
        return (f"sitl.gcs_remote_port: {gcs[1]} is vehicle {gcs[1] - offboard}'s companion port "
                f"({where} {offboard} + {gcs[1] - offboard}): every vehicle's ground-station link would "
                f"reach that companion; expected {where} above {gcs[1]} or at most {gcs[1] - n} for "
                f"{n} vehicles, or sitl.gcs_link: false")
    sitl = [] if from_port_base else [("sitl.local_port_base", local)]  # --port-base: past them
    if gcs is not None:
        sitl.append(("sitl.gcs_port_base", gcs[0]))
    for name, base in sitl:
        if base < offboard + n and offboard < base + n:
            return (f"{name}: {base}-{base + n - 1} (the SITL's ports) overlaps the companions' ports "
                    f"{offboard}-{offboard + n - 1} ({where} {offboard}, {n} vehicles); expected "
                    f"{name} of at least {offboard + n} or at most {offboard - n}")
    return None


ZENOH_PORT_OFFSET = 20  # with --port-base P, vehicle i's Zenoh peer listens on P + 20 + i (TCP)


def embedded_zenoh_endpoints(zenoh_base: int, index: int) -> tuple[list[str], list[str]]:
    """(listen, connect) of vehicle ``index`` in the embedded default: each listens on
    zenoh_base + index and connects to vehicle 0 (gossip scouting does the rest)."""
    return [f"tcp/127.0.0.1:{zenoh_base + index}"], ([f"tcp/127.0.0.1:{zenoh_base}"] if index else [])


def local_port_offset(vehicles: int) -> int:
    """With ``--port-base P`` the SITL sends from P + this + i (past the offboard ports)."""
    return max(40, vehicles)


def gcs_port_offset(vehicles: int) -> int:
    """With ``--port-base P`` (and no ``--gcs-port-base``) the ground-station links send from
    P + this + i: past the SITL's own ports, so runs side by side never share them."""
    return 2 * local_port_offset(vehicles)


def gcs_port_base_for(port_base: int | None, vehicles: int, explicit: int | None = None) -> int | None:
    """Where the ground-station links send from: ``explicit`` if given, else from ``port_base``
    (:func:`gcs_port_offset`), else None (the mission's ``sitl.gcs_port_base``)."""
    if explicit is not None or port_base is None:
        return explicit
    return port_base + gcs_port_offset(vehicles)


PORT_RANGE = (20000, 60000)  # where free_port_base draws from


def worker_port_range() -> tuple[int, int]:
    """PORT_RANGE, or under pytest-xdist this worker's own slice of it (gw0, gw1, ... of
    PYTEST_XDIST_WORKER_COUNT): tests side by side never draw the same base at once, also
    where the ports are bound a second after they were found free."""
    low, high = PORT_RANGE
    worker = os.environ.get("PYTEST_XDIST_WORKER", "")
    try:
        count, k = int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1")), int(worker[2:])
    except ValueError:
        return low, high
    if not worker.startswith("gw") or count <= 1 or not 0 <= k < count:
        return low, high
    span = (high - low) // count
    return low + k * span, low + (k + 1) * span


def free_port_base(vehicles: int = 1) -> int:
    """A base for ``quadswarm run --port-base``: free loopback ports for each vehicle i
    at base+i (MAVLink, UDP), base+20+i (Zenoh, TCP), base+local_port_offset(n)+i (UDP) and
    base+gcs_port_offset(n)+i (UDP, the ground-station links)."""
    local, gcs = local_port_offset(vehicles), gcs_port_offset(vehicles)
    low, high = worker_port_range()
    for _ in range(200):
        base = random.randrange(low, high - gcs - vehicles)
        socks = []
        try:
            for i in range(vehicles):
                for p, kind in ((base + i, socket.SOCK_DGRAM), (base + ZENOH_PORT_OFFSET + i, socket.SOCK_STREAM),
                                (base + local + i, socket.SOCK_DGRAM), (base + gcs + i, socket.SOCK_DGRAM)):
                    s = socket.socket(socket.AF_INET, kind)
                    socks.append(s)
                    s.bind(("127.0.0.1", p))
            return base
        except OSError:
            continue
        finally:
            for s in socks:
                s.close()
    raise RuntimeError("no free loopback ports")
