"""``quadswarm preflight MISSION``: the companion's check (``quadswarm companion --check``)
for every vehicle of a mission at once, against the bundled SITL (``--sitl``) or given
endpoints, and one table for the swarm: a row per vehicle and check. With more than one
vehicle each check also says which peers it heard over Zenoh (a missing one is no-go).

Exit codes: 0 every vehicle go, 1 a no-go, 2 bad input, 3 a vehicle without an autopilot.
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from sitl.cli.common import EXIT_BAD_INPUT, EXIT_FAILED, EXIT_PASSED, bad, sigterm_as_interrupt
from sitl.ports import ZENOH_PORT_OFFSET, PortInUseError, embedded_zenoh_endpoints, local_port_offset
from sitl.runner.forkserver import ForkServer

EXIT_NO_AUTOPILOT = 3
START_MARGIN_S = 30.0  # wall: a companion's start-up (imports, a compiled step) besides its own deadlines


def add_parser(sub) -> None:
    p = sub.add_parser(
        "preflight", help="check every vehicle of a mission (never arms): a go/no-go table for the swarm",
        description="Run the companion's preflight check (quadswarm companion --check: readiness to arm, hover "
                    "thrust against the airframe, origin, start position, GUID_OPTIONS, battery, the streams' "
                    "rates, the link's bandwidth, the peers heard over Zenoh) for every vehicle of MISSION, "
                    "and print one table. Never arms, never sends a setpoint or a mode change. Exit 0 only "
                    "when every vehicle is go; 1 a no-go; 2 bad input; 3 a vehicle without an autopilot.")
    p.add_argument("mission", type=Path, help="mission YAML file")
    p.add_argument("--sitl", action="store_true",
                   help="check against the bundled SITL, started here for the check (real time, or --speed)")
    p.add_argument("--speed", type=float, default=1.0, metavar="N", help="--sitl: N times real time (default 1)")
    p.add_argument("--port-base", type=int, default=None, metavar="PORT",
                   help="vehicle i's companion listens on PORT+i (udpin), its Zenoh peer on PORT+20+i, as "
                        "quadswarm run and quadswarm sitl (default: the mission's sitl and zenoh sections)")
    p.add_argument("--mavlink", action="append", default=[], metavar="ID=CONNECTION[,BAUD]",
                   help="vehicle ID's endpoint instead (repeatable): udpin:0.0.0.0:14540, tcp:HOST:5760, "
                        "/dev/ttyUSB0,921600")
    p.add_argument("--vehicles", default=None, metavar="ID[,ID...]", help="check only these (default: all)")
    p.add_argument("--autopilot", choices=("px4", "ardupilot"), default=None,
                   help="the companions' profile (and, with --sitl, the SITL's; default: the SITL's, else px4)")
    p.add_argument("--set-guid-options", action="store_true",
                   help="ardupilot: the companions may set GUID_OPTIONS bit 3 when they fly (then go)")
    p.add_argument("--check-timeout", type=float, default=None, metavar="S",
                   help="each check's deadline (default: the mission's companion.ready_timeout_s)")
    p.add_argument("--heartbeat-timeout", type=float, default=10.0, metavar="S",
                   help="no autopilot heartbeat within S seconds: that vehicle has no autopilot (default 10)")
    p.add_argument("--log-dir", type=Path, default=None, metavar="DIR",
                   help="keep each companion's log and report here (default: a temporary directory)")
    p.add_argument("--json", action="store_true", help="print the rows as JSON instead of the table")


def _endpoints(args, mission, server) -> dict:
    """vehicle id -> (connection, baud or None, target system)."""
    spec, ids = mission.spec, mission.vehicle_ids
    base = spec.sitl.offboard_port_base if args.port_base is None else args.port_base
    out = {}
    for i, vid in enumerate(ids):
        conn, baud, sysid = f"udpin:{spec.sitl.bind_address}:{base + i}", None, 0
        if server is not None:
            ep = server.endpoints[i]
            sysid, line = ep.sysid, ep.wire.companion_connection()
            if line is not None:
                conn, baud = line
        out[vid] = (conn, baud, sysid)
    for item in args.mavlink:
        vid, sep, conn = item.partition("=")
        if not sep or vid not in ids or not conn:
            raise ValueError(f"--mavlink {item!r}: expected ID=CONNECTION[,BAUD] with ID one of {ids}")
        where, _, baud = conn.partition(",")
        if baud and not baud.isdigit():
            raise ValueError(f"--mavlink {item!r}: the baud {baud!r} is not a whole number")
        out[vid] = (where, int(baud) if baud else None, 0)
    return out


def _command(args, mission, vid: str, endpoint, autopilot: str, report: Path, zenoh: tuple) -> list:
    conn, baud, sysid = endpoint
    cmd = [sys.executable, "-m", "companion", "--mission", str(args.mission), "--vehicle", vid,
           "--mavlink", conn, "--target-system", str(sysid), "--check", "--report", str(report),
           "--heartbeat-timeout", f"{args.heartbeat_timeout:g}", "--autopilot", autopilot]
    if baud is not None:
        cmd += ["--baud", str(baud)]
    if args.check_timeout is not None:
        cmd += ["--check-timeout", f"{args.check_timeout:g}"]
    if args.set_guid_options:
        cmd.append("--set-guid-options")
    if mission.spec.sitl.signing_key_file is not None and args.sitl:
        cmd += ["--signing-key", mission.spec.sitl.signing_key_file]
    listen, connect = zenoh
    cmd += [a for ep in listen for a in ("--zenoh-listen", ep)]
    cmd += [a for ep in connect for a in ("--zenoh-connect", ep)]
    return cmd


def _rows_of(proc, report: Path, log: Path) -> tuple[int, list]:
    """A vehicle's exit code and rows: from its report, else one row saying why there is none."""
    try:
        data = json.loads(report.read_text())
        return int(data["exit_code"]), list(data["check"])
    except (OSError, ValueError, KeyError, TypeError):
        pass
    code = proc.returncode
    try:
        last = [ln for ln in log.read_text(errors="replace").splitlines() if ln.strip()][-1:]
    except OSError:
        last = []
    return (EXIT_BAD_INPUT if code == EXIT_BAD_INPUT else EXIT_FAILED), [
        {"check": "companion", "status": "no-go", "figure": f"exited with code {code} without a report"
         + (f": {last[0].strip()}" if last else ""), "change": f"see its log, {log}"}]


def _wait(procs, server, deadline: float) -> None:
    """Until every check has ended (the SITL served meanwhile), or kill what is left at ``deadline``."""
    def done():
        return all(p.poll() is not None for p in procs) or time.monotonic() > deadline
    if server is not None:
        server.run(stop=done)
    else:
        while not done():
            time.sleep(0.05)
    for p in procs:
        if p.poll() is None:
            p.kill()
        p.wait()


def _start_sitl(args, mission):
    from companion.lib.mavlink.signing import SigningKeyError
    from sitl.cli.common import load_signing_key
    from sitl.mavlink.server import SitlServer
    try:
        key = load_signing_key(mission)
    except SigningKeyError as exc:
        raise ValueError(str(exc)) from None
    local = None if args.port_base is None else args.port_base + local_port_offset(len(mission.vehicles))
    try:
        return SitlServer(mission, speed=args.speed, offboard_port_base=args.port_base, local_port_base=local,
                          signing_key=key, autopilot=args.autopilot)
    except PortInUseError as exc:
        raise ValueError(f"quadswarm preflight: {exc}") from None
    except OSError as exc:
        raise ValueError(f"quadswarm preflight: cannot bind the MAVLink endpoints: {exc.strerror}") from None


def main(args) -> int:
    from companion.runtime.preflight import format_table
    from sitl.mission import MissionError, load_mission
    try:
        mission = load_mission(args.mission)
    except MissionError as exc:
        return bad(str(exc))
    ids = mission.vehicle_ids
    chosen = ids if args.vehicles is None else [v.strip() for v in args.vehicles.split(",") if v.strip()]
    if not chosen or any(v not in ids for v in chosen):
        return bad(f"--vehicles {args.vehicles!r}: expected vehicle ids of {ids}")
    if args.check_timeout is not None and not args.check_timeout > 0:
        return bad(f"--check-timeout: {args.check_timeout:g}: expected seconds > 0")
    server = None
    try:
        server = _start_sitl(args, mission) if args.sitl else None
        endpoints = _endpoints(args, mission, server)
    except (ValueError, MissionError) as exc:
        if server is not None:
            server.close()
        return bad(str(exc))
    with tempfile.TemporaryDirectory(prefix="preflight-") as tmp, sigterm_as_interrupt():
        where = args.log_dir or Path(tmp)
        where.mkdir(parents=True, exist_ok=True)
        codes, table = _run_checks(args, mission, chosen, endpoints, server, where)
    if args.json:
        print(json.dumps({"vehicles": table, "exit_codes": codes}, indent=2))
    else:
        print(format_table(table))
    if all(c == EXIT_PASSED for c in codes.values()):
        return EXIT_PASSED
    return EXIT_NO_AUTOPILOT if EXIT_NO_AUTOPILOT in codes.values() else EXIT_FAILED


def _run_checks(args, mission, chosen, endpoints, server, where: Path):
    """Start a check per chosen vehicle, serve the SITL until they end; (codes, rows) by vehicle."""
    spec, ids = mission.spec, mission.vehicle_ids
    z = spec.zenoh
    embedded = not z.listen and not z.connect and z.mode == "peer"
    zbase = z.port_base if args.port_base is None else args.port_base + ZENOH_PORT_OFFSET
    procs, files = [], {}
    forks = ForkServer(warm=args.mission) if len(chosen) > 1 else None  # N checks' start-up paid once
    try:
        for vid in chosen:
            i = ids.index(vid)
            autopilot = args.autopilot or (server.setups[i].autopilot if server is not None else "px4")
            zenoh = embedded_zenoh_endpoints(zbase, i) if embedded and len(ids) > 1 else ((), ())
            report, log = where / f"check_{vid}.json", where / f"companion_{vid}.log"
            report.unlink(missing_ok=True)
            cmd = _command(args, mission, vid, endpoints[vid], autopilot, report, zenoh)
            if forks is not None:
                procs.append(forks.spawn("companion", cmd[3:], log))
            else:
                with open(log, "w", encoding="utf-8") as out:
                    procs.append(subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=out, stderr=subprocess.STDOUT))
            files[vid] = (procs[-1], report, log)
        timeout = args.check_timeout or mission.flight.companion.ready_timeout_s
        _wait(procs, server, time.monotonic() + args.heartbeat_timeout + timeout + START_MARGIN_S)
    except KeyboardInterrupt:
        for p in procs:
            p.kill()
            p.wait()
    finally:
        if forks is not None:
            forks.close()
        if server is not None:
            server.close()
    codes, table = {}, {}
    for vid, (proc, report, log) in files.items():
        codes[vid], table[vid] = _rows_of(proc, report, log)
    return codes, table
