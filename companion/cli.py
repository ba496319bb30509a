"""``quadswarm companion`` / ``python -m companion``: fly one vehicle of a mission
through any MAVLink endpoint (the bundled SITL, PX4 or ArduPilot).

Exit codes: 0 mission completed, 1 aborted (refused, or the autopilot left
offboard), 2 bad input, 3 no autopilot / autopilot lost.
"""

from __future__ import annotations

import argparse
import signal
import sys


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--mission", required=True, metavar="FILE", help="mission YAML file")
    p.add_argument("--vehicle", required=True, metavar="ID", help="which vehicle of the mission to fly")
    p.add_argument("--mavlink", required=True, metavar="CONNECTION",
                   help="pymavlink connection string: udpin:127.0.0.1:14540 (PX4 offboard port), "
                        "udpout:HOST:PORT, tcp:HOST:5760 (ArduPilot SITL), or a serial device")
    p.add_argument("--baud", type=int, default=57600, help="serial baud rate (default %(default)s)")
    p.add_argument("--autopilot", choices=["px4", "ardupilot"], default="px4",
                   help="autopilot profile: modes, thrust semantics, timeouts (default %(default)s)")
    p.add_argument("--set-guid-options", action="store_true",
                   help="ardupilot: set GUID_OPTIONS bit 3 so thrust is thrust (otherwise refuse to fly)")
    p.add_argument("--heartbeat-timeout", type=float, default=10.0, metavar="S",
                   help="give up if no autopilot heartbeat arrives within S seconds (default %(default)s)")


def run(args) -> int:
    from companion.mission import MissionError, load_mission
    from companion.runtime import EXIT_BAD_INPUT, run_companion

    try:
        mission = load_mission(args.mission)
        mission.vehicle(args.vehicle)
    except MissionError as exc:
        print(exc, file=sys.stderr)
        return EXIT_BAD_INPUT
    stopping = []

    def on_signal(signum, frame):
        stopping.append(signum)

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    return run_companion(mission, args.vehicle, args.mavlink, args.baud, args.autopilot,
                         args.set_guid_options, stop=lambda: bool(stopping),
                         heartbeat_timeout_s=args.heartbeat_timeout)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m companion", description=__doc__.splitlines()[0])
    add_arguments(p)
    return run(p.parse_args(argv))
