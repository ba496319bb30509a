"""``quadswarm sitl``: only the SITL autopilots, for your own companion or a ground station."""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

from sitl.cli.common import EXIT_PASSED, bad, load_signing_key, sigterm_as_interrupt


def add_parser(sub) -> None:
    sitl = sub.add_parser(
        "sitl", help="run only the SITL autopilots, for your own companion or a ground station",
        description="Serve one PX4-like MAVLink endpoint per mission vehicle (system id i+1, "
                    "component 1), sending from UDP local_port_base+i to offboard_port_base+i "
                    "(default 14580+i -> 14540+i, like PX4 SITL). Connect with e.g. "
                    "'quadswarm companion --mission M --vehicle Q1 --mavlink udpin:127.0.0.1:14540'. "
                    "A vehicle with sitl.link: serial (or every vehicle, with --serial) is served on a "
                    "pseudo-terminal instead, paced at its sitl.serial_baud: its line on stdout, e.g. "
                    "'Q1 serial /dev/pts/7 921600 baud', names the device to open with "
                    "--mavlink /dev/pts/7 --baud 921600. Ctrl-C stops it.")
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
                           "(default: with --port-base P, P+2*max(40, vehicles)+i; else sitl.gcs_port_base, "
                           "18570, like PX4 SITL)")
    sitl.add_argument("--port-base", type=int, default=None, metavar="PORT",
                      help="offboard ports PORT+i, sending from PORT+max(40, vehicles)+i "
                           "(default: the mission's sitl section, 14540 / 14580)")
    sitl.add_argument("--vehicles", default=None, metavar="ID[,ID...]",
                      help="serve only these vehicles of the mission (a host's share of a swarm "
                           "across hosts): the k-th named is system k+1 on port base+k, as if the "
                           "mission held only them; the others fly elsewhere (default: all)")
    sitl.add_argument("--serial", action="store_true",
                      help="serve every vehicle on a serial pseudo-terminal at its sitl.serial_baud "
                           "(default 921600), whatever its sitl.link says")
    sitl.add_argument("--truth", type=Path, default=None, metavar="FILE.csv",
                      help="write the simulator's true p_o and p_c (NED about the SITL's home, m) "
                           "with the wall UNIX time at the mission's log_rate_hz, one row per "
                           "vehicle and sample: what runs on several hosts are compared by")


def main(args) -> int:
    from sitl.mavlink.server import SitlServer
    from sitl.mission import MissionError, load_mission
    from sitl.ports import PortInUseError, gcs_port_base_for, local_port_offset

    try:
        mission = load_mission(args.mission)
        if args.vehicles is not None:
            mission = subset(mission, Path(args.mission), args.vehicles)
    except MissionError as exc:
        return bad(str(exc))
    from companion.lib.mavlink.signing import SigningKeyError
    try:
        key = load_signing_key(mission)
    except SigningKeyError as exc:
        return bad(str(exc))
    try:
        server = SitlServer(mission, speed=args.speed, lockstep=args.lockstep,
                            offboard_port_base=args.port_base,
                            local_port_base=None if args.port_base is None else
                            args.port_base + local_port_offset(len(mission.vehicles)),
                            signing_key=key, autopilot=args.autopilot,
                            gcs_port_base=gcs_port_base_for(args.port_base, len(mission.vehicles), args.gcs_port_base),
                            serial=args.serial)
    except MissionError as exc:
        return bad(str(exc))
    except PortInUseError as exc:
        return bad(f"quadswarm sitl: {exc}")
    except OSError as exc:
        return bad(f"quadswarm sitl: cannot bind the MAVLink endpoints: {exc.strerror}")
    server.mission_t0 = 0.0  # standalone: faults are timed from boot
    truth = None
    if args.truth is not None:
        try:
            truth = TruthWriter(args.truth, mission)
        except OSError as exc:
            server.close()
            return bad(f"quadswarm sitl: --truth {args.truth}: {exc.strerror}")
        server.on_tick = truth.on_tick
    for ep, v, su in zip(server.endpoints, mission.vehicles, server.setups):
        gcs = [g for g in server.transport.gcs_endpoints if g.index == ep.index]
        extra = f"; ground station {gcs[0].sock.getsockname()[1]} -> {gcs[0].peer[1]}" if gcs else ""
        print(f"{v.id}: {su.autopilot}, system {ep.sysid}, {ep.wire.describe(ep)}{extra}", file=sys.stderr)
        if ep.wire.kind == "serial":  # the device to open, one line per vehicle (for scripts)
            print(f"{v.id} {ep.wire.describe(ep)}", flush=True)
    try:
        with sigterm_as_interrupt():
            server.run(args.duration)
    except KeyboardInterrupt:
        pass
    finally:
        server.close()
        if truth is not None:
            truth.close()
    print(json.dumps({"sim_time_s": server.t, "links": server.counters()}), file=sys.stderr)
    return EXIT_PASSED




def subset(mission, path: Path, ids: str):
    """The mission with only the vehicles named (comma-separated), in that order; the
    entries that name only others (sitl.vehicles, faults, success pairs) are left out."""
    from sitl.mission import MissionError, parse_mission
    keep = [v.strip() for v in ids.split(",") if v.strip()]
    unknown = [vid for vid in keep if vid not in mission.vehicle_ids]
    if not keep or unknown or len(set(keep)) != len(keep):
        raise MissionError(f"quadswarm sitl --vehicles {ids!r}: "
                           f"{'no vehicle ' + repr(unknown[0]) + ', ' if unknown else ''}"
                           f"expected distinct vehicle ids of {mission.vehicle_ids}")
    data = mission.spec.model_dump(mode="json", exclude_unset=True)
    data["vehicles"] = [next(v for v in data["vehicles"] if v["id"] == vid) for vid in keep]
    sitl = data.get("sitl", {})
    if "vehicles" in sitl:
        sitl["vehicles"] = {k: v for k, v in sitl["vehicles"].items() if k in keep}
    faults = []
    for f in data.get("faults", []):
        named = f.get("vehicles") or []
        if named and not set(named) & set(keep):
            continue  # only for vehicles flown elsewhere (an empty list means every vehicle)
        faults.append({**f, "vehicles": [v for v in named if v in keep]} if named else f)
    data["faults"] = faults
    success = data.get("success", {})
    if "pairs_not_closer_than_start" in success:
        success["pairs_not_closer_than_start"] = [p for p in success["pairs_not_closer_than_start"]
                                                  if set(p) <= set(keep)]
    return parse_mission(data, f"{path} (vehicles {','.join(keep)})", base_dir=path.parent)


class TruthWriter:
    """The simulator's truth at the mission's log rate: ``wall_unix_s`` (this host's clock
    when the tick ended), ``t_s`` (SITL time), vehicle, p_o and p_c (NED, m)."""

    COLUMNS = "wall_unix_s,t_s,vehicle,p_o_n_m,p_o_e_m,p_o_d_m,p_c_n_m,p_c_e_m,p_c_d_m"

    def __init__(self, path: Path, mission):
        self.f = open(path, "w", encoding="utf-8")
        self.f.write(self.COLUMNS + "\n")
        sim = mission.spec.simulation
        control_hz = mission.spec.companion.control_rate_hz
        self.every = max(1, int(round(control_hz / sim.log_rate_hz)))
        self.ids = mission.vehicle_ids
        self.delta = mission.spec.controller.delta_m

    def on_tick(self, server) -> None:
        if server.tick % self.every:
            return
        from companion.lib.model import displaced_point
        from sitl.vehicle.state import P, rotation_matrices
        x = server.x
        p_o = displaced_point(self.delta, x[:, P], rotation_matrices(x))
        wall = time.time()
        for vid, po, pc in zip(self.ids, p_o, x[:, P]):
            self.f.write(f"{wall:.6f},{server.t:.4f},{vid},{po[0]:.4f},{po[1]:.4f},{po[2]:.4f},"
                         f"{pc[0]:.4f},{pc[1]:.4f},{pc[2]:.4f}\n")

    def close(self) -> None:
        self.f.close()
