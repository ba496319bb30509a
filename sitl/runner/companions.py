"""The runner's companion processes: one per vehicle (``python -m companion``, as
deployed), or ``K`` companions per process (``python -m sitl.hosting.host``,
``--companions-per-process K``, for simulation).

Each vehicle gets a handle with ``poll()`` (its companion's exit code, None while
it flies) and ``kill()``: a hosted companion's exit code is in the report it
writes when it finishes (its host may fly on), or its host's exit code.
"""

from __future__ import annotations

import json
import subprocess
import sys

from companion.core.step import compile_ahead
from sitl.mission import companion_requests
from sitl.runner.forkserver import ForkServer
from sitl.ports import embedded_zenoh_endpoints


def process_groups(n: int, per_process: int) -> list[list[int]]:
    """Vehicle indices per process, in order: ``per_process`` each, the last fewer."""
    k = max(1, int(per_process))
    return [list(range(i, min(i + k, n))) for i in range(0, n, k)]


class VehicleHandle:
    """One vehicle's companion: its own process, or its place in a host."""

    def __init__(self, proc, report=None, hosted: bool = False):
        self.proc, self.report, self.hosted = proc, report, hosted

    def poll(self):
        if self.hosted and self.report is not None and self.report.exists():
            try:
                return int(json.loads(self.report.read_text())["exit_code"])
            except (OSError, ValueError, KeyError, TypeError):
                pass  # being written: the host's code, or still flying
        return self.proc.poll()

    def kill(self) -> None:
        self.proc.kill()


def spawn_companions(mission, mission_file, groups, ports, lockstep, reports, zenoh_base, log_dir,
                     busy_wait_s, autopilots, embedded_zenoh: bool, module: str = "companion", sysids=None,
                     serial=None, forks: ForkServer | None = None):
    """Start the companion processes; (the processes, one VehicleHandle per vehicle).
    ``module``: the one-per-process entry point (a test may wrap it, e.g. to slow it);
    ``sysids``: each vehicle's autopilot system id, its companion's --target-system;
    ``serial``: per vehicle, the (device, baud) of its serial link, or None (its UDP port);
    ``forks``: a fork server (started with the mission: its kernel loaded) they are forked
    from, else each is its own ``python -m`` process."""
    spec = mission.spec
    ids = mission.vehicle_ids
    if forks is None and mission.flight.companion.control_step != "numpy":
        compile_ahead(mission)  # numba's cache warm before N companions start
    procs, handles = [], [None] * len(ids)
    for g, members in enumerate(groups):
        asks = [companion_requests(mission, ids[i]) for i in members]
        hosted = len(members) > 1 or any(a.partitions for a in asks)  # a host applies partitions
        cmd = [sys.executable, "-m", "sitl.hosting.host" if hosted else module, "--mission", str(mission_file)]
        for i in members:
            line = None if serial is None else serial[i]
            if line is None:
                cmd += ["--vehicle", ids[i], "--mavlink", f"udpin:{spec.sitl.bind_address}:{ports[i]}"]
            elif hosted:  # a host takes a --mavlink per vehicle: pymavlink's DEVICE,BAUD
                cmd += ["--vehicle", ids[i], "--mavlink", f"{line[0]},{line[1]}"]
            else:
                cmd += ["--vehicle", ids[i], "--mavlink", line[0], "--baud", str(line[1])]
            if sysids is not None:
                cmd += ["--target-system", str(sysids[i])]
        if lockstep:
            cmd.append("--lockstep")
            if not all(a.lockstep_wait for a in asks):
                cmd.append("--no-peer-wait")
        if spec.sitl.signing_key_file is not None:
            cmd += ["--signing-key", spec.sitl.signing_key_file]
        autopilot = autopilots[members[0]]
        if autopilot != "px4":
            cmd += ["--autopilot", autopilot]
        if autopilot == "ardupilot":  # as a user flying ArduCopter does: thrust must mean thrust
            cmd.append("--set-guid-options")
        if busy_wait_s > 0:
            cmd += ["--busy-wait", f"{busy_wait_s:g}"]
        if hosted:
            if reports[members[0]] is not None:
                cmd += ["--report-dir", str(reports[members[0]].parent)]
            if log_dir is not None:
                cmd += ["--log-dir", str(log_dir)]
        elif reports[members[0]] is not None:
            cmd += ["--report", str(reports[members[0]])]
        if embedded_zenoh:  # embedded: arrange loopback endpoints, one Zenoh session per process
            listen, connect = embedded_zenoh_endpoints(zenoh_base, g)
            cmd += [a for ep in listen for a in ("--zenoh-listen", ep)]
            cmd += [a for ep in connect for a in ("--zenoh-connect", ep)]
        out = None
        if log_dir is not None:  # a host's companions write their own logs; its own output here
            name = f"companion_{ids[members[0]]}.log" if not hosted else \
                f"companion_host_{ids[members[0]]}-{ids[members[-1]]}.log"
            out = open(log_dir / name, "w", encoding="utf-8")
        try:
            if forks is not None:
                proc = forks.spawn(cmd[2], cmd[3:], None if out is None else out.name)
            else:
                proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=out, stderr=out)
        finally:
            if out is not None:
                out.close()
        procs.append(proc)
        for i in members:
            handles[i] = VehicleHandle(proc, reports[i], hosted)
    return procs, handles
