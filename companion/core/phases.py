"""The companion's phase machine, pure: events in, actions and notices out.

    connect -> ready -> stream -> offboard -> arm -> take-off -> engaged -> ending -> done

- **connect**: until the autopilot's first heartbeat (:class:`Connected`).
- **ready**: the autopilot can fly what we send: the profile's thrust option
  (ArduPilot's GUID_OPTIONS) is read and right, set, or refused.
- **stream**: keep-alive setpoints (PX4 needs a stream before OFFBOARD) for
  ``settle_s`` of autopilot time (``rejoin_after_s`` after a re-engagement)
  and until every mission peer is heard (at most ``peer_wait_s``).
- **offboard**: the mode switch asked for; refused: back to stream.
- **arm**: the arm command goes out at the next sample, before its setpoint
  (repeatable in lockstep); refused: abort.
- **take-off**: armed; the paper controller engages at the next sample.
- **engaged**: a control step per sample on the mission clock, which starts at
  the first engaged sample (a re-engagement keeps it); leaving offboard
  re-engages (``reengage: auto``, still armed) or aborts.
- **ending**: the end action (hold or land) asked for; its ACK ends the run.

No sockets, clocks or files: time comes in with the samples (autopilot time),
wall-clock matters (a silent autopilot, a stop request) come in as events.
:func:`advance` is the machine; :class:`PhaseMachine` keeps its state.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from enum import Enum

from companion.core.events import (Ack, AutopilotLost, Changed, Command, Connected, Control, Heartbeat,
                                   KeepAlive, Notice, RequestStreams, RestartReference, Sample,
                                   SetThrustOption, StatusText, Stop, ThrustOption)
from companion.link.mavlink_codec import mavlink

EXIT_DONE, EXIT_ABORTED, EXIT_BAD_INPUT, EXIT_LINK = 0, 1, 2, 3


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

    @classmethod
    def from_mission(cls, mission, profile, may_set_thrust_option: bool = False) -> "PhaseConfig":
        f = mission.flight
        return cls(f.duration_s, f.end_action, f.companion.reengage,
                   f.companion.rejoin_after_s, profile.thrust_param, profile.thrust_bit,
                   may_set_thrust_option)


@dataclass(frozen=True)
class PhaseState:
    phase: Phase = Phase.CONNECT
    exit_code: int = EXIT_DONE
    first_sample_s: float | None = None  # of the current streaming period
    last_sample_s: float | None = None
    t0: float | None = None  # autopilot time of mission time 0
    thrust_ok: bool = False
    arm_due: bool = False
    rejoining: bool = False
    told_missing: bool = False
    status_text: str | None = None  # the autopilot's last STATUSTEXT

    @property
    def in_control(self) -> bool:
        """Armed in offboard: the controller's phases."""
        return self.phase in (Phase.TAKEOFF, Phase.ENGAGED)


def _go(st: PhaseState, out: list, new: Phase, reason: str, **changes) -> PhaseState:
    out.append(Changed(st.last_sample_s, st.phase, new, reason))
    return dataclasses.replace(st, phase=new, **changes)


def advance(cfg: PhaseConfig, st: PhaseState, event) -> tuple[PhaseState, list]:
    """The next state and what to do, in order, for one event."""
    out: list = []
    if st.phase is Phase.DONE:
        return st, out
    handler = _HANDLERS[type(event)]
    return handler(cfg, st, event, out), out


def _on_connected(cfg, st, ev: Connected, out):
    if st.phase is not Phase.CONNECT:
        return st
    name = {mavlink.MAV_AUTOPILOT_PX4: "PX4", mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA: "ArduPilot"}.get(
        ev.autopilot, str(ev.autopilot))
    st = _go(st, out, Phase.READY, f"autopilot {ev.system}/{ev.component} found ({name})",
             thrust_ok=cfg.thrust_param is None)
    out.append(RequestStreams(cfg.thrust_param))
    if st.thrust_ok:
        st = _go(st, out, Phase.STREAM, "ready")
    return st


def _on_thrust_option(cfg, st, ev: ThrustOption, out):
    if ev.value & cfg.thrust_bit:
        st = dataclasses.replace(st, thrust_ok=True)
        if st.phase is Phase.READY:
            st = _go(st, out, Phase.STREAM, f"{cfg.thrust_param} has bit {cfg.thrust_bit}: ready")
        return st
    if cfg.may_set_thrust_option:
        out.append(Notice("setting thrust option", f"setting {cfg.thrust_param} bit {cfg.thrust_bit} "
                                                   f"so thrust is thrust, not climb rate"))
        out.append(SetThrustOption(ev.value | cfg.thrust_bit))
        return st
    return _go(st, out, Phase.DONE,
               f"refusing to fly: {cfg.thrust_param} = {ev.value} lacks bit {cfg.thrust_bit}, so "
               f"ArduPilot would read thrust as a climb rate (pass --set-guid-options to set it)",
               exit_code=EXIT_ABORTED)


def _peers_ready(cfg, st, ev: Sample, out) -> tuple[bool, PhaseState]:
    if not ev.missing_peers:
        return True, st
    if ev.time_s - st.first_sample_s > cfg.peer_wait_s:
        if not st.told_missing:
            out.append(Notice("peers missing", f"engaging without peers {sorted(ev.missing_peers)}"))
            st = dataclasses.replace(st, told_missing=True)
        return True, st
    return False, st


def _on_sample(cfg, st, ev: Sample, out):
    if st.phase is Phase.CONNECT:
        return st
    st = dataclasses.replace(st, last_sample_s=ev.time_s,
                             first_sample_s=ev.time_s if st.first_sample_s is None else st.first_sample_s)
    if st.arm_due:
        out.append(Command("arm"))
        st = dataclasses.replace(st, arm_due=False)
    if st.phase is Phase.STREAM:
        wait = cfg.rejoin_after_s if st.rejoining else cfg.settle_s
        if ev.time_s - st.first_sample_s >= wait:
            ready, st = _peers_ready(cfg, st, ev, out)
            if ready:
                st = _go(st, out, Phase.OFFBOARD, "requesting offboard")
                out.append(Command("offboard"))
    if st.phase is Phase.TAKEOFF:
        st = _go(st, out, Phase.ENGAGED, "engaged")
    if st.phase is Phase.ENGAGED:
        if st.t0 is None:  # the mission clock starts once; a re-engagement keeps it
            st = dataclasses.replace(st, t0=ev.time_s)
        t = ev.time_s - st.t0
        if t < cfg.duration_s:
            out.append(Control(t))
            return st
        st = _go(st, out, Phase.ENDING, f"mission time up: {cfg.end_action}")
        out.append(Command(cfg.end_action))
    out.append(KeepAlive())
    return st


def _on_ack(cfg, st, ev: Ack, out):
    ok = ev.result == mavlink.MAV_RESULT_ACCEPTED
    if ev.command == mavlink.MAV_CMD_DO_SET_MODE and st.phase is Phase.OFFBOARD:
        if ok:
            return _go(st, out, Phase.ARM, "offboard accepted", arm_due=True)
        return _go(st, out, Phase.STREAM, f"offboard refused (result {ev.result}); retrying")
    if ev.command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM and st.phase is Phase.ARM:
        if ok:
            return _go(st, out, Phase.TAKEOFF, "armed; engaging")
        why = f": {st.status_text}" if st.status_text else ""
        return _go(st, out, Phase.DONE, f"arming refused (result {ev.result}{why}); aborting",
                   exit_code=EXIT_ABORTED)
    if ev.command == mavlink.MAV_CMD_DO_SET_MODE and st.phase is Phase.ENDING:
        return _go(st, out, Phase.DONE, f"mission complete: {cfg.end_action} "
                                        f"{'accepted' if ok else f'refused ({ev.result})'}")
    return st


def _on_heartbeat(cfg, st, ev: Heartbeat, out):
    if not st.in_control or (ev.armed and ev.offboard):
        return st
    if cfg.reengage == "auto" and ev.armed:
        out.append(RestartReference())
        return _go(st, out, Phase.STREAM, f"autopilot left offboard (now {ev.mode}); re-engaging after "
                                          f"{cfg.rejoin_after_s:g} s of healthy link",
                   first_sample_s=None, rejoining=True)
    return _go(st, out, Phase.DONE, f"autopilot left offboard (now {ev.mode}, "
                                    f"{'armed' if ev.armed else 'disarmed'}); not re-engaging "
                                    f"(companion.reengage: {cfg.reengage})", exit_code=EXIT_ABORTED)


def _on_status_text(cfg, st, ev: StatusText, out):
    out.append(Notice("autopilot says", f"autopilot says: {ev.text}"))
    return dataclasses.replace(st, status_text=ev.text)


def _on_stop(cfg, st, ev: Stop, out):
    return _go(st, out, Phase.DONE, "stopping on request")


def _on_lost(cfg, st, ev: AutopilotLost, out):
    return _go(st, out, Phase.DONE, f"autopilot lost: no heartbeat for {ev.silent_s:g} s; "
                                    f"stopped commanding", exit_code=EXIT_LINK)


_HANDLERS = {Connected: _on_connected, ThrustOption: _on_thrust_option, Sample: _on_sample, Ack: _on_ack,
             Heartbeat: _on_heartbeat, StatusText: _on_status_text, Stop: _on_stop,
             AutopilotLost: _on_lost}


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
