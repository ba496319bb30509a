"""The companion's phase machine, pure: events in, actions and notices out.

    connect -> ready -> stream -> offboard -> arm -> take-off -> engaged -> ending -> done

- **connect**: until the autopilot's first heartbeat (:class:`Connected`).
- **ready**: until the autopilot can fly what we send, each of ``needs`` met
  (:class:`Condition`): its local origin known (the swarm frame), its hover
  thrust agreeing with the airframe's (or calibrated from), the vehicle at its
  mission start, the autopilot ready to arm; and the profile's thrust option
  (ArduPilot's GUID_OPTIONS) read and right, set, or refused. Not all met
  within ``ready_timeout_s`` (wall, :class:`Tick`): refused, with what is missing.
- **stream**: keep-alive setpoints (PX4 needs a stream before OFFBOARD) for
  ``settle_s`` of autopilot time (``rejoin_after_s`` after a re-engagement)
  and until every mission peer is heard (at most ``peer_wait_s``).
- **offboard**: the mode switch asked for; refused: back to stream.
- **arm**: the arm command goes out at the next sample, before its setpoint
  (repeatable in lockstep); refused: asked again after ``arm_retry_s``,
  doubling, until ``arm_timeout_s``, then refused with the autopilot's own
  reason (its STATUSTEXT, which comes after the ACK).
- **take-off**: armed. ``direct``: the paper controller engages at the next
  sample. ``ramp``: level body rates and a thrust ramp to ``ramp_to`` of
  hover over ``ramp_s`` until the vehicle is airborne (ArduCopter ignores
  thrust for ARMING_DELAY_SEC and integrates rates into an attitude target
  while on the ground), then engaged; not airborne within
  ``takeoff_timeout_s``: the end action, exit 1.
- **engaged**: a control step per sample on the mission clock, which starts at
  the first engaged sample (a re-engagement keeps it); leaving offboard
  re-engages (``reengage: auto``, still armed) or aborts; a failed check in
  flight (:class:`CheckFailed`) ends the mission with exit 1.
- **ending**: the vehicle's verdict asked for (:class:`Judge`), the end action
  (hold or land) asked for; hold: its ACK ends the run; land: the disarm does
  (at most ``land_timeout_s``). A stop request in flight ends here too, with
  hold, exit 1.

The exit code is 0 only when this vehicle met the mission's criteria
(:class:`Verdict`) and its end action was done. Leaving, the thrust option
the companion changed is set back (:class:`SetThrustOption`).

No sockets, clocks or files: time comes in with the samples (autopilot time),
wall-clock matters (deadlines, a silent autopilot, a stop request) come in as
events. :func:`advance` is the machine; :class:`PhaseMachine` keeps its state.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from enum import Enum

from companion.core.events import (Ack, AskAgain, AutopilotLost, Changed, CheckFailed, Command, Condition,
                                   Connected, Control, Heartbeat, Judge, KeepAlive, Notice, Ramp,
                                   RequestStreams, RestartReference, Sample, SetThrustOption, StatusText,
                                   Stop, ThrustOption, Tick, Verdict)
from companion.link.mavlink_codec import mavlink

EXIT_DONE, EXIT_ABORTED, EXIT_BAD_INPUT, EXIT_LINK = 0, 1, 2, 3
ARM_RETRY_MAX_S = 8.0
ASK_AGAIN_S = 2.0  # wall: unanswered requests of the ready phase go out again
STOP_WAIT_S = 1.0  # wall: how long a stop request waits for its hold's ACK


class Phase(Enum):
    CONNECT = "connect"
    READY = "ready"
    STREAM = "stream"
    OFFBOARD = "offboard"
    ARM = "arm"
    TAKEOFF = "take-off"
    ENGAGED = "engaged"
    ENDING = "ending"
    DONE = "done"


@dataclass(frozen=True)
class PhaseConfig:
    duration_s: float  # mission time flown engaged
    end_action: str = "hold"  # "hold" or "land"
    reengage: str = "never"  # "never" or "auto"
    rejoin_after_s: float = 1.0
    thrust_param: str | None = None  # a parameter that must have thrust_bit set (ArduPilot)
    thrust_bit: int = 0
    may_set_thrust_option: bool = False
    settle_s: float = 1.0  # keep-alive streaming before the first offboard request
    peer_wait_s: float = 20.0  # longest wait for the mission's peers before engaging
    needs: tuple = ()  # Condition names to be met before streaming
    ready_timeout_s: float = 90.0  # wall
    arm_retry_s: float = 1.0
    arm_timeout_s: float = 30.0
    takeoff: str = "direct"  # or "ramp"
    takeoff_timeout_s: float = 10.0
    ramp_s: float = 2.0
    ramp_to: float = 1.15  # of the hover thrust
    land_timeout_s: float = 60.0

    @classmethod
    def from_mission(cls, mission, profile, may_set_thrust_option: bool = False,
                     needs: tuple = ()) -> "PhaseConfig":
        f = mission.flight
        c = f.companion
        return cls(f.duration_s, f.end_action, c.reengage, c.rejoin_after_s, profile.thrust_param,
                   profile.thrust_bit, may_set_thrust_option, needs=tuple(needs),
                   ready_timeout_s=c.ready_timeout_s, arm_retry_s=c.arm_retry_s,
                   arm_timeout_s=c.arm_timeout_s,
                   takeoff=profile.takeoff if c.takeoff == "auto" else c.takeoff,
                   takeoff_timeout_s=c.takeoff_timeout_s, land_timeout_s=c.land_timeout_s)


@dataclass(frozen=True)
class PhaseState:
    phase: Phase = Phase.CONNECT
    exit_code: int = EXIT_DONE
    first_sample_s: float | None = None  # of the current streaming period
    last_sample_s: float | None = None
    t0: float | None = None  # autopilot time of mission time 0
    thrust_ok: bool = False
    thrust_option_was: int | None = None  # the value before the companion set it
    met: frozenset = frozenset()  # Conditions met
    waiting: tuple = ()  # (name, text) of the Conditions not met yet
    asked_wall_s: float = 0.0
    arm_due: bool = False
    arm_first_s: float | None = None  # the first arm command of this arming
    arm_refused_s: float | None = None  # the latest refusal, awaiting the retry
    arm_refusals: int = 0
    arm_result: int | None = None
    armed_s: float | None = None  # the arm ACK (take-off starts)
    rejoining: bool = False
    told_missing: bool = False
    status_text: str | None = None  # the autopilot's last STATUSTEXT
    ending: str | None = None  # the end action asked for
    end_acked: bool = False
    ending_s: float | None = None
    stopping: bool = False
    stop_wall_s: float | None = None

    @property
    def in_control(self) -> bool:
        """Armed in offboard: the controller's phases."""
        return self.phase in (Phase.TAKEOFF, Phase.ENGAGED)


def _go(st: PhaseState, out: list, new: Phase, reason: str, **changes) -> PhaseState:
    out.append(Changed(st.last_sample_s, st.phase, new, reason))
    return dataclasses.replace(st, phase=new, **changes)


def _finish(st: PhaseState, out: list, reason: str, **changes) -> PhaseState:
    """To DONE, setting back what the companion changed on the autopilot."""
    st = _go(st, out, Phase.DONE, reason, **changes)
    if st.thrust_option_was is not None:
        out.append(SetThrustOption(st.thrust_option_was))
    return st


def _end(cfg, st, out, action: str, reason: str, **changes) -> PhaseState:
    """To ENDING: ask for ``action``."""
    st = _go(st, out, Phase.ENDING, reason, ending=action, end_acked=False, ending_s=st.last_sample_s,
             **changes)
    out.append(Command(action))
    return st


def advance(cfg: PhaseConfig, st: PhaseState, event) -> tuple[PhaseState, list]:
    """The next state and what to do, in order, for one event."""
    out: list = []
    if st.phase is Phase.DONE:
        return st, out
    handler = _HANDLERS[type(event)]
    return handler(cfg, st, event, out), out


def _maybe_ready(cfg, st, out) -> PhaseState:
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
    if ev.ok is None:
        return dataclasses.replace(st, met=st.met - {ev.name}, waiting=waiting + ((ev.name, ev.text),))
    if ev.ok is False:
        return _finish(st, out, ev.text, exit_code=EXIT_ABORTED)
    if ev.name not in st.met:
        out.append(Notice(ev.name, ev.text))
    st = dataclasses.replace(st, met=st.met | {ev.name}, waiting=waiting)
    return _maybe_ready(cfg, st, out)


def _on_thrust_option(cfg, st, ev: ThrustOption, out):
    if ev.value & cfg.thrust_bit:
        if not st.thrust_ok:
            out.append(Notice("thrust option", f"{cfg.thrust_param} = {ev.value} has bit {cfg.thrust_bit}: "
                                               f"thrust is thrust"))
            st = dataclasses.replace(st, thrust_ok=True)
        return _maybe_ready(cfg, st, out)
    if st.thrust_ok:  # it was right, and now is not (someone else set it)
        return st
    if cfg.may_set_thrust_option:
        out.append(Notice("setting thrust option", f"setting {cfg.thrust_param} bit {cfg.thrust_bit} "
                                                   f"so thrust is thrust, not climb rate (set back "
                                                   f"to {ev.value} on exit)"))
        out.append(SetThrustOption(ev.value | cfg.thrust_bit))
        return dataclasses.replace(st, thrust_option_was=ev.value if st.thrust_option_was is None
                                   else st.thrust_option_was)
    return _finish(st, out,
                   f"refusing to fly: {cfg.thrust_param} = {ev.value} lacks bit {cfg.thrust_bit}, so "
                   f"ArduPilot would read thrust as a climb rate (pass --set-guid-options to set it)",
                   exit_code=EXIT_ABORTED)


def _on_tick(cfg, st, ev: Tick, out):
    if st.phase is Phase.READY:
        if ev.wall_s > cfg.ready_timeout_s:
            missing = [t for _, t in st.waiting] or [
                n for n in cfg.needs if n not in st.met] + ([] if st.thrust_ok else [f"{cfg.thrust_param}"])
            return _finish(st, out, f"refusing to fly: not ready after {cfg.ready_timeout_s:g} s: "
                                    f"{'; '.join(missing) or 'no state samples'}", exit_code=EXIT_ABORTED)
        if ev.wall_s - st.asked_wall_s >= ASK_AGAIN_S:
            out.append(AskAgain())
            return dataclasses.replace(st, asked_wall_s=ev.wall_s)
        return st
    if st.stopping:
        if st.stop_wall_s is None:
            return dataclasses.replace(st, stop_wall_s=ev.wall_s)
        if ev.wall_s - st.stop_wall_s > STOP_WAIT_S:
            return _finish(st, out, f"stopped on request; {st.ending} not acknowledged within "
                                    f"{STOP_WAIT_S:g} s")
    return st


def _peers_ready(cfg, st, ev: Sample, out) -> tuple[bool, PhaseState]:
    if not ev.missing_peers:
        return True, st
    if ev.time_s - st.first_sample_s > cfg.peer_wait_s:
        if not st.told_missing:
            out.append(Notice("peers missing", f"engaging without peers {sorted(ev.missing_peers)}"))
            st = dataclasses.replace(st, told_missing=True)
        return True, st
    return False, st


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
    return dataclasses.replace(st, arm_refused_s=None)


def _on_sample(cfg, st, ev: Sample, out):
    if st.phase is Phase.CONNECT:
        return st
    st = dataclasses.replace(st, last_sample_s=ev.time_s,
                             first_sample_s=ev.time_s if st.first_sample_s is None else st.first_sample_s)
    if st.arm_due:
        out.append(Command("arm"))
        st = dataclasses.replace(st, arm_due=False, arm_first_s=ev.time_s)
    if st.phase is Phase.ARM and st.arm_refused_s is not None:
        st = _arm_retry(cfg, st, ev, out)
        if st.phase is Phase.DONE:
            return st
    if st.phase is Phase.STREAM:
        wait = cfg.rejoin_after_s if st.rejoining else cfg.settle_s
        if ev.time_s - st.first_sample_s >= wait:
            ready, st = _peers_ready(cfg, st, ev, out)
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
            st = dataclasses.replace(st, t0=ev.time_s)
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
        return dataclasses.replace(st, arm_refusals=n, arm_refused_s=st.last_sample_s, arm_result=ev.result)
    if ev.command == mavlink.MAV_CMD_DO_SET_MODE and st.phase is Phase.ENDING and not st.end_acked:
        if not ok:
            return _finish(st, out, f"{st.ending} refused (result {ev.result})", exit_code=EXIT_ABORTED)
        if st.stopping:
            return _finish(st, out, f"stopped on request: {st.ending} accepted")
        if st.ending == "land":
            out.append(Notice("landing", "land accepted; waiting for the disarm"))
            return dataclasses.replace(st, end_acked=True, ending_s=st.last_sample_s)
        return _finish(st, out, f"mission complete: {st.ending} accepted")
    return st


def _on_heartbeat(cfg, st, ev: Heartbeat, out):
    if st.phase is Phase.ENDING and st.ending == "land" and st.end_acked and not ev.armed:
        return _finish(st, out, "mission complete: landed and disarmed")
    if not st.in_control or (ev.armed and ev.offboard):
        return st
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
    return dataclasses.replace(st, status_text=ev.text)


def _on_verdict(cfg, st, ev: Verdict, out):
    out.append(Notice("verdict", ev.text))
    return st if ev.ok else dataclasses.replace(st, exit_code=EXIT_ABORTED)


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
        return dataclasses.replace(st, stopping=True, exit_code=EXIT_ABORTED)
    return _finish(st, out, "stopping on request" + (" (the vehicle keeps landing)" if st.ending else ""),
                   exit_code=EXIT_ABORTED)


def _on_lost(cfg, st, ev: AutopilotLost, out):
    return _finish(st, out, f"autopilot lost: nothing heard from it for {ev.silent_s:g} s; "
                            f"stopped commanding", exit_code=EXIT_LINK)


_HANDLERS = {Connected: _on_connected, ThrustOption: _on_thrust_option, Sample: _on_sample, Ack: _on_ack,
             Heartbeat: _on_heartbeat, StatusText: _on_status_text, Stop: _on_stop,
             AutopilotLost: _on_lost, Condition: _on_condition, Tick: _on_tick, Verdict: _on_verdict,
             CheckFailed: _on_check_failed}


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
