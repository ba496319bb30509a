"""The phase machine's vocabulary (phases, configuration, state, exit codes) and what
each phase does; the machine itself is :mod:`companion.core.phases`. Pure.

    connect -> ready -> stream -> offboard -> arm -> take-off -> engaged -> ending -> done

- **connect**: until the autopilot's first heartbeat (:class:`Connected`).
- **ready**: until the autopilot can fly what we send, each of ``needs`` met
  (:class:`Condition`): its local origin known (the swarm frame), its hover
  thrust agreeing with the airframe's (or calibrated from), the vehicle at its
  mission start, the autopilot ready to arm; and the profile's thrust option
  (ArduPilot's GUID_OPTIONS) read and right, set, or refused. Not all met
  within ``ready_timeout_s`` (wall, :class:`Tick`): refused, with what is missing.
  Checking (``check``, the preflight): no stream, setpoint, mode change, arming or
  parameter write; each condition's latest answer is kept (``results``), a refusal
  is one no-go among the others, and once every one is answered (or at the
  deadline) DONE: exit 0 when all are go, else 1 (:mod:`companion.core.preflight`).
- **stream**: keep-alive setpoints (PX4 needs a stream before OFFBOARD) for
  ``settle_s`` of autopilot time (``rejoin_after_s`` after a re-engagement);
  then the swarm's start barrier: until every mission peer is heard and says
  it is ready to fly or flying (its status in the peer payload,
  :func:`peer_status`). Not within ``peer_wait_s``: refused on the ground,
  exit 1 (``missing_peers: refuse``), or engaged without them, said once
  (``engage``). A re-engagement does not wait.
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

from companion.core.events import Changed, Command, Notice, Sample, SetThrustOption
from companion.lib.swarm_status import ENDING, FLYING, PREPARING, READY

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
    peer_wait_s: float = 20.0  # the start barrier's longest wait for the mission's peers
    missing_peers: str = "refuse"  # then: "refuse" (exit 1, on the ground) or "engage" without them
    needs: tuple = ()  # Condition names to be met before streaming
    ready_timeout_s: float = 90.0  # wall
    arm_retry_s: float = 1.0
    arm_timeout_s: float = 30.0
    takeoff: str = "direct"  # or "ramp"
    takeoff_timeout_s: float = 10.0
    ramp_s: float = 2.0
    ramp_to: float = 1.15  # of the hover thrust
    land_timeout_s: float = 60.0
    check: bool = False  # the preflight: the ready phase's verdict, then DONE (never stream or arm)

    @classmethod
    def from_mission(cls, mission, profile, may_set_thrust_option: bool = False,
                     needs: tuple = (), check_timeout_s: float | None = None) -> "PhaseConfig":
        """``check_timeout_s``: check only (the preflight), with this deadline (wall s)."""
        f = mission.flight
        c = f.companion
        return cls(f.duration_s, f.end_action, c.reengage, c.rejoin_after_s, profile.thrust_param,
                   profile.thrust_bit, may_set_thrust_option, needs=tuple(needs),
                   ready_timeout_s=c.ready_timeout_s if check_timeout_s is None else check_timeout_s,
                   check=check_timeout_s is not None, arm_retry_s=c.arm_retry_s,
                   arm_timeout_s=c.arm_timeout_s,
                   takeoff=profile.takeoff if c.takeoff == "auto" else c.takeoff,
                   takeoff_timeout_s=c.takeoff_timeout_s, land_timeout_s=c.land_timeout_s,
                   peer_wait_s=c.peer_wait_s, missing_peers=c.missing_peers)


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
    results: tuple = ()  # (name, ok, text): each Condition's latest answer (checking: the thrust option's too)
    timed_out: bool = False  # checking: the deadline passed with some still unanswered
    asked_wall_s: float = 0.0
    arm_due: bool = False
    arm_first_s: float | None = None  # the first arm command of this arming
    arm_refused_s: float | None = None  # the latest refusal, awaiting the retry
    arm_refusals: int = 0
    arm_result: int | None = None
    armed_s: float | None = None  # the arm ACK (take-off starts)
    rejoining: bool = False
    settled: bool = False  # the start's keep-alive streaming (settle_s) done: it goes once the barrier opens
    told_missing: bool = False
    barrier_s: float | None = None  # the first sample waiting at the start barrier
    status_text: str | None = None  # the autopilot's last STATUSTEXT
    ending: str | None = None  # the end action asked for
    end_reason: str | None = None  # who asked for it, where not the mission ("operator alice")
    end_acked: bool = False
    ending_s: float | None = None
    stopping: bool = False
    stop_wall_s: float | None = None

    @property
    def peer_status(self) -> int:
        """What this phase tells the peers (the payload's status byte). Ready only once settled:
        a peer at the start barrier goes when it hears the last one ready, so that one must go
        at the same time, not a settle period later (the swarm's missions would end that far
        apart, the first done leaving its peers with its ageing state)."""
        if self.phase is Phase.STREAM and not (self.settled or self.rejoining):
            return PREPARING
        return _PEER_STATUS[self.phase]

    @property
    def in_control(self) -> bool:
        """Armed in offboard: the controller's phases."""
        return self.phase in (Phase.TAKEOFF, Phase.ENGAGED)


_FIELDS = frozenset(f.name for f in dataclasses.fields(PhaseState))


def _replace(st: PhaseState, **changes) -> PhaseState:
    """``dataclasses.replace`` for the frozen :class:`PhaseState` (plain values, no
    ``__post_init__``): a new instance with its dict copied, without re-running
    ``__init__``: it runs on every sample, and this is ten times cheaper."""
    if not changes.keys() <= _FIELDS:
        raise TypeError(f"PhaseState has no field {sorted(changes.keys() - _FIELDS)}")
    new = object.__new__(PhaseState)
    d = new.__dict__
    d.update(st.__dict__)
    d.update(changes)
    return new


_PEER_STATUS = {Phase.CONNECT: PREPARING, Phase.READY: PREPARING, Phase.STREAM: READY,
                Phase.OFFBOARD: READY, Phase.ARM: READY, Phase.TAKEOFF: FLYING, Phase.ENGAGED: FLYING,
                Phase.ENDING: ENDING, Phase.DONE: ENDING}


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


def _peers_ready(cfg, st, ev: Sample, out) -> tuple[bool, PhaseState]:
    """The swarm's start barrier: go once every mission peer is heard and ready to fly (or
    flying); a re-engagement does not wait (the vehicle is in the air, its peers too)."""
    if not ev.missing_peers or st.rejoining:
        return True, st
    if st.barrier_s is None:
        st = _replace(st, barrier_s=ev.time_s)
    if ev.time_s - st.barrier_s <= cfg.peer_wait_s:
        return False, st
    names = ", ".join(sorted(ev.missing_peers))
    if cfg.missing_peers == "engage":
        if not st.told_missing:
            out.append(Notice("peers missing", f"engaging without peers {names} (not heard or not "
                                               f"ready within {cfg.peer_wait_s:g} s; "
                                               f"companion.missing_peers: engage)"))
            st = _replace(st, told_missing=True)
        return True, st
    return False, _finish(st, out, f"peers {names} not heard or not ready to fly within "
                                   f"{cfg.peer_wait_s:g} s: refusing to take off (wrong Zenoh credentials "
                                   f"or endpoint? companion.missing_peers: engage flies without them)",
                          exit_code=EXIT_ABORTED)
