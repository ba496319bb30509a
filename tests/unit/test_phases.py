"""The phase machine: exact transitions and actions, no sockets or clocks."""

import pytest

from companion.core.events import (Ack, AskAgain, AutopilotLost, Changed, CheckFailed, Command, Condition, Connected,
                                   Control, Heartbeat, Judge, KeepAlive, Notice, Ramp, RequestStreams, RestartReference,
                                   Sample, SetThrustOption, StatusText, Stop, ThrustOption, Tick, Verdict)
from companion.core.phases import (EXIT_ABORTED, EXIT_DONE, EXIT_LINK, Phase, PhaseConfig, PhaseMachine, PhaseState,
                                   advance)
from companion.lib.mavlink.codec import mavlink

ACCEPTED, DENIED = mavlink.MAV_RESULT_ACCEPTED, mavlink.MAV_RESULT_DENIED
SET_MODE, ARM = mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_CMD_COMPONENT_ARM_DISARM
CFG = PhaseConfig(duration_s=5.0)


def _actions(out):
    return [o for o in out if not isinstance(o, Changed)]


def _engaged(cfg=CFG):
    """Connect, stream 1 s, offboard, arm: engaged at t = 1.02 s (mission time 0)."""
    m = PhaseMachine(cfg)
    assert _actions(m.handle(Connected(mavlink.MAV_AUTOPILOT_PX4))) == [RequestStreams(None)]
    assert m.phase is Phase.STREAM
    assert m.handle(Sample(0.0)) == [KeepAlive()]
    assert m.handle(Sample(0.99)) == [KeepAlive()]
    assert _actions(m.handle(Sample(1.0))) == [Command("offboard"), KeepAlive()]
    assert m.phase is Phase.OFFBOARD
    m.handle(Ack(SET_MODE, ACCEPTED))
    assert m.phase is Phase.ARM
    assert _actions(m.handle(Sample(1.01))) == [Command("arm"), KeepAlive()]  # before its setpoint
    m.handle(Ack(ARM, ACCEPTED))
    assert m.phase is Phase.TAKEOFF
    assert _actions(m.handle(Sample(1.02))) == [Control(0.0)]
    assert m.phase is Phase.ENGAGED and m.state.t0 == 1.02
    return m


def test_nominal_flight_visits_every_phase_in_order_and_ends_on_the_ack():
    m = _engaged()
    assert m.handle(Sample(3.52)) == [Control(pytest.approx(2.5, abs=1e-9))]
    out = m.handle(Sample(6.02))  # mission time 5 s: up
    assert _actions(out) == [Judge(), Command("hold"), KeepAlive()]
    assert m.phase is Phase.ENDING
    m.handle(Verdict(True, "mission criteria met"))
    m.handle(Ack(SET_MODE, ACCEPTED))
    assert m.phase is Phase.DONE and m.state.exit_code == EXIT_DONE
    assert [(c.old, c.new) for c in m.history] == [
        (Phase.CONNECT, Phase.READY), (Phase.READY, Phase.STREAM), (Phase.STREAM, Phase.OFFBOARD),
        (Phase.OFFBOARD, Phase.ARM), (Phase.ARM, Phase.TAKEOFF), (Phase.TAKEOFF, Phase.ENGAGED),
        (Phase.ENGAGED, Phase.ENDING), (Phase.ENDING, Phase.DONE)]
    assert [c.time_s for c in m.history][2:] == [1.0, 1.0, 1.01, 1.02, 6.02, 6.02]
    assert m.handle(Sample(7.0)) == []  # done is final


def test_land_is_the_end_action_when_the_mission_says_so():
    m = _engaged(PhaseConfig(duration_s=1.0, end_action="land", land_timeout_s=30.0))
    assert _actions(m.handle(Sample(2.02))) == [Judge(), Command("land"), KeepAlive()]
    m.handle(Ack(SET_MODE, ACCEPTED))
    assert m.phase is Phase.ENDING  # the ACK is not the end: the disarm is
    m.handle(Heartbeat(True, False, "LAND"))
    assert m.phase is Phase.ENDING
    m.handle(Heartbeat(False, False, "LAND"))
    assert m.phase is Phase.DONE and m.state.exit_code == EXIT_DONE
    assert m.history[-1].reason == "mission complete: landed and disarmed"


def test_a_land_that_never_disarms_is_not_a_success():
    m = _engaged(PhaseConfig(duration_s=1.0, end_action="land", land_timeout_s=30.0))
    m.handle(Sample(2.02))
    m.handle(Ack(SET_MODE, ACCEPTED))
    m.handle(Sample(32.0))
    assert m.phase is Phase.ENDING
    m.handle(Sample(32.03))
    assert m.phase is Phase.DONE and m.state.exit_code == EXIT_ABORTED
    assert m.history[-1].reason == "not disarmed 30 s after asking to land"


def test_the_exit_code_is_the_vehicles_verdict():
    m = _engaged()
    m.handle(Sample(6.02))
    assert m.handle(Verdict(False, "mission criteria not met: final error 1.2 m")) == [
        Notice("verdict", "mission criteria not met: final error 1.2 m")]
    m.handle(Ack(SET_MODE, ACCEPTED))
    assert m.phase is Phase.DONE and m.state.exit_code == EXIT_ABORTED


def test_refused_offboard_streams_again_and_asks_at_the_next_sample():
    m = PhaseMachine(CFG)
    m.handle(Connected(mavlink.MAV_AUTOPILOT_PX4))
    m.handle(Sample(0.0))
    m.handle(Sample(1.0))
    m.handle(Ack(SET_MODE, DENIED))
    assert m.phase is Phase.STREAM and m.history[-1].reason == "offboard refused (result 2); retrying"
    assert _actions(m.handle(Sample(1.01))) == [Command("offboard"), KeepAlive()]


def _to_arm(cfg=CFG):
    m = PhaseMachine(cfg)
    m.handle(Connected(mavlink.MAV_AUTOPILOT_PX4))
    for t in (0.0, 1.0):
        m.handle(Sample(t))
    m.handle(Ack(SET_MODE, ACCEPTED))
    assert _actions(m.handle(Sample(1.01))) == [Command("arm"), KeepAlive()]
    return m


def test_refused_arming_is_asked_again_with_backoff_then_refused_with_the_autopilots_reason():
    m = _to_arm(PhaseConfig(duration_s=5.0, arm_retry_s=1.0, arm_timeout_s=6.0))
    m.handle(Ack(ARM, DENIED))
    # PX4 says why after its ACK
    assert m.handle(StatusText(4, "Arming denied: Resolve system health failures first")) == [
        Notice("autopilot says", "autopilot says: Arming denied: Resolve system health failures first")]
    assert m.phase is Phase.ARM
    assert m.handle(Sample(1.5)) == [KeepAlive()]
    assert _actions(m.handle(Sample(2.02))) == [Command("arm"), KeepAlive()]  # 1 s after the refusal
    m.handle(Ack(ARM, DENIED))
    assert m.handle(Sample(3.5)) == [KeepAlive()]
    assert _actions(m.handle(Sample(4.03))) == [Command("arm"), KeepAlive()]  # 2 s: doubled
    m.handle(Ack(ARM, DENIED))
    assert m.handle(Sample(7.5)) == [KeepAlive()]
    m.handle(Sample(8.04))  # 4 s later: past arm_timeout_s since the first try
    assert m.phase is Phase.DONE and m.state.exit_code == EXIT_ABORTED
    assert m.history[-1].reason == ("arming refused 3 times over 7 s (result 2: Arming denied: Resolve "
                                    "system health failures first); aborting")


def test_arming_accepted_on_a_retry_flies():
    m = _to_arm()
    m.handle(Ack(ARM, DENIED))
    m.handle(Sample(2.02))
    m.handle(Ack(ARM, ACCEPTED))
    assert m.phase is Phase.TAKEOFF
    assert _actions(m.handle(Sample(2.03))) == [Control(0.0)]


def test_acks_of_other_commands_or_phases_change_nothing():
    m = _engaged()
    before = m.state
    assert m.handle(Ack(SET_MODE, ACCEPTED)) == [] and m.handle(Ack(ARM, DENIED)) == []
    assert m.state == before


@pytest.mark.parametrize("armed", [True, False])
def test_leaving_offboard_aborts_unless_reengaging(armed):
    m = _engaged()
    assert m.handle(Heartbeat(True, True, "OFFBOARD")) == []
    out = m.handle(Heartbeat(armed, False, "HOLD"))
    assert m.phase is Phase.DONE and m.state.exit_code == EXIT_ABORTED and _actions(out) == []
    assert "not re-engaging (companion.reengage: never)" in out[0].reason


def test_reengagement_waits_for_a_healthy_link_and_keeps_the_mission_clock():
    m = _engaged(PhaseConfig(duration_s=50.0, reengage="auto", rejoin_after_s=2.0))
    m.handle(Sample(10.02))
    out = m.handle(Heartbeat(True, False, "HOLD"))
    assert _actions(out) == [RestartReference()] and m.phase is Phase.STREAM
    assert m.handle(Sample(11.0)) == [KeepAlive()]  # the healthy period starts here
    assert m.handle(Sample(12.99)) == [KeepAlive()]
    assert _actions(m.handle(Sample(13.0))) == [Command("offboard"), KeepAlive()]
    m.handle(Ack(SET_MODE, ACCEPTED))
    m.handle(Sample(13.01))
    m.handle(Ack(ARM, ACCEPTED))
    assert m.handle(Sample(13.02))[-1] == Control(pytest.approx(12.0, abs=1e-9))
    assert m.state.t0 == 1.02
    assert sum(c.new is Phase.ENGAGED for c in m.history) == 2


def test_disarmed_vehicle_is_not_reengaged():
    m = _engaged(PhaseConfig(duration_s=50.0, reengage="auto"))
    m.handle(Heartbeat(False, False, "LAND"))
    assert m.phase is Phase.DONE and m.state.exit_code == EXIT_ABORTED


def test_the_start_barrier_waits_for_every_peer_then_refuses_on_the_ground():
    m = PhaseMachine(CFG)
    m.handle(Connected(mavlink.MAV_AUTOPILOT_PX4))
    m.handle(Sample(0.0, ("Q2",)))
    assert m.handle(Sample(5.0, ("Q2",))) == [KeepAlive()]  # settled at 1 s: the barrier from 5 s
    assert m.state.barrier_s == 5.0
    assert _actions(m.handle(Sample(25.0, ("Q2",)))) == [KeepAlive()]  # 20 s at the barrier
    out = m.handle(Sample(25.01, ("Q2",)))
    assert m.phase is Phase.DONE and m.state.exit_code == EXIT_ABORTED
    assert _actions(out) == []  # no setpoint, no offboard, no arming: it stays on the ground
    assert "peers Q2 not heard or not ready to fly within 20 s: refusing to take off" in out[-1].reason
    m2 = PhaseMachine(CFG)
    m2.handle(Connected(mavlink.MAV_AUTOPILOT_PX4))
    m2.handle(Sample(0.0, ("Q2",)))
    assert _actions(m2.handle(Sample(1.5))) == [Command("offboard"), KeepAlive()]  # ready: go


def test_missing_peers_engage_flies_without_them_and_says_so_once():
    cfg = PhaseConfig(duration_s=5.0, peer_wait_s=3.0, missing_peers="engage")
    m = PhaseMachine(cfg)
    m.handle(Connected(mavlink.MAV_AUTOPILOT_PX4))
    m.handle(Sample(0.0, ("Q2", "Q3")))
    assert m.handle(Sample(1.0, ("Q2", "Q3"))) == [KeepAlive()]  # settled: at the barrier from 1 s
    assert _actions(m.handle(Sample(4.0, ("Q2", "Q3")))) == [KeepAlive()]
    out = m.handle(Sample(4.02, ("Q2", "Q3")))
    assert _actions(out) == [Notice("peers missing", "engaging without peers Q2, Q3 (not heard or not ready "
                                                     "within 3 s; companion.missing_peers: engage)"),
                             Command("offboard"), KeepAlive()]


def test_a_reengagement_does_not_wait_at_the_barrier():
    m = _engaged(PhaseConfig(duration_s=50.0, reengage="auto"))
    m.handle(Heartbeat(True, False, "POSCTL"))  # a failsafe took it out of offboard
    assert m.phase is Phase.STREAM and m.state.rejoining
    m.handle(Sample(2.0, ("Q2",)))
    assert Command("offboard") in _actions(m.handle(Sample(3.1, ("Q2",))))


def test_the_phase_tells_the_peers_its_status():
    from companion.lib.swarm_status import ENDING, FLYING, PREPARING, READY
    m = PhaseMachine(CFG)
    assert m.state.peer_status == PREPARING
    m.handle(Connected(mavlink.MAV_AUTOPILOT_PX4))
    m.handle(Sample(0.0, ("Q2",)))
    m.handle(Sample(0.99, ("Q2",)))
    # streaming, not settled: not ready yet (a peer at the barrier would go a settle period early)
    assert m.phase is Phase.STREAM and m.state.peer_status == PREPARING
    m.handle(Sample(1.0, ("Q2",)))
    assert m.phase is Phase.STREAM and m.state.peer_status == READY  # settled, at the barrier
    m = _engaged()
    assert m.state.peer_status == FLYING
    m.handle(Sample(6.1))  # mission time up: hold
    assert m.phase is Phase.ENDING and m.state.peer_status == ENDING


ARDU = PhaseConfig(duration_s=5.0, thrust_param="GUID_OPTIONS", thrust_bit=8)


def test_thrust_option_read_right_makes_the_vehicle_ready():
    m = PhaseMachine(ARDU)
    assert _actions(m.handle(Connected(mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA))) == [RequestStreams("GUID_OPTIONS")]
    assert m.phase is Phase.READY
    assert m.handle(Sample(0.0)) == [KeepAlive()]
    assert m.handle(Sample(2.0)) == [KeepAlive()]  # not ready: no offboard request
    m.handle(ThrustOption(8 | 1))
    assert m.phase is Phase.STREAM
    assert _actions(m.handle(Sample(2.01))) == [Command("offboard"), KeepAlive()]


def test_thrust_option_is_set_when_allowed_and_refused_otherwise():
    import dataclasses
    m = PhaseMachine(dataclasses.replace(ARDU, may_set_thrust_option=True))
    m.handle(Connected(mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA))
    assert _actions(m.handle(ThrustOption(1)))[-1] == SetThrustOption(9)
    assert m.phase is Phase.READY
    m = PhaseMachine(ARDU)
    m.handle(Connected(mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA))
    m.handle(ThrustOption(0))
    assert m.phase is Phase.DONE and m.state.exit_code == EXIT_ABORTED
    assert m.history[-1].reason.startswith("refusing to fly: GUID_OPTIONS = 0 lacks bit 3 (value 8)")


def test_stop_in_flight_holds_and_exits_non_zero():
    m = _engaged()
    assert _actions(m.handle(Stop())) == [Command("hold")]
    assert m.phase is Phase.ENDING and m.state.stopping
    assert m.handle(Stop()) == []  # asked once
    assert _actions(m.handle(Sample(1.03))) == [KeepAlive()]  # no more control, still streaming
    m.handle(Ack(SET_MODE, ACCEPTED))
    assert m.phase is Phase.DONE and m.state.exit_code == EXIT_ABORTED
    assert m.history[-1].reason == "stopped on request: hold accepted"
    m = _engaged()  # the hold never acknowledged: the stop gives up after STOP_WAIT_S of wall time
    m.handle(Stop())
    m.handle(Tick(10.0))
    m.handle(Tick(10.5))
    assert m.phase is Phase.ENDING
    m.handle(Tick(11.1))
    assert m.phase is Phase.DONE and m.state.exit_code == EXIT_ABORTED


def test_stop_before_flight_and_a_lost_autopilot_end_the_run_with_their_codes():
    m = PhaseMachine(CFG)
    m.handle(Connected(mavlink.MAV_AUTOPILOT_PX4))
    assert _actions(m.handle(Stop())) == []
    assert m.phase is Phase.DONE and m.state.exit_code == EXIT_ABORTED
    m = _engaged()
    m.handle(AutopilotLost(3.0))
    assert m.state.exit_code == EXIT_LINK
    assert m.history[-1].reason == "autopilot lost: nothing heard from it for 3 s; stopped commanding"


NEEDS = PhaseConfig(duration_s=5.0, needs=("origin", "hover", "autopilot"), ready_timeout_s=30.0)


def test_ready_waits_for_every_condition_then_streams():
    m = PhaseMachine(NEEDS)
    m.handle(Connected(mavlink.MAV_AUTOPILOT_PX4))
    assert m.phase is Phase.READY
    m.handle(Condition("origin", None, "no local origin yet"))
    assert m.handle(Condition("hover", True, "hover thrust agrees")) == [Notice("hover", "hover thrust agrees")]
    m.handle(Condition("autopilot", True, "ready to arm"))
    assert m.handle(Sample(0.0)) == [KeepAlive()] and m.phase is Phase.READY
    m.handle(Condition("origin", True, "local origin known"))
    assert m.phase is Phase.STREAM
    assert _actions(m.handle(Sample(1.0))) == [Command("offboard"), KeepAlive()]


def test_not_ready_in_time_is_refused_naming_what_is_missing():
    m = PhaseMachine(NEEDS)
    m.handle(Connected(mavlink.MAV_AUTOPILOT_PX4))
    m.handle(Condition("origin", None, "no local origin from the autopilot yet"))
    m.handle(Condition("hover", True, "ok"))
    m.handle(Condition("autopilot", None, "autopilot not ready to arm: heartbeat system_status BOOT"))
    assert m.handle(Tick(2.0)) == [AskAgain(), Notice(  # unanswered requests go out again, and it says why
        "waiting", "origin check: no local origin from the autopilot yet; autopilot check: autopilot not ready "
                   "to arm: heartbeat system_status BOOT; waiting")]
    assert m.handle(Tick(3.0)) == []
    m.handle(Tick(30.5))
    assert m.phase is Phase.DONE and m.state.exit_code == EXIT_ABORTED
    assert m.history[-1].reason == ("refusing to fly: not ready after 30 s: no local origin from the autopilot "
                                    "yet; autopilot not ready to arm: heartbeat system_status BOOT")


def test_a_refused_condition_ends_the_run_with_its_line():
    m = PhaseMachine(NEEDS)
    m.handle(Connected(mavlink.MAV_AUTOPILOT_PX4))
    m.handle(Condition("hover", False, "refusing to fly: the autopilot's hover thrust MPC_THR_HOVER = 0.5, "
                                       "airframe hummingbird's 0.0978"))
    assert m.phase is Phase.DONE and m.state.exit_code == EXIT_ABORTED
    assert m.history[-1].reason.startswith("refusing to fly: the autopilot's hover thrust MPC_THR_HOVER = 0.5")


RAMP = PhaseConfig(duration_s=5.0, takeoff="ramp", ramp_s=2.0, ramp_to=1.2, takeoff_timeout_s=10.0)


def test_ramp_take_off_sends_level_rates_and_a_ramp_until_airborne_and_the_clock_starts_there():
    m = _to_arm(RAMP)
    m.handle(Ack(ARM, ACCEPTED))
    assert m.phase is Phase.TAKEOFF
    assert m.handle(Sample(1.01)) == [Ramp(0.0)]
    assert m.handle(Sample(2.01)) == [Ramp(pytest.approx(0.6))]
    assert m.handle(Sample(4.01)) == [Ramp(pytest.approx(1.2))]
    assert m.handle(Sample(5.0)) == [Ramp(pytest.approx(1.2))]  # held at ramp_to
    assert m.handle(Sample(5.01, airborne=True))[-1] == Control(0.0)
    assert m.phase is Phase.ENGAGED and m.state.t0 == 5.01  # not the arm ACK
    assert m.handle(Sample(6.01)) == [Control(pytest.approx(1.0))]


def test_ramp_take_off_that_never_lifts_lands_and_exits_non_zero():
    m = _to_arm(RAMP)
    m.handle(Ack(ARM, ACCEPTED))
    m.handle(Sample(11.0))
    assert m.phase is Phase.TAKEOFF
    assert _actions(m.handle(Sample(11.02))) == [Command("land"), KeepAlive()]
    assert m.phase is Phase.ENDING and m.state.exit_code == EXIT_ABORTED
    assert m.history[-1].reason.startswith("not airborne 10 s after arming")


def test_a_failed_climb_check_ends_the_mission_with_the_end_action_and_exit_1():
    m = _engaged()
    assert _actions(m.handle(CheckFailed("not climbing: risen 0.01 m"))) == [Command("hold")]
    assert m.phase is Phase.ENDING and m.state.exit_code == EXIT_ABORTED
    m.handle(Ack(SET_MODE, ACCEPTED))
    assert m.phase is Phase.DONE and m.state.exit_code == EXIT_ABORTED


def test_a_thrust_option_the_companion_set_is_set_back_on_exit():
    import dataclasses
    m = PhaseMachine(dataclasses.replace(ARDU, may_set_thrust_option=True))
    m.handle(Connected(mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA))
    m.handle(ThrustOption(1))
    m.handle(ThrustOption(9))  # the echo of the set
    assert m.phase is Phase.STREAM
    out = m.handle(AutopilotLost(3.0))
    assert _actions(out) == [SetThrustOption(1)]


def test_advance_is_pure():
    st = PhaseState()
    st2, out = advance(CFG, st, Connected(mavlink.MAV_AUTOPILOT_PX4))
    assert st == PhaseState() and st2.phase is Phase.STREAM
    assert advance(CFG, st, Connected(mavlink.MAV_AUTOPILOT_PX4)) == (st2, out)
    assert advance(CFG, st, Sample(1.0)) == (st, [])  # no samples before the autopilot is found


def test_the_fast_state_copy_is_dataclasses_replace():
    import dataclasses

    from companion.core.phases import _replace
    st = PhaseState(phase=Phase.ARM, met=frozenset({"origin"}), arm_refusals=2)
    changes = dict(last_sample_s=3.5, arm_due=True, waiting=(("x", "y"),))
    fast, ref = _replace(st, **changes), dataclasses.replace(st, **changes)
    assert fast == ref and fast is not st and st.last_sample_s is None  # the original is untouched
    with pytest.raises(dataclasses.FrozenInstanceError):
        fast.phase = Phase.DONE
    with pytest.raises(TypeError, match="no field"):
        _replace(st, lats_sample_s=1.0)
