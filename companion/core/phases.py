"""The companion's phase machine, pure: events in, actions and notices out.

    connect -> ready -> stream -> offboard -> arm -> take-off -> engaged -> ending -> done

What each phase waits for and where it goes is in :mod:`companion.core.phase_types`
(with the configuration, the state and the exit codes). No sockets, clocks or
files: time comes in with the samples (autopilot time), wall-clock matters come in
as events. :func:`advance` is the machine; :class:`PhaseMachine` keeps its state.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from companion.core.events import (Ack, AskAgain, AutopilotLost, Changed, CheckFailed, Command, Condition, Connected,
                                   Control, Heartbeat, Judge, KeepAlive, Notice, Operator, Ramp, RequestStreams,
                                   RestartReference, Sample, SetThrustOption, StatusText, Stop, ThrustOption, Tick,
                                   Verdict)
from companion.core import preflight
from companion.core.fence import FenceBreach, on_breach
from companion.core.operator import killed, on_operator
from companion.core.phase_types import (ARM_RETRY_MAX_S, ASK_AGAIN_S, EXIT_ABORTED, EXIT_BAD_INPUT,  # noqa: F401
                                        EXIT_DONE, EXIT_LINK, STOP_WAIT_S, Phase, PhaseConfig, PhaseState, _end,
                                        _finish, _go, _peers_ready, _replace)
from companion.lib.mavlink.codec import mavlink


def advance(cfg: PhaseConfig, st: PhaseState, event) -> tuple[PhaseState, list]:
    """The next state and what to do, in order, for one event."""
    out: list = []
    if st.phase is Phase.DONE:
        return st, out
    handler = _HANDLERS[type(event)]
    return handler(cfg, st, event, out), out


def _maybe_ready(cfg, st, out) -> PhaseState:
    if st.phase is Phase.READY and cfg.check:  # the preflight: its verdict, once every check is answered
        return preflight.verdict(cfg, st, out)
    if st.phase is Phase.READY and st.thrust_ok and all(n in st.met for n in cfg.needs):
        st = _go(st, out, Phase.STREAM, "ready")
    return st


def _on_connected(cfg, st, ev: Connected, out):
    if st.phase is not Phase.CONNECT:
        return st
    name = {mavlink.MAV_AUTOPILOT_PX4: "PX4", mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA: "ArduPilot"}.get(
        ev.autopilot, str(ev.autopilot))
    st = _go(st, out, Phase.READY, f"autopilot {ev.system}/{ev.component} found ({name})",
             thrust_ok=cfg.thrust_param is None)
    out.append(RequestStreams(cfg.thrust_param))
    return _maybe_ready(cfg, st, out)


def _on_condition(cfg, st, ev: Condition, out):
    if st.phase not in (Phase.CONNECT, Phase.READY):
        return st
    waiting = tuple((n, t) for n, t in st.waiting if n != ev.name)
    st = _replace(st, results=preflight.noted(st.results, ev.name, ev.ok, ev.text))
    if ev.ok is None:
        return _replace(st, met=st.met - {ev.name}, waiting=waiting + ((ev.name, ev.text),))
    if ev.ok is False and not cfg.check:  # checking, a refusal is one no-go row among the others
        return _finish(st, out, ev.text, exit_code=EXIT_ABORTED)
    if ev.ok and ev.name not in st.met:
        out.append(Notice(ev.name, ev.text))
    st = _replace(st, met=st.met | {ev.name} if ev.ok else st.met - {ev.name}, waiting=waiting)
    return _maybe_ready(cfg, st, out)


def _on_thrust_option(cfg, st, ev: ThrustOption, out):
    if cfg.check:  # read, never written
        return _maybe_ready(cfg, preflight.thrust_option(cfg, st, ev.value), out)
    if ev.value & cfg.thrust_bit:
        if not st.thrust_ok:
            out.append(Notice("thrust option", f"{cfg.thrust_param} = {ev.value} has bit {cfg.thrust_bit}: "
                                               f"thrust is thrust"))
            st = _replace(st, thrust_ok=True)
        return _maybe_ready(cfg, st, out)
    if st.thrust_ok:  # it was right, and now is not (someone else set it)
        return st
    if cfg.may_set_thrust_option:
        out.append(Notice("setting thrust option", f"setting {cfg.thrust_param} bit {cfg.thrust_bit} "
                                                   f"so thrust is thrust, not climb rate (set back "
                                                   f"to {ev.value} on exit)"))
        out.append(SetThrustOption(ev.value | cfg.thrust_bit))
        return _replace(st, thrust_option_was=ev.value if st.thrust_option_was is None
                                   else st.thrust_option_was)
    return _finish(st, out,
                   f"refusing to fly: {cfg.thrust_param} = {ev.value} lacks bit {cfg.thrust_bit.bit_length() - 1} "
                   f"(value {cfg.thrust_bit}), so "
                   f"ArduPilot would read thrust as a climb rate (pass --set-guid-options to set it)",
                   exit_code=EXIT_ABORTED)


def _on_tick(cfg, st, ev: Tick, out):
    if st.phase is Phase.READY:
        if ev.wall_s > cfg.ready_timeout_s and cfg.check:
            return preflight.deadline(cfg, st, out)
        if ev.wall_s > cfg.ready_timeout_s:
            missing = [t for _, t in st.waiting] or [
                n for n in cfg.needs if n not in st.met] + ([] if st.thrust_ok else [f"{cfg.thrust_param}"])
            return _finish(st, out, f"refusing to fly: not ready after {cfg.ready_timeout_s:g} s: "
                                    f"{'; '.join(missing) or 'no state samples'}", exit_code=EXIT_ABORTED)
        if ev.wall_s - st.asked_wall_s >= ASK_AGAIN_S:
            out.append(AskAgain())  # and what it waits for, every time: it never waits silently
            out.append(preflight.waiting_notice(cfg, st) if cfg.check else preflight.ready_notice(cfg, st))
            return _replace(st, asked_wall_s=ev.wall_s)
        return st
    if st.stopping:
        if st.stop_wall_s is None:
            return _replace(st, stop_wall_s=ev.wall_s)
        if ev.wall_s - st.stop_wall_s > STOP_WAIT_S:
            return _finish(st, out, f"stopped on request; {st.ending} not acknowledged within "
                                    f"{STOP_WAIT_S:g} s")
    return st


def _arm_retry(cfg, st, ev: Sample, out) -> PhaseState:
    backoff = min(cfg.arm_retry_s * 2 ** (st.arm_refusals - 1), ARM_RETRY_MAX_S)
    if ev.time_s - st.arm_refused_s < backoff:
        return st
    if ev.time_s - st.arm_first_s >= cfg.arm_timeout_s:
        why = f": {st.status_text}" if st.status_text else ""
        return _finish(st, out, f"arming refused {st.arm_refusals} times over "
                                f"{ev.time_s - st.arm_first_s:.0f} s (result {st.arm_result}{why}); "
                                f"aborting", exit_code=EXIT_ABORTED)
    out.append(Command("arm"))
    return _replace(st, arm_refused_s=None)


def _on_sample(cfg, st, ev: Sample, out):
    if st.phase is Phase.CONNECT:
        return st
    st = _replace(st, last_sample_s=ev.time_s,
                             first_sample_s=ev.time_s if st.first_sample_s is None else st.first_sample_s)
    if cfg.check:  # checking: nothing is sent (no keep-alive setpoint either)
        return st
    if st.arm_due:
        out.append(Command("arm"))
        st = _replace(st, arm_due=False, arm_first_s=ev.time_s)
    if st.phase is Phase.ARM and st.arm_refused_s is not None:
        st = _arm_retry(cfg, st, ev, out)
        if st.phase is Phase.DONE:
            return st
    if st.phase is Phase.STREAM:
        wait = cfg.rejoin_after_s if st.rejoining else cfg.settle_s
        if ev.time_s - st.first_sample_s >= wait:
            if not st.settled:
                st = _replace(st, settled=True)
            ready, st = _peers_ready(cfg, st, ev, out)
            if st.phase is Phase.DONE:
                return st
            if ready:
                st = _go(st, out, Phase.OFFBOARD, "requesting offboard")
                out.append(Command("offboard"))
    if st.phase is Phase.TAKEOFF:
        if cfg.takeoff == "direct" or st.t0 is not None:  # a re-engagement is airborne already
            st = _go(st, out, Phase.ENGAGED, "engaged")
        elif ev.airborne:
            st = _go(st, out, Phase.ENGAGED, f"airborne {ev.time_s - st.armed_s:.2f} s after arming; engaged")
        elif ev.time_s - st.armed_s > cfg.takeoff_timeout_s:
            st = _end(cfg, st, out, "land", f"not airborne {cfg.takeoff_timeout_s:g} s after arming at "
                                            f"{cfg.ramp_to:g} x the hover thrust: the thrust does not lift "
                                            f"this vehicle; landing", exit_code=EXIT_ABORTED)
        else:
            out.append(Ramp(cfg.ramp_to * min(1.0, (ev.time_s - st.armed_s) / cfg.ramp_s)))
            return st
    if st.phase is Phase.ENGAGED:
        if st.t0 is None:  # the mission clock starts once; a re-engagement keeps it
            st = _replace(st, t0=ev.time_s)
        t = ev.time_s - st.t0
        if t < cfg.duration_s:
            out.append(Control(t))
            return st
        out.append(Judge())
        st = _end(cfg, st, out, cfg.end_action, f"mission time up: {cfg.end_action}")
    if st.phase is Phase.ENDING and st.ending == "land" and st.end_acked \
            and ev.time_s - st.ending_s > cfg.land_timeout_s:
        return _finish(st, out, f"not disarmed {cfg.land_timeout_s:g} s after asking to land",
                       exit_code=EXIT_ABORTED)
    out.append(KeepAlive())
    return st


def _on_ack(cfg, st, ev: Ack, out):
    ok = ev.result == mavlink.MAV_RESULT_ACCEPTED
    if ev.command == mavlink.MAV_CMD_DO_SET_MODE and st.phase is Phase.OFFBOARD:
        if ok:
            return _go(st, out, Phase.ARM, "offboard accepted", arm_due=True, arm_refusals=0,
                       arm_refused_s=None)
        return _go(st, out, Phase.STREAM, f"offboard refused (result {ev.result}); retrying")
    if ev.command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM and st.phase is Phase.ARM:
        if ok:
            how = "engaging" if cfg.takeoff == "direct" or st.t0 is not None else \
                "taking off: level rates and a thrust ramp until airborne"
            return _go(st, out, Phase.TAKEOFF, f"armed; {how}", armed_s=st.last_sample_s)
        n = st.arm_refusals + 1
        retry = min(cfg.arm_retry_s * 2 ** (n - 1), ARM_RETRY_MAX_S)
        out.append(Notice("arming refused", f"arming refused (result {ev.result}); asking again in "
                                            f"{retry:g} s"))
        return _replace(st, arm_refusals=n, arm_refused_s=st.last_sample_s, arm_result=ev.result)
    if ev.command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM and st.phase is Phase.ENDING and st.ending == "kill":
        return killed(st, ok, ev.result, out)
    if ev.command == mavlink.MAV_CMD_DO_SET_MODE and st.phase is Phase.ENDING and not st.end_acked \
            and st.ending != "kill":
        if not ok:
            return _finish(st, out, f"{st.end_reason + ': ' if st.end_reason else ''}{st.ending} refused "
                                    f"(result {ev.result})", exit_code=EXIT_ABORTED)
        if st.stopping:
            return _finish(st, out, f"stopped on request: {st.ending} accepted")
        if st.ending == "land":
            out.append(Notice("landing", "land accepted; waiting for the disarm"))
            return _replace(st, end_acked=True, ending_s=st.last_sample_s)
        return _finish(st, out, f"{st.end_reason or 'mission complete'}: {st.ending} accepted")
    return st


def _on_heartbeat(cfg, st, ev: Heartbeat, out):
    if st.phase is Phase.ENDING and st.ending == "land" and st.end_acked and not ev.armed:
        return _finish(st, out, f"{st.end_reason or 'mission complete'}: landed and disarmed")
    if not st.in_control or (ev.armed and ev.offboard):
        return st
    if ev.failsafe is not None:  # the autopilot's own failsafe (its battery's): yield for good
        return _finish(st, out, f"{ev.failsafe}; stopped commanding, not re-engaging", exit_code=EXIT_ABORTED)
    if cfg.reengage == "auto" and ev.armed:
        out.append(RestartReference())
        return _go(st, out, Phase.STREAM, f"autopilot left offboard (now {ev.mode}); re-engaging after "
                                          f"{cfg.rejoin_after_s:g} s of healthy link",
                   first_sample_s=None, rejoining=True)
    return _finish(st, out, f"autopilot left offboard (now {ev.mode}, "
                            f"{'armed' if ev.armed else 'disarmed'}); not re-engaging "
                            f"(companion.reengage: {cfg.reengage})", exit_code=EXIT_ABORTED)


def _on_status_text(cfg, st, ev: StatusText, out):
    out.append(Notice("autopilot says", f"autopilot says: {ev.text}"))
    return _replace(st, status_text=ev.text)


def _on_verdict(cfg, st, ev: Verdict, out):
    out.append(Notice("verdict", ev.text))
    return st if ev.ok else _replace(st, exit_code=EXIT_ABORTED)


def _on_check_failed(cfg, st, ev: CheckFailed, out):
    if st.phase not in (Phase.TAKEOFF, Phase.ENGAGED):
        return st
    return _end(cfg, st, out, cfg.end_action, f"{ev.text}; {cfg.end_action}", exit_code=EXIT_ABORTED)


def _on_stop(cfg, st, ev: Stop, out):
    if st.stopping:
        return st
    if st.phase in (Phase.ARM, Phase.TAKEOFF, Phase.ENGAGED):  # armed, or about to be: hold
        return _end(cfg, st, out, "hold", "stopping on request: hold", exit_code=EXIT_ABORTED, stopping=True)
    if st.phase is Phase.ENDING and not st.end_acked:  # its end action is asked for already
        return _replace(st, stopping=True, exit_code=EXIT_ABORTED)
    return _finish(st, out, "stopping on request" + (" (the vehicle keeps landing)" if st.ending else ""),
                   exit_code=EXIT_ABORTED)


def _on_lost(cfg, st, ev: AutopilotLost, out):
    return _finish(st, out, f"autopilot lost: nothing heard from it for {ev.silent_s:g} s; "
                            f"stopped commanding", exit_code=EXIT_LINK)


_HANDLERS: dict[type, Callable[..., Any]] = {
             Connected: _on_connected, ThrustOption: _on_thrust_option, Sample: _on_sample, Ack: _on_ack,
             Heartbeat: _on_heartbeat, StatusText: _on_status_text, Stop: _on_stop,
             AutopilotLost: _on_lost, Condition: _on_condition, Tick: _on_tick, Verdict: _on_verdict,
             CheckFailed: _on_check_failed, Operator: on_operator, FenceBreach: on_breach}


class PhaseMachine:
    """:func:`advance` with its state kept, and every transition remembered."""

    def __init__(self, cfg: PhaseConfig, state: PhaseState | None = None):
        self.cfg = cfg
        self.state = PhaseState() if state is None else state
        self.history: list[Changed] = []

    @property
    def phase(self) -> Phase:
        return self.state.phase

    def handle(self, event) -> list:
        self.state, out = advance(self.cfg, self.state, event)
        self.history.extend(o for o in out if isinstance(o, Changed))
        return out
