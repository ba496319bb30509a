"""The scripts a user writes first against PX4, with MAVSDK (the test extra's 4.x) on the px4
personality (airframe px4_sih_quadx): Action takeoff twice with a landing between, goto 5 m
east, Return; a 3-waypoint mission with 0.5 m acceptance: upload, start, every item reached,
finished within 0.5 m of its last item, land; download it back; clear it."""

import math
import subprocess
import sys
import threading
import time

import mavsdk
import numpy as np
import pytest
import yaml
from harness import free_port_base, wait_for
from mavsdk.plugins.action import Action
from mavsdk.plugins.mission import Mission, MissionItem, MissionPlan
from mavsdk.plugins.param import Param
from mavsdk.plugins.telemetry import Telemetry

from companion.lib.swarm_frame import Geodetic, geodetic_of, ned_of
from sitl.ports import local_port_offset

pytestmark = [pytest.mark.slow, pytest.mark.realtime]  # MAVSDK waits in wall time
NAN = float("nan")
SPEED = 2.0


def mission_of(n: int) -> dict:
    return {"name": "mavsdk_nav", "frame": "ned", "duration_s": 600.0,
            "vehicles": [{"id": f"Q{k + 1}", "start": [0.0, 3.0 * k, 0.0], "goal": [0.0, 3.0 * k, -3.0]}
                         for k in range(n)],
            "sitl": {"airframe": {"name": "px4_sih_quadx"}, "gcs_link": False}}


@pytest.fixture
def sitl(tmp_path):
    """``start(n)``: a ``quadswarm sitl`` of n px4 vehicles at SPEED; its port base."""
    procs = []

    def start(n=1, speed=SPEED):
        base = free_port_base(n)
        path = tmp_path / "mission.yaml"
        path.write_text(yaml.safe_dump(mission_of(n)))
        procs.append(subprocess.Popen([sys.executable, "-m", "sitl", "sitl", str(path), "--speed", str(speed),
                                       "--port-base", str(base)], stdout=subprocess.PIPE,
                                      stderr=subprocess.STDOUT, text=True))
        return base
    yield start
    for proc in procs:
        proc.terminate()
        out, _ = proc.communicate(timeout=20)
        start.output = out


def connect(port):
    m = mavsdk.Mavsdk(mavsdk.Configuration.create_with_component_type(mavsdk.ComponentType.GROUND_STATION))
    assert m.add_any_connection(f"udpin://127.0.0.1:{port}") == mavsdk.ConnectionResult.SUCCESS
    system = m.first_autopilot(20.0)
    assert system is not None, "no autopilot heard"
    return m, system


def ned(tel, origin: Geodetic) -> np.ndarray:
    """The vehicle's NED position (m) about ``origin`` from its global position."""
    p = tel.position()
    return ned_of(origin, Geodetic(p.latitude_deg, p.longitude_deg, p.absolute_altitude_m))


def here(tel) -> Geodetic:
    wait_for(lambda: math.isfinite(tel.position().latitude_deg), 20, "a position")
    p = tel.position()
    return Geodetic(p.latitude_deg, p.longitude_deg, p.absolute_altitude_m)


def take_off(tel, act, alt: float) -> None:
    act.arm()
    act.takeoff()
    wait_for(lambda: tel.position().relative_altitude_m > alt - 0.3, 40, f"climbed to {alt} m")


def test_takeoff_twice_goto_east_and_return_to_launch(sitl):
    m, system = connect(sitl(1))
    try:
        tel, act, prm = Telemetry(system), Action(system), Param(system)
        launch = here(tel)
        act.set_takeoff_altitude(3.0)  # MIS_TAKEOFF_ALT
        assert prm.get_param_float("MIS_TAKEOFF_ALT") == pytest.approx(3.0)
        take_off(tel, act, 3.0)
        time.sleep(0.5)  # wall: it holds there
        assert tel.position().relative_altitude_m == pytest.approx(3.0, abs=0.3)
        act.land()
        wait_for(lambda: not tel.armed(), 60, "landed and disarmed")
        take_off(tel, act, 3.0)  # a take-off after a landing (once COMMAND_DENIED)
        start = ned(tel, launch)
        goal = geodetic_of(launch, [start[0], start[1] + 5.0, start[2]])
        act.goto_location(goal.lat_deg, goal.lon_deg, goal.alt_m, NAN)  # MAV_CMD_DO_REPOSITION
        target = ned_of(launch, goal)
        wait_for(lambda: np.linalg.norm(ned(tel, launch) - target) < 0.5, 30, "5 m east")
        time.sleep(1.0)
        assert np.linalg.norm(ned(tel, launch) - target) < 0.5  # and it stays there
        act.return_to_launch()
        wait_for(lambda: tel.position().relative_altitude_m > 3.6, 20, "Return climbs first")
        wait_for(lambda: not tel.armed(), 90, "landed at home and disarmed")
        assert np.linalg.norm(ned(tel, launch)[:2]) < 0.3
    finally:
        m.destroy()


def waypoints(launch: Geodetic, legs) -> list:
    items = []
    for n, e, up in legs:
        g = geodetic_of(launch, [n, e, 0.0])
        items.append(MissionItem(g.lat_deg, g.lon_deg, up, NAN, False, NAN, NAN, MissionItem.CameraAction.NONE,
                                 NAN, NAN, 0.5, NAN, NAN, MissionItem.VehicleAction.NONE))
    return items


def fly_mission(system, launch: Geodetic, legs, timeout_s=120.0) -> list:
    """Upload and fly ``legs`` (north, east, up, m); every progress seen."""
    act, mi = Action(system), Mission(system)
    plan = MissionPlan(waypoints(launch, legs))
    mi.upload_mission(plan)
    seen = []
    mi.subscribe_mission_progress(lambda pr, _: seen.append((pr.current, pr.total)))
    act.arm()
    mi.start_mission()
    wait_for(mi.is_mission_finished, timeout_s, "the mission finished")  # MISSION_ITEM_REACHED of the last
    return seen


def test_a_three_waypoint_mission_is_flown_downloaded_and_cleared(sitl):
    m, system = connect(sitl(1))
    try:
        tel, act, mi = Telemetry(system), Action(system), Mission(system)
        launch = here(tel)
        legs = [(5.0, 0.0, 4.0), (5.0, 5.0, 5.0), (0.0, 5.0, 4.0)]
        seen = fly_mission(system, launch, legs)
        assert {c for c, _ in seen} >= {1, 2, 3} and all(t == 3 for _, t in seen), seen
        last = np.array([legs[-1][0], legs[-1][1], -legs[-1][2]])
        time.sleep(1.0)
        assert np.linalg.norm(ned(tel, launch) - last) < 0.5
        back = mi.download_mission().mission_items
        assert len(back) == 3
        for item, (n, e, up) in zip(back, legs):
            assert ned_of(launch, Geodetic(item.latitude_deg, item.longitude_deg, launch.alt_m))[:2] \
                == pytest.approx([n, e], abs=0.01)
            assert item.relative_altitude_m == pytest.approx(up) and item.acceptance_radius_m == pytest.approx(0.5)
        act.land()
        wait_for(lambda: not tel.armed(), 60, "landed and disarmed")
        mi.clear_mission()
        assert mi.download_mission().mission_items == []
    finally:
        m.destroy()


# the 16-vehicle demonstration's rule: the 4-vehicle case of the default suite
@pytest.mark.parametrize("n", [4, pytest.param(16, marks=pytest.mark.extended)])
def test_several_vehicles_fly_their_missions_at_once(capsys, n):
    """n vehicles of one SITL, each flown through a mission by its own MAVSDK client at once:
    every one finishes; the SITL's longest tick and its lag behind real time are reported."""
    from sitl.mavlink.server import SitlServer
    from sitl.mission import parse_mission
    base = free_port_base(n)
    server = SitlServer(parse_mission(mission_of(n)), speed=1.0, offboard_port_base=base,
                        local_port_base=base + local_port_offset(n))
    longest, lag, step = [0.0], [0.0], server.step

    def timed_step(*a, **kw):
        t0 = time.perf_counter()
        step(*a, **kw)
        longest[0] = max(longest[0], time.perf_counter() - t0)
        lag[0] = max(lag[0], time.monotonic() - wall0 - server.t)
    server.step = timed_step
    stop = threading.Event()
    wall0 = time.monotonic()
    runner = threading.Thread(target=server.run, kwargs={"stop": stop.is_set}, daemon=True)
    runner.start()
    results, errors = {}, []

    def fly(k):
        try:
            m, system = connect(base + k)
            try:
                tel = Telemetry(system)
                launch = here(tel)
                fly_mission(system, launch, [(4.0, 0.0, 3.0), (4.0, 3.0, 3.0), (0.0, 3.0, 3.0)], timeout_s=240.0)
                results[k] = float(np.linalg.norm(ned(tel, launch) - [0.0, 3.0, -3.0]))
            finally:
                m.destroy()
        except Exception as e:  # reported below, per vehicle
            errors.append((k, repr(e)))
    try:
        threads = [threading.Thread(target=fly, args=(k,)) for k in range(n)]
        for th in threads:
            th.start()
        for th in threads:
            th.join(300)
    finally:
        stop.set()
        runner.join(10)
        server.close()
    with capsys.disabled():
        print(f"\n{n} vehicles: longest tick {longest[0] * 1e3:.1f} ms (dt {server.dt_tick * 1e3:.0f} ms), "
              f"lag behind real time {lag[0]:.2f} s, end errors (m) {sorted(results.values())}")
    assert not errors, errors
    assert sorted(results) == list(range(n)) and max(results.values()) < 1.0, results
