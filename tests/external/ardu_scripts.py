"""The two scripts a user writes first against ArduCopter, with pymavlink, shared by the
side-by-side against a real ArduCopter SITL (tests/external/test_ardu_side_by_side.py):

- ``guided_velocity``: GUIDED, arm, NAV_TAKEOFF 2.5 m, then SET_POSITION_TARGET_LOCAL_NED
  velocity (10 Hz, the rest masked out) 1 m/s up for 3 s and 1 m/s north for 3 s, LAND;
- ``auto_mission``: GUIDED take-off to 4 m, upload home + 3 waypoints (MISSION_COUNT /
  MISSION_REQUEST_INT / MISSION_ITEM_INT / MISSION_ACK), AUTO, LAND after the last one.

What a client must do on ArduPilot before either (what MAVSDK's Action script does not, so it
saw no position within 60 s): ask for its streams (REQUEST_DATA_STREAM and
SET_MESSAGE_INTERVAL: ArduPilot sends on SERIALn only what was asked for), then wait for the
EKF's origin and GPS ("EKF3 IMU0 origin set" 20 s, "is using GPS" 41.5 s after boot on
ArduCopter's SITL; GUIDED + arm accepted at 42 s) before the GUIDED take-off; arm again while
the pre-arm checks deny it.

Each returns a :class:`mavsdk_scripts.Flight` (trace: LOCAL_POSITION_NED on the autopilot's clock;
waits in autopilot time, wall-time deadlines). A command line:

    python tests/external/ardu_scripts.py tcp:127.0.0.1:5830 guided_velocity out.json
"""

from __future__ import annotations

import json
import math
import sys
import time
from dataclasses import asdict

import numpy as np
from mavsdk_scripts import NAN, Flight

GUIDED, AUTO, LAND = 4, 3, 9  # ArduCopter's custom modes
TAKEOFF_ALT_M = 2.5
MISSION_ALT_M = 4.0
LEGS = [(5.0, 0.0, 4.0), (5.0, 5.0, 5.0), (0.0, 5.0, 4.0)]  # north, east, up (m) from launch
ACCEPT_M = 0.5
RATE_HZ = 10.0
EARTH_M = 6378137.0
VELOCITY_ONLY = 0b0000_1111_1100_0111  # SET_POSITION_TARGET type mask: vx, vy, vz only


class Link:
    """A pymavlink link that records LOCAL_POSITION_NED, the armed flag and STATUSTEXT."""

    def __init__(self, url: str, flight: Flight, timeout_s: float = 60.0):
        from pymavlink import mavutil
        self.mavutil, self.flight = mavutil, flight
        self.conn = mavutil.mavlink_connection(url, source_system=255, source_component=190)
        self.mav = self.conn.mav
        self.armed, self.mode, self.texts, self.msgs, self.hb_at = False, -1, [], [], 0.0
        self.global_pos, self.boot_s = None, NAN  # boot_s: the latest time_boot_ms of any message
        deadline = time.monotonic() + timeout_s
        while self.conn.target_system == 0 or not self.msgs:
            self.pump(0.1)
            if time.monotonic() > deadline:
                raise TimeoutError(f"no HEARTBEAT on {url} within {timeout_s:g} s")

    def pump(self, block_s: float = 0.0) -> None:
        if time.monotonic() - self.hb_at > 1.0:  # a ground station's HEARTBEAT at 1 Hz
            self.mav.heartbeat_send(6, 8, 0, 0, 0)
            self.hb_at = time.monotonic()
        m = self.conn.recv_match(blocking=block_s > 0, timeout=block_s or None)
        while m is not None:
            self._on(m)
            m = self.conn.recv_match(blocking=False)

    def _on(self, m) -> None:
        kind = m.get_type()
        self.boot_s = getattr(m, "time_boot_ms", self.boot_s * 1e3) * 1e-3
        if kind == "HEARTBEAT" and m.get_srcComponent() == 1 and m.type != 6:
            if self.conn.target_system == 0:
                self.conn.target_system, self.conn.target_component = m.get_srcSystem(), 1
            self.armed = bool(m.base_mode & 128)
            self.mode = m.custom_mode
            self.msgs.append(m)
        elif kind == "LOCAL_POSITION_NED":
            self.flight.trace.append([m.time_boot_ms * 1e-3, m.x, m.y, m.z])
        elif kind == "GLOBAL_POSITION_INT":
            self.global_pos = m
        elif kind == "STATUSTEXT":
            self.texts.append((self.boot_s, m.text))
        elif kind in ("COMMAND_ACK", "MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK",
                      "MISSION_ITEM_REACHED"):
            self.msgs.append(m)

    def now(self) -> float:
        return self.flight.trace[-1][0] if self.flight.trace else NAN

    def ned(self) -> np.ndarray:
        return np.array(self.flight.trace[-1][1:]) if self.flight.trace else np.full(3, NAN)

    def mark(self, phase: str) -> None:
        self.flight.marks[phase] = self.now()

    def wait(self, condition, timeout_s: float, what: str, each=None) -> None:
        """Pump until ``condition()``; ``each()`` after every pump (a setpoint stream)."""
        deadline = time.monotonic() + timeout_s
        while not condition():
            if time.monotonic() > deadline:
                raise TimeoutError(f"timed out after {timeout_s:g} s waiting for {what}")
            self.pump(0.02)
            if each:
                each()

    def got(self, kind: str, since: int, where=lambda m: True) -> list:
        return [m for m in self.msgs[since:] if m.get_type() == kind and where(m)]

    def command(self, cmd: int, *params, timeout_s: float = 5.0) -> int:
        since = len(self.msgs)
        p = (list(params) + [0.0] * 7)[:7]
        self.mav.command_long_send(self.conn.target_system, 1, cmd, 0, *p)
        self.wait(lambda: self.got("COMMAND_ACK", since, lambda m: m.command == cmd), timeout_s, f"ACK of {cmd}")
        return self.got("COMMAND_ACK", since, lambda m: m.command == cmd)[0].result

    def set_mode(self, mode: int) -> int:
        return self.command(self.mavutil.mavlink.MAV_CMD_DO_SET_MODE, 1, mode)


def request_streams(link: Link) -> None:
    """ArduPilot streams on request: all of them at 10 Hz, and the two positions by id."""
    mav = link.mavutil.mavlink
    link.mav.request_data_stream_send(link.conn.target_system, 1, mav.MAV_DATA_STREAM_ALL, int(RATE_HZ), 1)
    for msg_id in (mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED, mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT):
        link.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 1e6 / RATE_HZ)


def _ready_and_armed(url: str, name: str, speed: float) -> Link:
    """Streams, the EKF's origin (a position), then GUIDED and arm, again while denied."""
    flight = Flight(name)
    link = Link(url, flight)
    request_streams(link)
    link.wait(lambda: flight.trace and link.global_pos is not None, 120 / speed + 30,
              "LOCAL_POSITION_NED (the EKF's origin)")
    mav = link.mavutil.mavlink
    deadline = time.monotonic() + 90 / speed + 30
    while not link.armed:
        if (link.set_mode(GUIDED) == mav.MAV_RESULT_ACCEPTED
                and link.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mav.MAV_RESULT_ACCEPTED):
            link.wait(lambda: link.armed, 5 / speed + 5, "armed")
            break
        if time.monotonic() > deadline:
            raise TimeoutError("GUIDED + arm denied for 120 s: " + "; ".join(t for _, t in link.texts[-5:]))
        _hold(link, 1.0, speed)
    flight.launch = link.ned().tolist()
    flight.marks["ready"] = link.now()
    return link


def _takeoff(link: Link, alt_m: float, speed: float) -> None:
    mav = link.mavutil.mavlink
    link.mark("takeoff")
    if link.command(mav.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, alt_m) != mav.MAV_RESULT_ACCEPTED:
        raise RuntimeError("NAV_TAKEOFF refused")
    launch = np.array(link.flight.launch)
    link.wait(lambda: launch[2] - link.ned()[2] > alt_m - 0.1, 60 / speed + 10, f"{alt_m} m up")
    _hold(link, 2.0, speed)


def _hold(link: Link, seconds: float, speed: float, each=None) -> None:
    t0 = link.now()
    link.wait(lambda: link.now() - t0 >= seconds, 3 * seconds / speed + 10, f"{seconds} s autopilot time", each)


def _land(link: Link, speed: float) -> None:
    link.mark("land")
    assert link.set_mode(LAND) == link.mavutil.mavlink.MAV_RESULT_ACCEPTED, "LAND refused"
    link.wait(lambda: not link.armed, 120 / speed + 10, "landed and disarmed")
    link.mark("end")


def _velocity(link: Link, v_ned, seconds: float, speed: float) -> None:
    last = [-1e9]

    def send():
        if link.now() - last[0] >= 1.0 / RATE_HZ:  # 10 Hz in autopilot time
            last[0] = link.now()
            link.mav.set_position_target_local_ned_send(
                int(link.now() * 1e3), link.conn.target_system, 1, link.mavutil.mavlink.MAV_FRAME_LOCAL_NED,
                VELOCITY_ONLY, 0, 0, 0, *v_ned, 0, 0, 0, 0, 0)
    send()
    _hold(link, seconds, speed, send)


def guided_velocity(url: str, speed: float = 1.0) -> Flight:
    link = _ready_and_armed(url, "guided_velocity", speed)
    _takeoff(link, TAKEOFF_ALT_M, speed)
    link.mark("up")
    _velocity(link, (0.0, 0.0, -1.0), 3.0, speed)
    link.mark("north")
    _velocity(link, (1.0, 0.0, 0.0), 3.0, speed)
    _land(link, speed)
    return _done(link)


def _item(link: Link, seq: int, north: float, east: float, up: float):
    mav = link.mavutil.mavlink
    g = link.launch_global
    lat = g.lat * 1e-7 + math.degrees(north / EARTH_M)
    lon = g.lon * 1e-7 + math.degrees(east / (EARTH_M * math.cos(math.radians(g.lat * 1e-7))))
    return mav.MAVLink_mission_item_int_message(
        link.conn.target_system, 1, seq, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mav.MAV_CMD_NAV_WAYPOINT, 0, 1,
        0, ACCEPT_M, 0, NAN, round(lat * 1e7), round(lon * 1e7), up, 0)


def upload(link: Link, items) -> int:
    """MISSION_COUNT, then each item as it is asked for; the MISSION_ACK's type."""
    since = len(link.msgs)
    link.mav.mission_count_send(link.conn.target_system, 1, len(items), 0)
    deadline = time.monotonic() + 10 + 2 * len(items)
    while not link.got("MISSION_ACK", since):
        if time.monotonic() > deadline:
            raise TimeoutError("no MISSION_ACK")
        n = len(link.msgs)
        link.pump(0.05)
        for m in link.msgs[n:]:
            if m.get_type() in ("MISSION_REQUEST_INT", "MISSION_REQUEST") and m.seq < len(items):
                link.mav.send(items[m.seq])
    return link.got("MISSION_ACK", since)[0].type


def auto_mission(url: str, speed: float = 1.0) -> Flight:
    link = _ready_and_armed(url, "auto_mission", speed)
    link.launch_global = link.global_pos
    _takeoff(link, MISSION_ALT_M, speed)
    items = [_item(link, 0, 0.0, 0.0, 0.0)] + [_item(link, k + 1, *leg) for k, leg in enumerate(LEGS)]
    if upload(link, items) != link.mavutil.mavlink.MAV_MISSION_ACCEPTED:
        raise RuntimeError("mission refused")
    since = len(link.msgs)
    link.mark("mission")
    assert link.set_mode(AUTO) == link.mavutil.mavlink.MAV_RESULT_ACCEPTED, "AUTO refused"
    for k in range(1, len(LEGS) + 1):
        link.wait(lambda k=k: link.got("MISSION_ITEM_REACHED", since, lambda m: m.seq == k), 90 / speed + 10,
                  f"MISSION_ITEM_REACHED {k}")
        link.mark(f"wp{k}_reported")
    _hold(link, 2.0, speed)
    link.mark("finished")
    _land(link, speed)
    return _done(link)


def _time_to(flight: Flight, t0: float, condition) -> float:
    for t, *p in flight.trace:
        if t >= t0 and condition(np.array(p)):
            return t - t0
    return NAN


def figures(flight: Flight) -> Flight:
    """The phase figures from the trace and the marks."""
    m, f, at, launch = flight.marks, flight.figures, flight.position_at, np.array(flight.launch)
    f["land_time_s"] = m["end"] - m["land"]
    if flight.script == "guided_velocity":
        f.update(takeoff_time_s=_time_to(flight, m["takeoff"], lambda p: launch[2] - p[2] > TAKEOFF_ALT_M - 0.3),
                 takeoff_up_m=float(launch[2] - at(m["up"])[2]),
                 up_m=float(at(m["up"])[2] - at(m["north"])[2]),
                 north_m=float(at(m["land"])[0] - at(m["north"])[0]),
                 landed_from_north_m=float(np.linalg.norm(at(m["end"])[:2] - at(m["land"])[:2])))
    else:
        t0 = t_prev = m["mission"]
        ends = [m["wp2_reported"], m["wp3_reported"], m["finished"]]
        for k, (n, e, u) in enumerate(LEGS):  # closest approach, each in turn (ArduCopter cuts corners)
            tr = np.asarray(flight.trace)
            seg = tr[(tr[:, 0] >= t_prev) & (tr[:, 0] <= ends[k])]
            d = np.linalg.norm(seg[:, 1:] - launch - [n, e, -u], axis=1)
            t_prev = float(seg[int(np.argmin(d)), 0])
            f[f"wp{k + 1}_time_s"], f[f"wp{k + 1}_miss_m"] = t_prev - t0, float(d.min())
            f[f"wp{k + 1}_reported_s"] = m[f"wp{k + 1}_reported"] - t0  # MISSION_ITEM_REACHED
        n, e, u = LEGS[-1]
        f["end_error_m"] = float(np.linalg.norm(at(m["finished"]) - launch - [n, e, -u]))
    return flight


def _done(link: Link) -> Flight:
    link.pump(0.2)
    flight = link.flight
    flight.texts = link.texts  # (autopilot time, STATUSTEXT), e.g. ArduPilot's EKF3 "origin set"
    flight.figures["ready_s"] = flight.marks["ready"]  # armed in GUIDED, s after boot
    link.conn.close()
    return figures(flight)


SCRIPTS = {"guided_velocity": guided_velocity, "auto_mission": auto_mission}
# figure -> kind for side_by_side.compare: "m" within 20 % or 0.3 m, "s" within 20 %, None: reported only
PHASES = {
    "guided_velocity": {"takeoff_time_s": "s", "takeoff_up_m": "m", "up_m": "m", "north_m": "m",
                        "landed_from_north_m": None, "land_time_s": "s", "ready_s": None},
    "auto_mission": {**{f"wp{k}_{x}": kind for k in (1, 2, 3) for x, kind in
                        (("time_s", "s"), ("reported_s", "s"), ("miss_m", None))},
                     "end_error_m": None, "land_time_s": "s", "ready_s": None},
}

if __name__ == "__main__":
    if len(sys.argv) < 4 or sys.argv[2] not in SCRIPTS:
        sys.exit(f"usage: ardu_scripts.py URL {{{','.join(SCRIPTS)}}} OUT.json [--speed N]")
    s = float(sys.argv[sys.argv.index("--speed") + 1]) if "--speed" in sys.argv else 1.0
    out = SCRIPTS[sys.argv[2]](sys.argv[1], s)
    with open(sys.argv[3], "w", encoding="utf-8") as fh:
        json.dump(asdict(out), fh)
    print(json.dumps(out.figures, indent=1))
