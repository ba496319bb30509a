"""The SITL autopilot's flight logic as a pure state machine: modes, arming, failsafes."""

import numpy as np
import pytest

from companion.lib.mavlink.codec import mavlink
from sitl.autopilot.machine import (FORCE_DISARM_MAGIC, HEALTH_DENIED, PX4_AUTO_LOITER, PX4_MAIN_AUTO,
                                    PX4_MAIN_OFFBOARD, Autopilot, Mode, Params, Setpoint)

AIR = np.array([0.0, 0.0, -10.0])
GROUND = np.zeros(3)
NAN = float("nan")
SET_MODE = mavlink.MAV_CMD_DO_SET_MODE
ARM = mavlink.MAV_CMD_COMPONENT_ARM_DISARM
CUSTOM = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED


def stream(ap, t0, t1, hz=50.0, rates=(0.0, 0.0, 0.0), thrust=0.5):
    for t in np.arange(t0, t1, 1.0 / hz):
        ap.on_setpoint(Setpoint(float(t), np.array(rates), None, thrust))


def texts(ap, wire_only=False):
    return [text for _, text, wire in ap.take_messages() if wire or not wire_only]


def engaged(t=1.0):
    ap = Autopilot()
    stream(ap, 0.0, t)
    assert ap.command(t, SET_MODE, [CUSTOM, PX4_MAIN_OFFBOARD, 0], GROUND) == mavlink.MAV_RESULT_ACCEPTED
    assert ap.command(t, ARM, [1, 0], GROUND) == mavlink.MAV_RESULT_ACCEPTED
    ap.take_messages()
    return ap


def test_starts_disarmed_in_hold_and_idles():
    ap = Autopilot()
    assert not ap.armed and ap.mode is Mode.HOLD and ap.base_mode == 29  # as PX4 SIH
    assert ap.update(0.0, GROUND, True).kind == "idle"
    assert ap.landed_state() == mavlink.MAV_LANDED_STATE_ON_GROUND


def test_offboard_is_accepted_while_disarmed_without_a_stream_as_px4_does():
    ap = Autopilot()
    assert ap.command(0.0, SET_MODE, [CUSTOM, PX4_MAIN_OFFBOARD, 0], GROUND) == mavlink.MAV_RESULT_ACCEPTED
    assert ap.mode is Mode.OFFBOARD and "Mode changed to Offboard" in texts(ap)
    # ... but arming is then refused, with PX4's text and result (TEMPORARILY_REJECTED)
    assert ap.command(0.5, ARM, [1, 0], GROUND) == mavlink.MAV_RESULT_TEMPORARILY_REJECTED
    assert not ap.armed and texts(ap, wire_only=True) == [HEALTH_DENIED]
    stream(ap, 0.5, 0.6)  # PX4 v1.15 (offboardCheck): one setpoint within COM_OF_LOSS_T is the signal
    assert ap.command(1.8, ARM, [1, 0], GROUND) == mavlink.MAV_RESULT_TEMPORARILY_REJECTED  # 1.3 s old
    stream(ap, 1.9, 2.0)
    assert ap.command(2.0, ARM, [1, 0], GROUND) == mavlink.MAV_RESULT_ACCEPTED and ap.armed
    assert "Armed by external command" in texts(ap, wire_only=True)


def test_armed_the_switch_to_offboard_needs_the_stream():
    ap = Autopilot()
    assert ap.command(0.0, ARM, [1, 0], GROUND) == mavlink.MAV_RESULT_ACCEPTED
    assert ap.command(0.0, SET_MODE, [CUSTOM, PX4_MAIN_OFFBOARD, 0], GROUND) \
        == mavlink.MAV_RESULT_TEMPORARILY_REJECTED
    stream(ap, 0.0, 1.0)
    assert ap.command(1.0, SET_MODE, [CUSTOM, PX4_MAIN_OFFBOARD, 0], GROUND) == mavlink.MAV_RESULT_ACCEPTED


def test_not_ready_to_arm_until_the_estimator_is():
    ap = Autopilot(Params(ready_after_s=40.0))
    assert ap.system_status(10.0) == mavlink.MAV_STATE_UNINIT
    assert ap.command(10.0, ARM, [1, 0], GROUND) == mavlink.MAV_RESULT_TEMPORARILY_REJECTED
    assert texts(ap, wire_only=True) == [HEALTH_DENIED]
    assert ap.system_status(40.0) == mavlink.MAV_STATE_STANDBY
    assert ap.command(40.0, ARM, [1, 0], GROUND) == mavlink.MAV_RESULT_ACCEPTED
    assert ap.system_status(40.0) == mavlink.MAV_STATE_ACTIVE


@pytest.mark.parametrize("params, result", [
    ([1, NAN, NAN, NAN, NAN, NAN, NAN], mavlink.MAV_RESULT_ACCEPTED),  # MAVSDK's arm(): param2 unused
    ([NAN] * 7, mavlink.MAV_RESULT_DENIED),
    ([2, 0, 0, 0, 0, 0, 0], mavlink.MAV_RESULT_DENIED),
    ([1e30, 0, 0, 0, 0, 0, 0], mavlink.MAV_RESULT_DENIED),
])
def test_arm_with_nan_or_out_of_range_parameters(params, result):
    assert Autopilot().command(0.0, ARM, params, GROUND) == result


def test_set_mode_and_land_with_nan_parameters():
    ap = Autopilot()
    assert ap.command(0.0, SET_MODE, [CUSTOM, PX4_MAIN_OFFBOARD, NAN], GROUND) == mavlink.MAV_RESULT_ACCEPTED
    assert ap.command(0.0, SET_MODE, [NAN, PX4_MAIN_AUTO, PX4_AUTO_LOITER], GROUND) == mavlink.MAV_RESULT_DENIED
    assert ap.command(0.0, SET_MODE, [CUSTOM, NAN, NAN], GROUND) == mavlink.MAV_RESULT_DENIED
    assert ap.command(0.0, mavlink.MAV_CMD_NAV_LAND, [NAN] * 7, GROUND) == mavlink.MAV_RESULT_ACCEPTED
    assert ap.mode is Mode.LAND


def test_set_mode_without_the_custom_flag_or_an_unknown_mode_is_unsupported():
    ap = Autopilot()
    assert ap.command(0.0, SET_MODE, [0, PX4_MAIN_AUTO, PX4_AUTO_LOITER], GROUND) == mavlink.MAV_RESULT_UNSUPPORTED
    assert ap.command(0.0, SET_MODE, [CUSTOM, 9, 9], GROUND) == mavlink.MAV_RESULT_UNSUPPORTED
    assert ap.command(0.0, 12345, [0] * 7, GROUND) == mavlink.MAV_RESULT_UNSUPPORTED


def test_engaged_offboard_follows_the_setpoints():
    ap = engaged()
    out = ap.update(1.0, GROUND, True)
    assert out.kind == "rates" and out.setpoint.thrust == 0.5
    assert ap.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    q = np.array([1.0, 0.0, 0.0, 0.0])
    ap.on_setpoint(Setpoint(1.01, None, q, 0.4))
    assert ap.update(1.02, GROUND, True).kind == "attitude"


def test_arming_in_offboard_without_a_stream_is_denied():
    ap = Autopilot()
    stream(ap, 0.0, 1.0)
    ap.command(1.0, SET_MODE, [CUSTOM, PX4_MAIN_OFFBOARD, 0], GROUND)
    assert ap.command(5.0, ARM, [1, 0], GROUND) == mavlink.MAV_RESULT_TEMPORARILY_REJECTED  # stopped at 1 s
    assert not ap.armed


def test_offboard_loss_lands_then_disarms_as_px4_without_rc():
    p = Params()
    assert p.offboard_loss_timeout_s == 1.0 and p.offboard_loss_action == 0  # PX4's defaults
    ap = engaged()
    last = ap.setpoint.time
    out = ap.update(last + p.offboard_loss_timeout_s - 0.01, AIR, False)
    assert ap.mode is Mode.OFFBOARD and out.kind == "rates"
    t = last + p.offboard_loss_timeout_s + 0.01
    out = ap.update(t, AIR, False)
    # COM_OBL_RC_ACT 0 (Position) needs RC: PX4 SIH shows POSCTL (base_mode 209) and descends, no hold
    assert ap.mode is Mode.POSCTL and ap.failsafe == "offboard" and out.climb_rate == -p.land_speed_m_s
    assert ap.base_mode == 209
    assert ap.landed_state() == mavlink.MAV_LANDED_STATE_LANDING
    assert ap.system_status(t) == mavlink.MAV_STATE_CRITICAL
    msgs = ap.take_messages()
    assert any("Failsafe: offboard signal lost" in m for _, m, _ in msgs)
    assert not any(wire for _, _, wire in msgs)  # PX4 sends no STATUSTEXT for it
    t_ground = t + 20.0
    ap.update(t_ground, GROUND, True)
    assert ap.armed  # landed, but not long enough
    assert ap.update(t_ground + p.disarm_after_land_s + p.land_detect_s - 0.01, GROUND, True).kind != "idle"
    assert ap.armed  # PX4's land detector (LNDMC_TRIG_TIME), then COM_DISARM_LAND
    assert ap.update(t_ground + p.disarm_after_land_s + p.land_detect_s, GROUND, True).kind == "idle"
    assert not ap.armed and texts(ap, wire_only=True) == ["Landing detected", "Disarmed by landing"]
    # the failsafe clears with the disarm: PX4 is back in OFFBOARD, not ready without a stream
    assert ap.mode is Mode.OFFBOARD and ap.base_mode == 1
    assert ap.system_status(t_ground + 5.0) == mavlink.MAV_STATE_UNINIT


@pytest.mark.parametrize("action, mode, armed", [(4, Mode.LAND, True), (5, Mode.HOLD, True),
                                                 (6, Mode.OFFBOARD, False), (7, Mode.OFFBOARD, False)])
def test_offboard_loss_action_per_com_obl_rc_act(action, mode, armed):
    ap = engaged()
    ap.params.offboard_loss_action = action
    out = ap.update(2.5, AIR, False)
    assert ap.mode is mode and ap.armed is armed
    assert out.kind == ("idle" if not armed else "position")


def test_disarming_in_flight_needs_the_force_magic():
    ap = engaged()
    ap.update(1.0, AIR, False)
    assert ap.command(1.0, ARM, [0, 0], AIR) == mavlink.MAV_RESULT_TEMPORARILY_REJECTED
    assert ap.command(1.0, ARM, [0, FORCE_DISARM_MAGIC], AIR) == mavlink.MAV_RESULT_ACCEPTED
    assert not ap.armed


def test_takeoff_climbs_to_its_altitude_then_holds():
    p = Params()
    ap = Autopilot()
    assert ap.command(0.0, mavlink.MAV_CMD_NAV_TAKEOFF, [0] * 7, GROUND) == mavlink.MAV_RESULT_DENIED
    ap.command(0.0, ARM, [1, 0], GROUND)
    assert ap.command(0.0, mavlink.MAV_CMD_NAV_TAKEOFF, [0] * 7, GROUND) == mavlink.MAV_RESULT_ACCEPTED
    assert ap.landed_state() == mavlink.MAV_LANDED_STATE_ON_GROUND
    outs, pos = [], GROUND.copy()
    for t in np.arange(1, 2000) * 0.01:  # 100 Hz; the vehicle goes where the position target is
        out = ap.update(t, pos, bool(pos[2] >= GROUND[2]))
        outs.append((t, out))
        if out.kind == "position":
            pos = np.where(np.isfinite(out.target), out.target, pos)
        if ap.mode is Mode.HOLD:
            break
    first = next(t for t, out in outs if out.kind == "position")
    assert first >= p.spoolup_time_s  # COM_SPOOLUP_TIME: the rotors spool up first
    ramp = [out for t, out in outs if first <= t < first + p.takeoff_ramp_s - 0.1]
    assert all(out.kind == "position" for out in ramp)  # MPC_TKO_RAMP_T: PX4's take-off trajectory
    progress = [out.takeoff_ramp for out in ramp if out.takeoff_ramp is not None]
    assert progress[0] < 0.1 and progress == sorted(progress)  # the upward limit ramps
    assert ap.mode is Mode.HOLD and pos[2] == pytest.approx(-p.takeoff_alt_m, abs=0.3), (ap.mode, pos)


def test_hold_on_the_ground_keeps_the_rotors_idle():
    ap = Autopilot()
    ap.command(0.0, ARM, [1, 0], GROUND)
    assert ap.armed and ap.update(0.1, GROUND, True).kind == "idle"


@pytest.mark.parametrize("mode", list(Mode))
def test_px4_custom_modes_round_trip(mode):
    main, sub = (mode.custom_mode >> 16) & 0xFF, (mode.custom_mode >> 24) & 0xFF
    assert Mode.from_px4(main, sub) is mode
