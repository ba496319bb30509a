"""The companion process: wires the MAVLink shell, the peers shell and the pure
core (the phase machine and the control step); signals and exit codes.

Runs on the autopilot's clock: every control step is triggered by a state
message and stamped with its time, so lockstep (faster than real time) and
real-time flights are the same code path. Wall time is used only to notice
that the autopilot has gone silent.
"""

from __future__ import annotations

import dataclasses
import gc
import json
import logging
import os
import time

import numpy as np

from companion.core import events as ev
from companion.core.checks import ClimbCheck, VehicleVerdict, hover_check, start_check
from companion.core.events import OutputNotFinite, RateClipped
from companion.core.limits import MAX_RATE_RAD_S
from companion.core.phases import EXIT_BAD_INPUT, EXIT_LINK, Phase, PhaseConfig, PhaseMachine
from companion.mission.simulation import simulation_requests
from companion.core.step import ControlCore, Surroundings
from companion.link.commands import CommandProtocol
from companion.link.decode import INVALID, StateDecoder
from companion.link.mavlink import LinkError, MavlinkLink
from companion.link.mavlink_codec import mavlink
from companion.link.profiles import PROFILES, TYPE_MASK_BODY_RATES
from companion.link.watchdog import StreamWatchdog
from companion.logs import LimitFilter
from companion.frames import GRAVITY
from companion.model import airborne
from companion.state import VehicleState
from companion.swarm_frame import Geodetic, OriginFinder, SwarmFrame
from companion.procmem import memory_mb

log = logging.getLogger(__name__)
log.addFilter(LimitFilter())

AUTOPILOT_LOSS_S = 3.0
TICK_S = 0.25  # wall: how often deadlines are looked at


class Companion:
    """One vehicle: MAVLink in -> swarm frame -> peers -> core -> setpoint out."""

    def __init__(self, mission, vehicle_id: str, link: MavlinkLink, profile: str = "px4",
                 set_thrust_option: bool = False, peers=None, state_source: str = "auto"):
        self.mission = mission
        self.vehicle = mission.vehicle(vehicle_id)
        self.link = link
        self.profile = PROFILES[profile]
        self.peers = peers  # a PeerExchange, or None
        flight = mission.flight
        self.policy = flight.companion
        rate = flight.control_rate_hz
        self.core = ControlCore(mission, [self.vehicle],
                                self.profile.rate_loop_model(mission.airframe, self.policy.rate_loop))
        o = flight.origin
        self.swarm_origin = None if o is None else Geodetic(o.lat_deg, o.lon_deg, o.alt_m)
        self.origins = None if o is None else OriginFinder(self.swarm_origin)
        self.frame = SwarmFrame(None, None)  # until the origin is known (origin: local: for good)
        needs = (("origin",) if o is not None else ()) + (("hover",) if self.profile.hover_param else ()) \
            + ("autopilot", "start")
        self.phases = PhaseMachine(PhaseConfig.from_mission(mission, self.profile, set_thrust_option, needs))
        self.commands = CommandProtocol(link)
        self.watchdog = StreamWatchdog(rate)
        if state_source == "auto":  # ODOMETRY (PX4, the SITL); ATTITUDE_QUATERNION + LOCAL_POSITION_NED
            state_source = "odometry" if profile == "px4" else "attitude+position"
        self.decoder = StateDecoder(state_source, rate)
        obstacles = mission.obstacles
        self._alone = Surroundings(obstacles, np.zeros_like(obstacles))
        self._last_state_t = -1.0
        self._ground_z = None  # local z of the first sample: the vehicle at rest on the ground
        self._starts_airborne = bool(airborne(self.vehicle.start))  # the bundled SITL may start it aloft
        self._hover_done = False
        self._sys_status_seen = False
        self._prearm = None
        self._origin_dz = 0.0
        self._height_aligned = None
        self._stop_sent = False
        self._restore_sent = False
        self.climb = None  # ClimbCheck, from engagement
        self.verdict = VehicleVerdict(mission.spec.success, mission.spec.controller.yaw.heading_deg)
        self._verdict_line = None

    @property
    def phase(self) -> Phase:
        return self.phases.phase

    @property
    def exit_code(self) -> int:
        return self.phases.state.exit_code

    # -- the loop -------------------------------------------------------------
    def run(self, stop=None, heartbeat_timeout_s: float = 10.0) -> int:
        hb = self.link.wait_heartbeat(heartbeat_timeout_s)
        found = time.monotonic()
        self._do(ev.Connected(hb.autopilot, hb.get_srcSystem(), hb.get_srcComponent()))
        self._readiness(hb)
        next_tick = found + TICK_S
        while self.phase is not Phase.DONE:
            now = time.monotonic()
            if stop is not None and not self._stop_sent and stop():
                self._stop_sent = True
                self._do(ev.Stop())
            elif self.link.autopilot_silent_for() > AUTOPILOT_LOSS_S:
                self._do(ev.AutopilotLost(AUTOPILOT_LOSS_S))
            elif now >= next_tick:
                next_tick = now + TICK_S
                self._do(ev.Tick(now - found))
            else:
                msg = self.link.recv(0.2)
                if msg is not None:
                    self.on_message(msg)
        if self._restore_sent:  # wait a moment for the parameter's echo
            end = time.monotonic() + 1.0
            while time.monotonic() < end:
                msg = self.link.recv(0.1)
                if msg is not None and msg.get_type() == "PARAM_VALUE" \
                        and _param_name(msg) == self.profile.thrust_param:
                    break
        return self.exit_code

    def on_message(self, msg) -> None:
        mtype = msg.get_type()
        if self.origins is not None and mtype in _ORIGIN_MESSAGES:
            self._origin_message(msg, mtype)
        state = self.decoder.feed(msg, mtype)
        if state is INVALID:
            self.link.stats.rx_bad += 1
        elif state is not None:
            self.on_state(state)
        elif mtype == "COMMAND_ACK":
            if self.commands.acknowledged(msg.command):
                self._do(ev.Ack(msg.command, msg.result))
        elif mtype == "HEARTBEAT" and msg is self.link.heartbeat:
            armed = bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
            self._do(ev.Heartbeat(armed, self.profile.in_offboard(msg.custom_mode),
                                  self.profile.mode_name(msg.custom_mode)))
            self._readiness(msg)
        elif mtype == "SYS_STATUS":
            self._sys_status_seen = True
            if msg.onboard_control_sensors_present & mavlink.MAV_SYS_STATUS_PREARM_CHECK:
                self._prearm = bool(msg.onboard_control_sensors_health & mavlink.MAV_SYS_STATUS_PREARM_CHECK)
        elif mtype == "PARAM_VALUE":
            name = _param_name(msg)
            if name == self.profile.thrust_param:
                self._do(ev.ThrustOption(int(round(msg.param_value))))
            elif name == self.profile.hover_param and not self._hover_done:
                self._hover(float(msg.param_value))
        elif mtype == "STATUSTEXT":
            self._do(ev.StatusText(msg.severity, msg.text))
        elif mtype == "SYSTEM_TIME" and self.peers is not None:
            self.peers.on_system_time(msg.time_unix_usec, msg.time_boot_ms)

    def _readiness(self, hb) -> None:
        if self.phase is not Phase.READY:
            return
        if self.profile.prearm_bit and not self._sys_status_seen:
            ok, text = False, "no SYS_STATUS yet"
        else:
            ok, text = self.profile.ready(hb.system_status, self._prearm)
        self._do(ev.Condition("autopilot", True if ok else None,
                              f"autopilot ready to arm ({text})" if ok else f"autopilot not ready to arm: {text}"))

    def _hover(self, value: float) -> None:
        af = self.mission.airframe
        v = hover_check(self.profile.hover_param, value, af.name, af.hover_thrust_fraction,
                        self.policy.hover_thrust_tolerance, self.policy.thrust_calibration)
        self._hover_done = True
        if v.ok and v.calibrate_to is not None:
            self.core.rate_model = dataclasses.replace(self.core.rate_model,
                                                       max_thrust=af.mass * GRAVITY / v.calibrate_to)
        self._do(ev.Condition("hover", v.ok, v.text))

    def _origin_message(self, msg, mtype: str) -> None:
        f = self.origins
        if mtype == "GPS_GLOBAL_ORIGIN":
            new = f.gps_global_origin(msg.latitude, msg.longitude, msg.altitude)
        elif mtype == "HOME_POSITION":
            new = f.home_position(msg.latitude, msg.longitude, msg.altitude, msg.x, msg.y, msg.z)
        elif mtype == "LOCAL_POSITION_NED":
            f.local_position(msg.time_boot_ms, msg.x, msg.y, msg.z)
            return
        else:
            new = f.global_position(msg.time_boot_ms, msg.lat, msg.lon, msg.alt)
        if new is None:
            return
        frame = SwarmFrame(self.swarm_origin, new.point)
        where = f"local origin {new.point} ({new.source}): at {np.round(frame.offset, 3).tolist()} m in the swarm frame"
        if self.phase not in (Phase.CONNECT, Phase.READY):  # aligned and checked: keep it
            log.warning("%s; keeping the origin in use since the ready phase", where,
                        extra={"once": "origin moved"})
            return
        self.frame = frame
        self._origin_dz = float(frame.offset[2])
        if "origin" in self.phases.state.met:
            log.info("%s", where)
        self._do(ev.Condition("origin", True, where))

    def on_state(self, s) -> None:
        if s.time_s <= self._last_state_t:
            return  # duplicate or reordered sample
        self._last_state_t = s.time_s
        slow = self.watchdog.slow_rate(s.time_s)
        if slow is not None:
            log.info("state stream at %.0f Hz, asked %g Hz: asking again", slow,
                     self.watchdog.control_rate, extra={"once": "slow stream"})
            self._request_streams()
        self.commands.retry_due(s.time_s)
        if self._ground_z is None and not self._starts_airborne:
            self._ground_z = float(s.position[2])
        s = VehicleState(s.time_s, self.frame.to_swarm(s.position), s.attitude, s.velocity_body, s.rates)
        up = self._airborne(s.position)
        if self.phase is Phase.READY and (self.origins is None or "origin" in self.phases.state.met):
            s = self._at_start(s)
        missing = ()
        if self.peers is not None:
            self.peers.exchange(s, self.phases.state.in_control)
            missing = self.peers.missing()
        self._do(ev.Sample(s.time_s, missing, bool(up)), s)

    def _airborne(self, p_swarm) -> bool:
        """The one airborne rule (companion.model.airborne), above the ground where the vehicle
        stood at rest when the companion started (its local z then: an estimate off by metres
        at rest is no take-off); a mission that starts in the air: above the swarm frame's z = 0."""
        if self._ground_z is None:
            return bool(airborne(p_swarm))
        return bool(airborne(self.frame.to_local(p_swarm) - np.array([0.0, 0.0, self._ground_z])))

    def _at_start(self, s):
        """In the ready phase, every sample: the vehicle at rest against its mission start
        (aligning its height first, when the mission asks); the sample as aligned."""
        if self.policy.align_height_at_start:
            dz = float(self.vehicle.start[2] - s.position[2])
            if dz != 0.0:
                self.frame.offset = self.frame.offset + np.array([0.0, 0.0, dz])
                s = VehicleState(s.time_s, s.position + np.array([0.0, 0.0, dz]), s.attitude,
                                 s.velocity_body, s.rates)
            self._height_aligned = dz
        ok, text = start_check(self.vehicle.id, s.position, self.vehicle.start, self.policy.start_tolerance_m)
        if not ok:  # the estimate may still be settling: wait (refused at the ready deadline)
            ok = None
        elif self.policy.align_height_at_start:
            text += f"; height aligned to the start by {self.frame.offset[2] - self._origin_dz:+.3f} m"
        self._do(ev.Condition("start", ok, text))
        return s

    # -- what the phase machine asks for ----------------------------------------
    def _do(self, event, s=None) -> None:
        for action in self.phases.handle(event):
            kind = type(action)
            if kind is ev.Control:
                self._control(action.t, s)
            elif kind is ev.KeepAlive:
                # level; zero thrust on the ground, hover thrust in the air (a re-engagement
                # then starts without a drop)
                up = self._airborne(s.position)
                self.link.send_rates(int(round(s.time_s * 1000)), (0.0, 0.0, 0.0),
                                     self.core.hover_thrust if up else 0.0, TYPE_MASK_BODY_RATES)
            elif kind is ev.Ramp:
                self.link.send_rates(int(round(s.time_s * 1000)), (0.0, 0.0, 0.0),
                                     action.fraction * self.core.hover_thrust, TYPE_MASK_BODY_RATES)
            elif kind is ev.Command:
                if action.kind == "arm":
                    self.commands.send(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, (1.0,), self._last_state_t)
                else:
                    self.commands.send(mavlink.MAV_CMD_DO_SET_MODE, self.profile.mode_params(action.kind),
                                       self._last_state_t)
            elif kind is ev.Changed:
                log.info("%s", action.reason)
            elif kind is ev.Notice:
                log.info("%s", action.text)
            elif kind is ev.RequestStreams:
                self._request_streams()
                self._ask_again()
                if self.origins is not None:
                    self._do(ev.Condition("origin", None, "no local origin from the autopilot yet (asked for "
                                                          "GPS_GLOBAL_ORIGIN and HOME_POSITION)"))
                if self.profile.hover_param:
                    self._do(ev.Condition("hover", None, f"{self.profile.hover_param} not read yet"))
                self._do(ev.Condition("start", None, "no state sample yet"))
            elif kind is ev.AskAgain:
                self._ask_again()
            elif kind is ev.SetThrustOption:
                self.link.set_param(self.profile.thrust_param, action.value, mavlink.MAV_PARAM_TYPE_INT32)
                if self.phase is Phase.DONE:
                    self._restore_sent = True
            elif kind is ev.RestartReference:
                self.core.restart_reference()
            elif kind is ev.Judge:
                ok, text = self.verdict.result()
                self._verdict_line = text
                self._do(ev.Verdict(ok, text))

    def _ask_again(self) -> None:
        """Read what the ready phase needs and has not had yet."""
        p = self.profile
        if p.thrust_param and not self.phases.state.thrust_ok:
            self.link.request_param(p.thrust_param)
        if p.hover_param and not self._hover_done:
            self.link.request_param(p.hover_param)
        if self.origins is not None and self.origins.origin is None:
            for msg_id in (mavlink.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN, mavlink.MAVLINK_MSG_ID_HOME_POSITION):
                self.link.command(mavlink.MAV_CMD_REQUEST_MESSAGE, msg_id)

    def _request_streams(self) -> None:
        for msg_id in self.decoder.streams:
            self.link.set_message_interval(msg_id, self.watchdog.control_rate)
        self.link.set_message_interval(mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, 2.0)
        if self.peers is not None:  # the peers' shared time base (companion.peers.clock)
            self.link.set_message_interval(mavlink.MAVLINK_MSG_ID_SYSTEM_TIME, 1.0)
        if self.profile.prearm_bit:  # ArduPilot streams only what is asked for
            self.link.set_message_interval(mavlink.MAVLINK_MSG_ID_SYS_STATUS, 2.0)

    def _control(self, t: float, s) -> None:
        core = self.core
        if self.peers is not None and core.nsb is not None:
            peers = self.peers.surroundings(s.time_s, self.mission.obstacles, core.nsb.d)
        else:
            peers = self._alone
        step = core.step(s, peers, t)
        for e in step.events:
            if isinstance(e, OutputNotFinite):
                log.warning("controller output not finite: sending level rates at hover thrust",
                            extra={"once": "not finite"})
            elif isinstance(e, RateClipped):
                log.warning("rate setpoint beyond %g rad/s clipped (first at |w| = %.3g rad/s)",
                            MAX_RATE_RAD_S, e.max_abs_rad_s, extra={"once": "clipped"})
        self.link.send_rates(int(round(s.time_s * 1000)), step.rates, step.thrust, TYPE_MASK_BODY_RATES)
        self.verdict.update(t, step.p_o, self.vehicle.reference(t)[0], s.attitude)
        cc = self.policy.climb_check
        if cc is not None:
            if self.climb is None:
                z0 = float(s.position[2]) if self._ground_z is None else \
                    float(self.frame.to_swarm(np.array([0.0, 0.0, self._ground_z]))[2])
                self.climb = ClimbCheck(cc.within_s, cc.rise_m, z0)
            failed = self.climb.update(t, float(s.position[2]), float(step.reference.position[0][2]))
            if failed is not None:
                self._do(ev.CheckFailed(failed))

    def report(self) -> dict:
        """The companion's counters and transitions (the runner folds them into summary.json)."""
        st = self.link.stats
        return {"phase": self.phase.value, "exit_code": self.exit_code, "verdict": self._verdict_line,
                "figures": self.verdict.figures(),
                "origin": None if self.origins is None or self.origins.origin is None else {
                    "source": self.origins.origin.source, "swarm_offset_m": self.frame.offset.tolist()},
                **memory_mb(),
                "mavlink": {"rx_messages": st.rx_messages, "rx_bad": st.rx_bad,
                            "tx_setpoints": st.tx_setpoints, "tx_commands": st.tx_commands},
                "peers": None if self.peers is None else self.peers.report(),
                "events": [{"t": c.time_s, "from": c.old.value, "to": c.new.value, "reason": c.reason}
                           for c in self.phases.history]}


def _param_name(msg) -> str:
    name = msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode()
    return name.rstrip("\x00")


_ORIGIN_MESSAGES = ("GPS_GLOBAL_ORIGIN", "HOME_POSITION", "GLOBAL_POSITION_INT", "LOCAL_POSITION_NED")


def run_companion(mission, vehicle_id: str, connection: str, baud: int = 57600,
                  profile: str = "px4", set_thrust_option: bool = False, stop=None,
                  heartbeat_timeout_s: float = 10.0, zenoh_settings=None, lockstep: bool = False,
                  report_path=None, state_source: str = "auto", busy_wait_s: float = 0.0,
                  signing_key_file=None, lockstep_wait: bool | None = None) -> int:
    """Fly ``vehicle_id`` of the mission through ``connection``; the exit code.

    ``signing_key_file`` and ``lockstep_wait`` default to what the mission's
    simulation part asks of a companion of the bundled SITL (its signing key;
    no wait for peers' states of a step where a fault may keep them away)."""
    sim = simulation_requests(mission, vehicle_id)
    key_file = sim.signing_key_file if signing_key_file is None else signing_key_file
    try:
        link = MavlinkLink(connection, baud=baud, system_id=mission.vehicle(vehicle_id).index + 1,
                           busy_wait_s=busy_wait_s)
    except LinkError as exc:
        log.error("%s", exc)
        return EXIT_LINK
    if key_file is not None:
        from companion.link.signing import SigningKeyError, enable_signing, load_key
        try:
            enable_signing(link.conn.mav, load_key(key_file), link_id=mission.vehicle(vehicle_id).index)
        except SigningKeyError as exc:
            log.error("%s", exc)
            link.close()
            return EXIT_BAD_INPUT
    peers = None
    if zenoh_settings is not None and len(mission.vehicles) > 1:
        try:
            peers = _peer_exchange(mission, vehicle_id, zenoh_settings, lockstep,
                                   sim.lockstep_wait if lockstep_wait is None else lockstep_wait,
                                   sim.partitions)
        except Exception as exc:  # noqa: BLE001 - zenoh reports config/bind errors as exceptions
            log.error("cannot open the Zenoh session: %s", exc)
            link.close()
            return EXIT_LINK
    comp = Companion(mission, vehicle_id, link, profile, set_thrust_option=set_thrust_option,
                     peers=peers, state_source=state_source)
    if peers is not None and sim.partitions:
        peers.source.mission_start = lambda: comp.phases.state.t0
    gc.freeze()  # start-up objects (schema, dialects) leave the collector: shorter pauses in the loop
    try:
        return comp.run(stop=stop, heartbeat_timeout_s=heartbeat_timeout_s)
    except LinkError as exc:
        log.error("%s on %s; is the autopilot running and sending to this endpoint?", exc, connection)
        return EXIT_LINK
    finally:
        if peers is not None:
            peers.log_summary()
            peers.close()
        link.close()
        if report_path is not None:
            tmp = f"{report_path}.tmp"
            with open(tmp, "w", encoding="utf-8") as f:
                json.dump(comp.report(), f, indent=2)
            os.replace(tmp, report_path)


def _peer_exchange(mission, vehicle_id, settings, lockstep, wait, partitions):
    from companion.peers.lockstep import PeerExchange
    from companion.peers.table import PeerTable
    from companion.peers.zenoh_link import ZenohPeers
    f = mission.flight
    z = f.zenoh
    source = ZenohPeers(f.swarm, vehicle_id, settings,
                        PeerTable(vehicle_id, z.stale_after_s, z.peer_timeout_s))
    if partitions:  # a test fault (the mission's simulation part): wrap the source
        from companion.peers.faults import PartitionedPeers
        source = PartitionedPeers(source, partitions, lambda: None)
    return PeerExchange(source, set(mission.vehicle_ids) - {vehicle_id}, f.controller.delta_m,
                        f.control_rate_hz, z.share_rate_hz, lockstep, wait, z.lockstep_timeout_s)
