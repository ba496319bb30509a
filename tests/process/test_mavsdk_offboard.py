"""The offboard scripts a new user writes first, with MAVSDK (the test extra's), against
``quadswarm sitl`` on the px4 personality and PX4 SIH's airframe (issue 25): set_velocity_ned
from the ground (up 1 m/s for 6 s, north 1 m/s for 3 s, land) and set_position_ned, at real
time and at --speed 5. The phases' displacements are compared with real PX4 v1.15.4 SIH flown
the same way, by SIH's ground truth (tests/external/test_px4_side_by_side.py records them; the
issue's 1.93-1.95 m and 2.31-2.34 m were not seen again with this script: 2.51 m and 1.62 m).
Also the shared Action and mission scripts (tests/external/mavsdk_scripts.py) at --speed 5 against
the real figures. MAVSDK streams and sleeps in wall time: a phase of T seconds of autopilot time
lasts T / speed."""

import math
import sys
from pathlib import Path

import pytest
from harness import wait_for
from mavsdk.plugins.action import Action
from mavsdk.plugins.offboard import Offboard, PositionNedYaw, VelocityNedYaw
from mavsdk.plugins.telemetry import Telemetry
from test_mavsdk import _connect, sitl_process  # noqa: F401  (the fixture)

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "external"))
import mavsdk_scripts  # noqa: E402  (the scripts shared with the opt-in side-by-side)
from side_by_side import near  # noqa: E402

pytestmark = [pytest.mark.slow, pytest.mark.realtime]

# real PX4 v1.15.4 SIH, SIH's ground truth (the estimate said 2.39 m and 1.61 m): MAVSDK arms, starts
# offboard, 6 s at 1 m/s up from the ground (PX4's spool-up and take-off ramp), then 3 s at 1 m/s north
REAL_UP_M = 2.51
REAL_NORTH_M = 1.62
# the Action and mission scripts on real PX4 SIH, truth: autopilot seconds and metres (docs/sitl.md)
REAL = {"takeoff_goto_rtl": {"takeoff_time_s": (7.88, "s"), "takeoff_up_m": (2.50, "m"), "goto_time_s": (4.38, "s"),
                             "goto_east_m": (5.21, "m"), "rtl_max_up_m": (5.01, "m"), "end_time_s": (20.16, "s")},
        "mission": {"wp1_time_s": (12.40, "s"), "wp2_time_s": (17.58, "s"), "wp3_time_s": (22.40, "s")}}


def _near_real(measured: float, real: float) -> bool:
    """The issue's target: within 20 % or 0.3 m of the real one."""
    return near("m", measured, real)


def _hold_phase(tel, seconds: float, speed: float) -> None:
    """Let ``seconds`` of autopilot time pass (the user's sleep, in the autopilot's clock)."""
    t0 = tel.odometry().time_usec
    wait_for(lambda: tel.odometry().time_usec - t0 >= seconds * 1e6, 4 * seconds / speed + 5, f"{seconds} s")


def _ned(tel):
    p = tel.position_velocity_ned().position
    return p.north_m, p.east_m, p.down_m


def _offboard_start(tel, act, off, first):
    """MAVSDK's example order: arm, a first setpoint, offboard start."""
    wait_for(lambda: tel.health_all_ok(), 15, "ready to arm")
    act.arm()
    wait_for(lambda: tel.armed(), 5, "armed")
    first()
    off.start()
    assert off.is_active()


def _land(tel, act, speed):
    act.land()
    wait_for(lambda: not tel.armed(), 60 / speed + 10, "landed and disarmed")


@pytest.mark.parametrize("speed", [1.0, 5.0])
def test_mavsdk_offboard_velocity_from_the_ground(sitl_process, speed):  # noqa: F811
    m, system = _connect(sitl_process("px4", speed=speed))
    try:
        tel, act, off = Telemetry(system), Action(system), Offboard(system)
        wait_for(lambda: math.isfinite(_ned(tel)[0]), 10, "a local position")
        _offboard_start(tel, act, off, lambda: off.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, 0.0)))
        n0, _, d0 = _ned(tel)
        off.set_velocity_ned(VelocityNedYaw(0.0, 0.0, -1.0, 0.0))
        _hold_phase(tel, 6.0, speed)
        n1, _, d1 = _ned(tel)
        off.set_velocity_ned(VelocityNedYaw(1.0, 0.0, 0.0, 0.0))
        _hold_phase(tel, 3.0, speed)
        n2, _, _ = _ned(tel)
        up, north = d0 - d1, n2 - n1
        print(f"speed {speed:g}: up {up:.2f} m (real {REAL_UP_M}), north {north:.2f} m (real {REAL_NORTH_M})")
        # PX4's take-off ramp (MPC_TKO_RAMP_T) and velocity loop against SIH's drag; once: offboard start DENIED
        assert _near_real(up, REAL_UP_M) and _near_real(north, REAL_NORTH_M), (up, north)
        _land(tel, act, speed)
        assert tel.position_velocity_ned().position.down_m > -0.2
    finally:
        m.destroy()


@pytest.mark.parametrize("script", list(REAL))
def test_mavsdk_scripts_fly_as_real_px4_sih(sitl_process, script):  # noqa: F811
    """PX4's auto trajectory (jerk-limited, MPC_JERK_AUTO / MPC_ACC_HOR braking), its auto take-off
    (COM_SPOOLUP_TIME, MPC_TKO_RAMP_T, MPC_TKO_SPEED) and Land (MPC_LAND_CRWL, the land detector)."""
    m, system = _connect(sitl_process("px4", speed=5.0))
    try:
        f = mavsdk_scripts.SCRIPTS[script](system, 5.0).figures  # it lands and disarms, or raises
    finally:
        m.destroy()
    print(f)
    missed = {k: (f[k], real) for k, (real, kind) in REAL[script].items() if not near(kind, f[k], real)}
    assert not missed, missed


def test_mavsdk_offboard_position(sitl_process):  # noqa: F811
    speed = 5.0
    m, system = _connect(sitl_process("px4", speed=speed))
    try:
        tel, act, off = Telemetry(system), Action(system), Offboard(system)
        wait_for(lambda: math.isfinite(_ned(tel)[0]), 10, "a local position")
        _offboard_start(tel, act, off, lambda: off.set_position_ned(PositionNedYaw(0.0, 0.0, 0.0, 0.0)))
        off.set_position_ned(PositionNedYaw(0.0, 0.0, -3.0, 0.0))
        wait_for(lambda: abs(_ned(tel)[2] + 3.0) < 0.2, 20 / speed + 5, "3 m up")
        off.set_position_ned(PositionNedYaw(5.0, 2.0, -3.0, 90.0))
        wait_for(lambda: math.dist(_ned(tel), (5.0, 2.0, -3.0)) < 0.2, 20 / speed + 5, "at (5, 2, -3)")
        yaw = tel.attitude_euler().yaw_deg
        assert abs(yaw - 90.0) < 5.0, yaw
        _land(tel, act, speed)
    finally:
        m.destroy()
