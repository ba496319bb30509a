"""The MAVLink transport: the SITL autopilots in this process, one companion
process per vehicle over real UDP sockets on loopback.

The mission clock starts when every vehicle is armed in OFFBOARD (the
companions start theirs at the next telemetry sample, the same tick); the
series and the summary cover ``duration_s`` from there.
"""

from __future__ import annotations

import os
import subprocess
import time

from companion.lib.mavlink.signing import SigningKeyError, load_key
from sitl.mavlink.serial_link import serial_bauds
from sitl.mavlink.server import SitlServer
from sitl.ports import ZENOH_PORT_OFFSET, check_free, gcs_port_base_for, local_port_offset, port_plan_problem
from sitl.runner.companions import process_groups, spawn_companions
from sitl.runner.forkserver import ForkServer
from sitl.runner.inproc import RunResult
from sitl.runner.mavlink_flight import Flight, RunError, check_children, last_line

CONNECT_TIMEOUT_S = 30.0
BUSY_WAIT_S = 0.002  # lockstep, when every process has a core: poll before sleeping


class PortPlanError(RunError):
    """The mission's ports collide (bad input): named before anything starts."""


def _embedded_zenoh(mission) -> bool:
    z = mission.spec.zenoh
    return not z.listen and not z.connect and z.mode == "peer"


def _check_ports(mission, offboard_base: int, zenoh_base: int, groups) -> None:
    """The companions' ports, before any process starts: a taken one is named (the SITL's
    own ports are named by its transport when it binds them)."""
    ids = mission.vehicle_ids
    ports = [(offboard_base + i, "udp", f"companion {vid}'s MAVLink port") for i, vid in enumerate(ids)]
    if _embedded_zenoh(mission):
        ports += [(zenoh_base + g, "tcp", f"companion {ids[m[0]]}'s Zenoh port") for g, m in enumerate(groups)]
    check_free(ports)


def run_mavlink(mission, mission_file, recorder=None, lockstep: bool = True, speed: float = 1.0,
                port_base: int | None = None, report_dir=None,
                progress=None, on_server=None, companions_per_process: int = 1,
                companion_module: str = "companion") -> tuple[RunResult, dict]:
    """``companions_per_process``: 1, one companion process per vehicle (as deployed), or
    K in each process (:mod:`sitl.hosting.host`); ``companion_module``: the entry point of a
    one-per-process companion (a test may wrap it)."""
    plan = _Plan.of(mission, port_base, companions_per_process, lockstep)
    # the companions' start-up (imports, the control step's kernel) paid once, beside the SITL's;
    # not over serial links: there a forked companion's first reads on its pty stalled up to 2.4 s
    # (2 of 5 lockstep runs here, not understood yet), each is started afresh
    forks = None if any(baud is not None for baud in serial_bauds(mission)) else \
        ForkServer(warm=mission_file if mission.flight.companion.control_step != "numpy" else None)
    try:
        server = _start_server(mission, plan, lockstep, speed, report_dir, progress, on_server)
    except BaseException:
        if forks is not None:
            forks.close()
        raise
    flight = Flight(mission, server, recorder, progress, lockstep, speed, report_dir)
    children = []
    try:
        children, flight.procs = _spawn(mission, mission_file, plan, server, lockstep, report_dir,
                                        companion_module, forks)
        _await_connections(server, flight.procs, mission.vehicle_ids, report_dir)
        flight.await_engaged()
        flight.fly()
    except KeyboardInterrupt:
        flight.interrupted = True
    finally:
        _shut_down(children, server, recorder, forks)
    result = flight.result()
    return result, _links(server, mission.vehicle_ids, report_dir)


class _Plan:
    """Where the run's processes listen and how the SITL waits: checked before anything starts."""

    def __init__(self, groups, offboard_base, local_base, zenoh_base, signing_key, busy_wait_s, gcs_base=None):
        self.groups, self.signing_key, self.busy_wait_s = groups, signing_key, busy_wait_s
        self.offboard_base, self.local_base, self.zenoh_base = offboard_base, local_base, zenoh_base
        self.gcs_base = gcs_base  # None: the mission's sitl.gcs_port_base

    @classmethod
    def of(cls, mission, port_base, companions_per_process: int, lockstep: bool) -> _Plan:
        spec = mission.spec
        n = len(mission.vehicles)
        groups = process_groups(n, companions_per_process)
        if len(groups) < n and any(f.type == "companion_crash" for f in spec.faults):
            raise RunError("faults: companion_crash kills one companion process: it needs "
                           "--companions-per-process 1")
        off = spec.sitl.offboard_port_base if port_base is None else port_base
        loc = spec.sitl.local_port_base if port_base is None else port_base + local_port_offset(n)
        gcs = gcs_port_base_for(port_base, n)  # with --port-base the ground-station links move too
        clash = port_plan_problem(n, off, loc, (spec.sitl.gcs_port_base if gcs is None else gcs,
                                                spec.sitl.gcs_remote_port) if spec.sitl.gcs_link else None,
                                  port_base is not None)
        if clash:
            raise PortPlanError(f"{mission.source}: {clash}")
        key = _signing_key(spec.sitl.signing_key_file)
        # Polling instead of sleeping saves a wake-up per message, but only pays while
        # every process (the SITL and each companion or host of K) has a core of its own,
        # also beside what else runs now (the last minute's load): spinning on shared cores
        # would slow every process of the run.
        busy = BUSY_WAIT_S if lockstep and len(groups) + 1 + round(os.getloadavg()[0]) <= (os.cpu_count() or 1) else 0.0
        zenoh_base = spec.zenoh.port_base if port_base is None else port_base + ZENOH_PORT_OFFSET
        _check_ports(mission, off, zenoh_base, groups)
        return cls(groups, off, loc, zenoh_base, key, busy, gcs)


def _signing_key(path):
    """The MAVLink signing key from ``path``, or None without one."""
    if path is None:
        return None
    try:
        return load_key(path)
    except SigningKeyError as exc:
        raise RunError(str(exc)) from None


def _start_server(mission, plan: _Plan, lockstep, speed, report_dir, progress, on_server) -> SitlServer:
    server = SitlServer(mission, speed=speed, lockstep=lockstep, offboard_port_base=plan.offboard_base,
                        local_port_base=plan.local_base, tlog_dir=report_dir, signing_key=plan.signing_key,
                        busy_wait_s=plan.busy_wait_s, gcs_port_base=plan.gcs_base)
    if on_server is not None:  # e.g. to attach a TickTiming (bench)
        on_server(server)
    ids = mission.vehicle_ids
    if progress is not None:
        server.on_event = lambda i, text: progress.event(
            server.t if server.mission_t0 is None else server.mission_t, f"{ids[i]}: {text}")
    return server


def _spawn(mission, mission_file, plan: _Plan, server, lockstep, report_dir, companion_module, forks):
    """The companion processes: (every child process, each vehicle's process)."""
    ids = mission.vehicle_ids
    reports = [None if report_dir is None else report_dir / f"companion_{vid}.json" for vid in ids]
    return spawn_companions(mission, mission_file, plan.groups, [plan.offboard_base + i for i in range(len(ids))],
                            lockstep, reports, plan.zenoh_base, report_dir, plan.busy_wait_s,
                            [su.autopilot for su in server.setups], _embedded_zenoh(mission),
                            companion_module, [ep.sysid for ep in server.endpoints],
                            [ep.wire.companion_connection() for ep in server.endpoints], forks)


def _await_connections(server, procs, ids, report_dir) -> None:
    """Serve until every companion is heard. A host starts its K companions one after another:
    the wait is for progress, each next companion within CONNECT_TIMEOUT_S of the one before."""
    deadline, seen = time.monotonic() + CONNECT_TIMEOUT_S, 0
    while seen < len(server.endpoints):
        check_children(procs, ids, log_dir=report_dir)
        now_seen = sum(1 for ep in server.endpoints if ep.companion_seen_wall)
        if now_seen > seen:
            deadline, seen = time.monotonic() + CONNECT_TIMEOUT_S, now_seen
        if seen < len(server.endpoints) and time.monotonic() > deadline:
            quiet = [vid for vid, ep in zip(ids, server.endpoints) if not ep.companion_seen_wall]
            last = last_line(report_dir, quiet[0])
            raise RunError(f"companion{'s' if len(quiet) > 1 else ''} {', '.join(quiet[:8])}"
                           f"{', ...' if len(quiet) > 8 else ''} did not connect within {CONNECT_TIMEOUT_S:g} s"
                           + (f" ({quiet[0]}: {last})" if last else ""))
        server.serve_until(time.monotonic() + 0.05)


def _shut_down(children, server, recorder, forks) -> None:
    """End the companion processes (terminate, then kill after 5 s), the fork server, the SITL
    and the recorder."""
    if forks is not None:
        forks.close()
    for p in children:
        if p.poll() is None:
            p.terminate()
    for p in children:
        try:
            p.wait(timeout=5)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()
    try:
        if forks is not None:
            forks.proc.wait(timeout=5)
    except subprocess.TimeoutExpired:
        forks.proc.kill()
    server.close()
    if recorder is not None:
        recorder.close()


def _links(server, ids, report_dir) -> dict:
    """Each vehicle's link counters: the SITL's, and its companion's report (read, then removed)."""
    links = {vid: {"sitl": c} for vid, c in server.counters().items()}
    if report_dir is not None:
        import json
        for vid in ids:
            path = report_dir / f"companion_{vid}.json"
            if path.exists():
                links[vid]["companion"] = json.loads(path.read_text())
                path.unlink()
    return links
