"""The three scripts a user writes first against PX4, with MAVSDK-Python (the test extra's 4.1),
shared by the side-by-side against real PX4 v1.15.4 SIH (tests/external/test_px4_side_by_side.py)
and the default suite's MAVSDK tests (tests/process/test_mavsdk_offboard.py, _navigation.py):

- ``offboard_velocity``: arm, offboard with set_velocity_ned, up 1 m/s for 6 s, north 1 m/s for 3 s, land;
- ``takeoff_goto_rtl``: Action takeoff (MIS_TAKEOFF_ALT 2.5 m), goto_location 5 m east, return_to_launch;
- ``mission``: 3 waypoints (0.5 m acceptance), start, land.

Each returns a :class:`Flight`: the position trace from ODOMETRY (the autopilot's local NED and
its clock), the autopilot time at each phase's start (``marks``) and the phase figures. Every
wait is in autopilot time, so a script flies the same at any ``--speed``. Also a command line,
to fly one against any PX4 and keep its flight as JSON:

    python tests/external/mavsdk_scripts.py udpin://127.0.0.1:14547 offboard_velocity out.json [--speed 5]
"""

from __future__ import annotations

import json
import math
import sys
import threading
import time
from dataclasses import asdict, dataclass, field

import numpy as np

NAN = float("nan")
TAKEOFF_ALT_M = 2.5  # PX4's MIS_TAKEOFF_ALT default, what Action.takeoff climbs to
GOTO_EAST_M = 5.0
LEGS = [(5.0, 0.0, 4.0), (5.0, 5.0, 5.0), (0.0, 5.0, 4.0)]  # mission: north, east, up (m) from launch
ACCEPT_M = 0.5


@dataclass
class Flight:
    script: str
    trace: list = field(default_factory=list)  # [t_s, north, east, down] from ODOMETRY
    marks: dict = field(default_factory=dict)  # phase -> autopilot time (s) at its start; "end" last
    figures: dict = field(default_factory=dict)
    launch: list = field(default_factory=list)  # NED at the script's start

    def position_at(self, t: float) -> np.ndarray:
        tr = np.asarray(self.trace, float)
        return np.array([np.interp(t, tr[:, 0], tr[:, k]) for k in (1, 2, 3)])


class Recorder:
    """ODOMETRY into a trace; the autopilot's clock and the latest position."""

    def __init__(self, tel, flight: Flight):
        self.flight, self.lock = flight, threading.Lock()
        self.tel, self.handle = tel, tel.subscribe_odometry(self._on)

    def _on(self, odo, _=None):
        p = odo.position_body
        if math.isfinite(p.x_m):
            with self.lock:
                self.flight.trace.append([odo.time_usec * 1e-6, p.x_m, p.y_m, p.z_m])

    def now(self) -> float:
        with self.lock:
            return self.flight.trace[-1][0] if self.flight.trace else NAN

    def ned(self) -> np.ndarray:
        with self.lock:
            return np.array(self.flight.trace[-1][1:]) if self.flight.trace else np.full(3, NAN)

    def mark(self, phase: str) -> None:
        self.flight.marks[phase] = self.now()

    def close(self) -> None:
        self.tel.unsubscribe_odometry(self.handle)


def wait_for(condition, timeout_s: float, what: str, poll_s: float = 0.02) -> None:
    """Wall-time deadline (a stuck autopilot's clock must not stall the wait)."""
    deadline = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > deadline:
            raise TimeoutError(f"timed out after {timeout_s:g} s waiting for {what}")
        time.sleep(poll_s)


def sleep_autopilot(rec: Recorder, seconds: float, speed: float) -> None:
    """The user's sleep, in the autopilot's clock."""
    t0 = rec.now()
    wait_for(lambda: rec.now() - t0 >= seconds, 3 * seconds / speed + 10, f"{seconds} s of autopilot time")


def _start(system, name: str, speed: float):
    from mavsdk.plugins.action import Action
    from mavsdk.plugins.telemetry import Telemetry
    tel, act = Telemetry(system), Action(system)
    flight = Flight(name)
    rec = Recorder(tel, flight)
    wait_for(lambda: math.isfinite(rec.now()), 30, "ODOMETRY")
    wait_for(tel.health_all_ok, 90 / speed + 30, "ready to arm (health all ok)", 0.2)
    flight.launch = rec.ned().tolist()
    return tel, act, flight, rec


def arm(act, tel, speed: float) -> None:
    """Arm, again while PX4's pre-flight checks still deny it (health can be "all ok" before)."""
    from mavsdk.plugins.action import ActionError
    deadline = time.monotonic() + 60 / speed + 30
    while True:
        try:
            act.arm()
            break
        except ActionError:
            if time.monotonic() > deadline:
                raise
            time.sleep(1.0)
    wait_for(tel.armed, 5 / speed + 5, "armed")


def _land_and_disarm(tel, act, rec: Recorder, speed: float, phase="land", command=True) -> None:
    rec.mark(phase)
    if command:
        act.land()
    wait_for(lambda: not tel.armed(), 120 / speed + 10, "landed and disarmed")
    rec.mark("end")


def offboard_velocity(system, speed: float = 1.0) -> Flight:
    from mavsdk.plugins.offboard import Offboard, VelocityNedYaw
    tel, act, flight, rec = _start(system, "offboard_velocity", speed)
    off = Offboard(system)
    try:
        arm(act, tel, speed)  # MAVSDK's example order: arm, a first setpoint, start
        off.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, 0.0))
        off.start()
        rec.mark("up")
        off.set_velocity_ned(VelocityNedYaw(0.0, 0.0, -1.0, 0.0))
        sleep_autopilot(rec, 6.0, speed)
        rec.mark("north")
        off.set_velocity_ned(VelocityNedYaw(1.0, 0.0, 0.0, 0.0))
        sleep_autopilot(rec, 3.0, speed)
        _land_and_disarm(tel, act, rec, speed)
    finally:
        rec.close()
    return figures(flight)


def _time_to(flight: Flight, t0: float, near) -> float:
    """Autopilot seconds from ``t0`` to the first trace point where ``near(ned)``."""
    for t, *p in flight.trace:
        if t >= t0 and near(np.asarray(p)):
            return t - t0
    return NAN


def takeoff_goto_rtl(system, speed: float = 1.0) -> Flight:
    tel, act, flight, rec = _start(system, "takeoff_goto_rtl", speed)
    launch = np.array(flight.launch)
    try:
        act.set_takeoff_altitude(TAKEOFF_ALT_M)
        arm(act, tel, speed)
        rec.mark("takeoff")
        act.takeoff()
        up = launch + [0.0, 0.0, -TAKEOFF_ALT_M]
        wait_for(lambda: abs(rec.ned()[2] - up[2]) < 0.2, 40 / speed + 10, f"{TAKEOFF_ALT_M} m up")
        sleep_autopilot(rec, 3.0, speed)
        start, here = rec.ned(), tel.position()
        target = start + [0.0, GOTO_EAST_M, 0.0]
        lat, lon = _geodetic(here, [0.0, GOTO_EAST_M, 0.0])
        rec.mark("goto")
        act.goto_location(lat, lon, here.absolute_altitude_m, NAN)
        wait_for(lambda: np.linalg.norm(rec.ned() - target) < ACCEPT_M, 40 / speed + 10, "5 m east")
        sleep_autopilot(rec, 5.0, speed)
        rec.mark("rtl")
        act.return_to_launch()
        _land_and_disarm(tel, act, rec, speed, "rtl", command=False)
    finally:
        rec.close()
    return figures(flight)


def _geodetic(home, d_ned):
    """(lat, lon) of a NED offset (m) from ``home`` (MAVSDK's Position: where the vehicle is,
    not its home, which PX4 moves when it arms), locally flat."""
    r = 6378137.0
    lat = home.latitude_deg + math.degrees(d_ned[0] / r)
    lon = home.longitude_deg + math.degrees(d_ned[1] / (r * math.cos(math.radians(home.latitude_deg))))
    return lat, lon


def mission(system, speed: float = 1.0) -> Flight:
    from mavsdk.plugins.mission import Mission, MissionItem, MissionPlan
    tel, act, flight, rec = _start(system, "mission", speed)
    mi = Mission(system)
    home = tel.position()
    items = []
    for n, e, up in LEGS:
        lat, lon = _geodetic(home, [n, e, 0.0])
        items.append(MissionItem(lat, lon, up, NAN, False, NAN, NAN, MissionItem.CameraAction.NONE,
                                 NAN, NAN, ACCEPT_M, NAN, NAN, MissionItem.VehicleAction.NONE))
    reached = {}

    def progress(pr, _=None):
        if pr.current > 0 and pr.current - 1 not in reached:  # current k: items before k are reached
            for k in range(pr.current):
                reached.setdefault(k, rec.now())
    try:
        mi.upload_mission(MissionPlan(items))
        mi.subscribe_mission_progress(progress)
        arm(act, tel, speed)
        rec.mark("mission")
        mi.start_mission()
        wait_for(mi.is_mission_finished, 150 / speed + 10, "the mission finished")
        reached.setdefault(len(LEGS) - 1, rec.now())
        sleep_autopilot(rec, 2.0, speed)
        rec.mark("finished")
        _land_and_disarm(tel, act, rec, speed)
    finally:
        rec.close()
    for k, t in reached.items():
        flight.marks[f"wp{k + 1}_reported"] = t
    return figures(flight)


def _item_ned(leg) -> np.ndarray:
    return np.array([leg[0], leg[1], -leg[2]])


def figures(flight: Flight) -> Flight:
    """The phase figures from the trace and the marks (also for a trace replaced by the truth)."""
    m, f, at, launch = flight.marks, flight.figures, flight.position_at, np.array(flight.launch)
    f["end_time_s"] = m["end"] - m[{"offboard_velocity": "land", "takeoff_goto_rtl": "rtl"}.get(flight.script, "land")]
    if flight.script == "offboard_velocity":
        f.update(up_m=float(at(m["up"])[2] - at(m["north"])[2]), north_m=float(at(m["land"])[0] - at(m["north"])[0]))
    elif flight.script == "takeoff_goto_rtl":
        tr = np.asarray(flight.trace)
        target = at(m["goto"]) + [0.0, GOTO_EAST_M, 0.0]
        goto, rtl = tr[(tr[:, 0] >= m["goto"]) & (tr[:, 0] < m["rtl"])], tr[tr[:, 0] >= m["rtl"]]
        f.update(takeoff_time_s=_time_to(flight, m["takeoff"], lambda p: launch[2] - p[2] > TAKEOFF_ALT_M - 0.3),
                 takeoff_up_m=float(launch[2] - at(m["goto"])[2]),
                 goto_time_s=_time_to(flight, m["goto"], lambda p: np.linalg.norm(p - target) < ACCEPT_M),
                 goto_east_m=float(at(m["rtl"])[1] - at(m["goto"])[1]),
                 goto_overshoot_m=float(goto[:, 2].max() - target[1]),
                 rtl_max_up_m=float(launch[2] - rtl[:, 3].min()),
                 rtl_landed_from_launch_m=float(np.linalg.norm(at(m["end"])[:2] - launch[:2])))
    else:
        t0 = t_prev = m["mission"]
        for k, leg in enumerate(LEGS):  # from the start: within the acceptance radius, each in turn
            near = _time_to(flight, t_prev, lambda p, leg=leg: np.linalg.norm(p - launch - _item_ned(leg)) < ACCEPT_M)
            t_prev = t_prev + near if math.isfinite(near) else t_prev
            f[f"wp{k + 1}_time_s"] = t_prev - t0 if math.isfinite(near) else NAN
            f[f"wp{k + 1}_reported_s"] = m.get(f"wp{k + 1}_reported", NAN) - t0  # MISSION_ITEM_REACHED, as seen
        f["end_error_m"] = float(np.linalg.norm(at(m["finished"]) - launch - _item_ned(LEGS[-1])))
    return flight


SCRIPTS = {"offboard_velocity": offboard_velocity, "takeoff_goto_rtl": takeoff_goto_rtl, "mission": mission}


def connect(url: str, timeout_s: float = 60.0):
    import mavsdk
    m = mavsdk.Mavsdk(mavsdk.Configuration.create_with_component_type(mavsdk.ComponentType.GROUND_STATION))
    if m.add_any_connection(url) != mavsdk.ConnectionResult.SUCCESS:
        raise RuntimeError(f"MAVSDK could not open {url}")
    system = m.first_autopilot(timeout_s)
    if system is None:
        raise RuntimeError(f"no autopilot heard on {url} within {timeout_s:g} s")
    return m, system


def save(flight: Flight, path) -> None:
    with open(path, "w", encoding="utf-8") as out:
        json.dump(asdict(flight), out)


def load(path) -> Flight:
    with open(path, encoding="utf-8") as f:
        return Flight(**json.load(f))


if __name__ == "__main__":
    url, name, out = sys.argv[1:4]
    spd = float(sys.argv[sys.argv.index("--speed") + 1]) if "--speed" in sys.argv else 1.0
    mav, sys_ = connect(url)
    try:
        fl = SCRIPTS[name](sys_, spd)
    finally:
        mav.destroy()
    save(fl, out)
    print(json.dumps(fl.figures, indent=1))
