"""``quadswarm sitl``: only the SITL autopilots, for your own companion or a ground station."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from sitl.cli.common import EXIT_PASSED, bad, load_signing_key, sigterm_as_interrupt


def add_parser(sub) -> None:
    sitl = sub.add_parser(
        "sitl", help="run only the SITL autopilots, for your own companion or a ground station",
        description="Serve one PX4-like MAVLink endpoint per mission vehicle (system id i+1, "
                    "component 1), sending from UDP local_port_base+i to offboard_port_base+i "
                    "(default 14580+i -> 14540+i, like PX4 SITL). Connect with e.g. "
                    "'quadswarm companion --mission M --vehicle Q1 --mavlink udpin:127.0.0.1:14540'. "
                    "Ctrl-C stops it.")
    sitl.add_argument("mission", type=Path)
    sclock = sitl.add_mutually_exclusive_group()
    sclock.add_argument("--speed", type=float, default=1.0, metavar="N",
                        help="N times real time (default 1: real time)")
    sclock.add_argument("--lockstep", action="store_true",
                        help="advance only when each connected companion has answered the latest telemetry")
    sitl.add_argument("--duration", type=float, default=None, metavar="S",
                      help="stop after S seconds of autopilot time (default: run until Ctrl-C)")
    sitl.add_argument("--autopilot", choices=("px4", "ardupilot"), default=None,
                      help="which autopilot the SITL behaves like (default: the mission's sitl.autopilot, "
                           "else px4; a vehicle's own sitl.vehicles entry wins)")
    sitl.add_argument("--gcs-port-base", type=int, default=None, metavar="PORT",
                      help="ground-station links send from PORT+i to the mission's sitl.gcs_remote_port "
                           "(default: sitl.gcs_port_base, 18570, like PX4 SITL)")
    sitl.add_argument("--port-base", type=int, default=None, metavar="PORT",
                      help="offboard ports PORT+i, sending from PORT+max(40, vehicles)+i "
                           "(default: the mission's sitl section, 14540 / 14580)")


def main(args) -> int:
    from companion.mission import MissionError, load_mission
    from sitl.mavlink.server import SitlServer
    from sitl.ports import PortInUseError, local_port_offset

    try:
        mission = load_mission(args.mission)
    except MissionError as exc:
        return bad(str(exc))
    from companion.link.signing import SigningKeyError
    try:
        key = load_signing_key(mission)
    except SigningKeyError as exc:
        return bad(str(exc))
    try:
        server = SitlServer(mission, speed=args.speed, lockstep=args.lockstep,
                            offboard_port_base=args.port_base,
                            local_port_base=None if args.port_base is None else
                            args.port_base + local_port_offset(len(mission.vehicles)),
                            signing_key=key, autopilot=args.autopilot, gcs_port_base=args.gcs_port_base)
    except MissionError as exc:
        return bad(str(exc))
    except PortInUseError as exc:
        return bad(f"quadswarm sitl: {exc}")
    except OSError as exc:
        return bad(f"quadswarm sitl: cannot bind the MAVLink endpoints: {exc.strerror}")
    server.mission_t0 = 0.0  # standalone: faults are timed from boot
    for ep, v, su in zip(server.endpoints, mission.vehicles, server.setups):
        gcs = [g for g in server.transport.gcs_endpoints if g.index == ep.index]
        extra = f"; ground station {gcs[0].sock.getsockname()[1]} -> {gcs[0].peer[1]}" if gcs else ""
        print(f"{v.id}: {su.autopilot}, system {ep.sysid}, MAVLink UDP {ep.sock.getsockname()[0]}:"
              f"{ep.sock.getsockname()[1]} -> {ep.peer[0]}:{ep.peer[1]}{extra}", file=sys.stderr)
    try:
        with sigterm_as_interrupt():
            server.run(args.duration)
    except KeyboardInterrupt:
        pass
    finally:
        server.close()
    print(json.dumps({"sim_time_s": server.t, "links": server.counters()}), file=sys.stderr)
    return EXIT_PASSED


