"""The companion loop: telemetry in -> peers -> NSB -> controller -> setpoint out.

Runs on the autopilot's clock: every control step is triggered by a state
message and stamped with its time, so lockstep (faster than real time) and
real-time flights are the same code path. Wall time is used only to notice
that the autopilot has gone silent.
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass
from enum import Enum

import numpy as np

from companion.control.guidance import controller_model, make_guidance, yaw_gains
from companion.control.prediction import predict_state
from companion.control.saturated import (control, displaced_point, displaced_point_velocity,
                                         yaw_torque)
from companion.control.setpoints import RateLoopModel, rate_setpoint
from companion.frames import quat_to_rotation
from companion.link.mavlink import LinkError, MavlinkLink
from companion.link.mavlink_codec import mavlink
from companion.link.profiles import PROFILES, TYPE_MASK_BODY_RATES
from companion.mission.schema import PROCESS_FAULT_TYPES
from companion.peers.table import AgeHistogram, shares_state_at

EXIT_DONE, EXIT_ABORTED, EXIT_BAD_INPUT, EXIT_LINK = 0, 1, 2, 3
AUTOPILOT_LOSS_S = 3.0
MAX_RATE_RAD_S = 10.0  # body-rate setpoints are clipped here (PX4's MC_*RATE_MAX are 3.8-7.5)


class Phase(Enum):
    STREAMING = "streaming"  # keep-alive setpoints before asking for offboard
    REQUEST_OFFBOARD = "request offboard"
    REQUEST_ARM = "request arm"
    ENGAGED = "engaged"
    ENDING = "ending"
    DONE = "done"


@dataclass(frozen=True)
class VehicleState:
    """One telemetry sample, NED/FRD, autopilot time."""

    time_s: float
    position: np.ndarray  # centre of mass, m
    attitude: np.ndarray  # quaternion body -> NED
    velocity_body: np.ndarray  # m/s
    rates: np.ndarray  # rad/s


def state_from_attitude_position(att, pos) -> VehicleState | None:
    """ATTITUDE_QUATERNION + LOCAL_POSITION_NED (ArduPilot streams these, not ODOMETRY)."""
    q = np.array([att.q1, att.q2, att.q3, att.q4], float)
    vals = [pos.x, pos.y, pos.z, pos.vx, pos.vy, pos.vz, att.rollspeed, att.pitchspeed, att.yawspeed]
    if not (np.all(np.isfinite(q)) and np.linalg.norm(q) > 0.5 and all(map(math.isfinite, vals))):
        return None
    q = q / np.linalg.norm(q)
    v_body = quat_to_rotation(q).T @ np.array(vals[3:6])
    return VehicleState(att.time_boot_ms * 1e-3, np.array(vals[0:3]), q, v_body, np.array(vals[6:9]))


def state_from_odometry(msg) -> VehicleState | None:
    q = np.array(msg.q, float)
    vals = [msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz, msg.rollspeed, msg.pitchspeed, msg.yawspeed]
    if not (np.all(np.isfinite(q)) and np.linalg.norm(q) > 0.5 and all(map(math.isfinite, vals))):
        return None
    q = q / np.linalg.norm(q)
    v = np.array(vals[3:6])
    if msg.child_frame_id != mavlink.MAV_FRAME_BODY_FRD:  # velocity given in NED
        v = quat_to_rotation(q).T @ v
    return VehicleState(msg.time_usec * 1e-6, np.array(vals[0:3]), q, v, np.array(vals[6:9]))


class Companion:
    def __init__(self, mission, vehicle_id: str, link: MavlinkLink, profile: str = "px4",
                 log=None, set_thrust_option: bool = False, peers=None, lockstep: bool = False,
                 state_source: str = "auto"):
        self.mission = mission
        self.vehicle = mission.vehicle(vehicle_id)
        self.link = link
        self.profile = PROFILES[profile]
        self.log = log or (lambda m: print(f"companion {vehicle_id}: {m}", file=sys.stderr, flush=True))
        self.set_thrust_option = set_thrust_option
        self.peers = peers  # ZenohPeers (or any object with its interface), or None
        self.lockstep = lockstep
        self.expected_peers = set(mission.vehicle_ids) - {vehicle_id}
        self.peer_wait_timeouts = 0
        # Lost or late frames mean a peer may never publish this step: then the freshest
        # state is used, as in real time (a wait could only end in a timeout).
        self._link_faults = any(f.type in PROCESS_FAULT_TYPES for f in mission.spec.faults)
        # zenoh_partition windows of this vehicle (mission time): no peer states either way
        self._partitions = [(f.start_s, f.end_s) for f in mission.spec.faults
                            if f.type == "zenoh_partition" and (not f.vehicles or vehicle_id in f.vehicles)]
        self._partitioned = False
        self.peer_ages = AgeHistogram()  # real time: own time - peer's stamp of the data used
        self._said_missing = False
        sim = mission.spec.simulation
        self.control_rate = sim.control_rate_hz
        self.share_rate = mission.spec.zenoh.share_rate_hz  # None: every control step
        self.duration = sim.duration_s
        self.model = controller_model(mission)
        self.yaw = yaw_gains(mission)
        self.guidance = make_guidance(mission, [self.vehicle])
        af = mission.airframe
        self.rate_model = RateLoopModel(np.array([40.0, 40.0, 15.0]), af.max_total_thrust, af.inertia)
        self.horizon = 0.5 / self.control_rate + mission.spec.controller.latency_s
        self.phase = Phase.STREAMING
        self.first_state_t: float | None = None
        self.t0: float | None = None
        self.last_wrench = np.array([af.mass * 9.81, 0.0, 0.0, 0.0])
        self._pending: dict[int, float] = {}  # command -> autopilot time sent
        self._last_state_t = -1.0
        self._stamps: list[float] = []
        self._streams_checked = -1.0
        self._said_slow = False
        self._arm_due = False
        self._rejoining = False
        self._said_nonfinite = self._said_clipped = False
        self.exit_code = EXIT_DONE
        self.thrust_ok = profile == "px4"
        # where the state comes from: ODOMETRY (PX4, the SITL) or ATTITUDE_QUATERNION +
        # LOCAL_POSITION_NED (ArduPilot); "auto" picks by profile
        if state_source == "auto":
            state_source = "odometry" if profile == "px4" else "attitude+position"
        self.state_source = state_source
        self._last_position = None

    # -- the loop -------------------------------------------------------------
    def run(self, stop=None, heartbeat_timeout_s: float = 10.0) -> int:
        hb = self.link.wait_heartbeat(heartbeat_timeout_s)
        self.log(f"autopilot {hb.get_srcSystem()}/{hb.get_srcComponent()} found "
                 f"({'PX4' if hb.autopilot == 12 else 'ArduPilot' if hb.autopilot == 3 else hb.autopilot})")
        self._request_streams()
        if self.profile.thrust_param:
            self.link.request_param(self.profile.thrust_param)
        while self.phase is not Phase.DONE:
            if stop is not None and stop():
                self.log("stopping on request")
                return self.exit_code
            if self.link.autopilot_silent_for() > AUTOPILOT_LOSS_S:
                self.log(f"autopilot lost: no heartbeat for {AUTOPILOT_LOSS_S:g} s; stopped commanding")
                return EXIT_LINK
            msg = self.link.recv(0.2)
            if msg is None:
                continue
            mtype = msg.get_type()
            if mtype == "ODOMETRY" and self.state_source == "odometry":
                state = state_from_odometry(msg)
                if state is None:
                    self.link.stats.rx_bad += 1
                    continue
                self.on_state(state)
            elif mtype == "LOCAL_POSITION_NED":
                self._last_position = msg
            elif mtype == "ATTITUDE_QUATERNION" and self.state_source != "odometry":
                pos = self._last_position
                if pos is None or not 0 <= msg.time_boot_ms - pos.time_boot_ms <= 1500 / self.control_rate:
                    continue  # no position from this control period to go with this attitude
                state = state_from_attitude_position(msg, pos)
                if state is None:
                    self.link.stats.rx_bad += 1
                    continue
                self.on_state(state)
            elif mtype == "COMMAND_ACK":
                self.on_ack(msg)
            elif mtype == "HEARTBEAT" and msg is self.link.heartbeat:
                self.on_heartbeat(msg)
            elif mtype == "PARAM_VALUE":
                self.on_param(msg)
            elif mtype == "STATUSTEXT":
                self.log(f"autopilot says: {msg.text}")
        return self.exit_code

    def _request_streams(self) -> None:
        if self.state_source == "odometry":
            self.link.set_message_interval(mavlink.MAVLINK_MSG_ID_ODOMETRY, self.control_rate)
        else:  # control is triggered by the attitude sample, with the latest position
            self.link.set_message_interval(mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, self.control_rate)
            self.link.set_message_interval(mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, self.control_rate)
        self.link.set_message_interval(mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, 2.0)

    def _check_stream_rate(self, t: float) -> None:
        """Ask again, once per second of autopilot time, until the state stream runs
        at the control rate (a lost SET_MESSAGE_INTERVAL must not leave us at 10 Hz)."""
        stamps = self._stamps
        stamps.append(t)
        if len(stamps) > 50:
            del stamps[0]
        if t - self._streams_checked < 1.0 or len(stamps) < 5:
            return
        self._streams_checked = t
        rate = (len(stamps) - 1) / max(stamps[-1] - stamps[0], 1e-9)
        if rate < 0.7 * self.control_rate:
            if not self._said_slow:
                self.log(f"state stream at {rate:.0f} Hz, asked {self.control_rate:g} Hz: asking again")
                self._said_slow = True
            self._request_streams()

    def on_param(self, msg) -> None:
        name = msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode()
        if name.rstrip("\x00") != self.profile.thrust_param:
            return
        value = int(round(msg.param_value))
        if value & self.profile.thrust_bit:
            self.thrust_ok = True
        elif self.set_thrust_option:
            self.log(f"setting {name} bit {self.profile.thrust_bit} so thrust is thrust, not climb rate")
            self.link.set_param(name, value | self.profile.thrust_bit, mavlink.MAV_PARAM_TYPE_INT32)
        else:
            self.log(f"refusing to fly: {name} = {value} lacks bit {self.profile.thrust_bit}, so "
                     f"ArduPilot would read thrust as a climb rate (pass --set-guid-options to set it)")
            self.exit_code = EXIT_ABORTED
            self.phase = Phase.DONE

    def on_heartbeat(self, msg) -> None:
        armed = bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
        if self.phase is Phase.ENGAGED and not (armed and self.profile.in_offboard(msg.custom_mode)):
            policy = self.mission.spec.companion
            now = self.profile.mode_name(msg.custom_mode)
            if policy.reengage == "auto" and armed:
                self.log(f"autopilot left offboard (now {now}); re-engaging after "
                         f"{policy.rejoin_after_s:g} s of healthy link")
                self.phase = Phase.STREAMING
                self.first_state_t = None  # the healthy period starts with the next sample
                self.guidance._generator = None  # the reference restarts where the vehicle is
                self._rejoining = True
                return
            self.log(f"autopilot left offboard (now {now}, {'armed' if armed else 'disarmed'}); "
                     f"not re-engaging (companion.reengage: {policy.reengage})")
            self.exit_code = EXIT_ABORTED
            self.phase = Phase.DONE

    def on_ack(self, msg) -> None:
        cmd, result = msg.command, msg.result
        if cmd not in self._pending:
            return
        del self._pending[cmd]
        ok = result == mavlink.MAV_RESULT_ACCEPTED
        if cmd == mavlink.MAV_CMD_DO_SET_MODE and self.phase is Phase.REQUEST_OFFBOARD:
            if ok:  # arm at the next telemetry, before its setpoint: repeatable in lockstep
                self.log("offboard accepted")
                self.phase = Phase.REQUEST_ARM
                self._arm_due = True
            else:
                self.log(f"offboard refused (result {result}); retrying")
                self.phase = Phase.STREAMING
        elif cmd == mavlink.MAV_CMD_COMPONENT_ARM_DISARM and self.phase is Phase.REQUEST_ARM:
            if ok:
                self.log("armed; engaging")
                self.phase = Phase.ENGAGED
            else:
                self.log(f"arming refused (result {result}); aborting")
                self.exit_code = EXIT_ABORTED
                self.phase = Phase.DONE
        elif cmd == mavlink.MAV_CMD_DO_SET_MODE and self.phase is Phase.ENDING:
            self.log(f"mission complete: {self.mission.spec.end_action} "
                     f"{'accepted' if ok else f'refused ({result})'}")
            self.phase = Phase.DONE

    def _send_command(self, cmd: int, *params: float) -> None:
        self.link.command(cmd, *params)
        self._pending[cmd] = self._last_state_t

    def on_state(self, s: VehicleState) -> None:
        if s.time_s <= self._last_state_t:
            return  # duplicate or reordered sample
        self._last_state_t = s.time_s
        self._check_stream_rate(s.time_s)
        if self.first_state_t is None:
            self.first_state_t = s.time_s
        ms = int(round(s.time_s * 1000))
        for cmd, sent in list(self._pending.items()):  # retry unanswered commands
            if s.time_s - sent > 1.0:
                self._send_command(cmd, *self._command_params(cmd))
        self._exchange_with_peers(s)
        if self._arm_due:
            self._arm_due = False
            self._send_command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
        wait = self.mission.spec.companion.rejoin_after_s if self._rejoining else 1.0
        if self.phase is Phase.STREAMING and self.thrust_ok and s.time_s - self.first_state_t >= wait \
                and self._peers_ready(s.time_s):
            self.phase = Phase.REQUEST_OFFBOARD
            self._send_command(mavlink.MAV_CMD_DO_SET_MODE, *self.profile.mode_params("offboard"))
        if self.phase is Phase.ENGAGED:
            if self.t0 is None:  # the mission clock starts once; a re-engagement keeps it
                self.t0 = s.time_s
            t = s.time_s - self.t0
            if t >= self.duration:
                self.phase = Phase.ENDING
                self._send_command(mavlink.MAV_CMD_DO_SET_MODE,
                                   *self.profile.mode_params("hold" if self.mission.spec.end_action == "hold" else "land"))
            else:
                rates, thrust = self._limited(*self.control_step(t, s))
                self.link.send_rates(ms, rates, thrust, TYPE_MASK_BODY_RATES)
                return
        # keep-alive (PX4 needs the stream before OFFBOARD): level; zero thrust on the
        # ground, hover thrust in the air (so a re-engagement starts without a drop)
        airborne = s.position[2] < -0.2
        hover = self.model.mass * self.model.gravity / self.rate_model.max_thrust
        self.link.send_rates(ms, (0.0, 0.0, 0.0), hover if airborne else 0.0, TYPE_MASK_BODY_RATES)

    def _exchange_with_peers(self, s: VehicleState) -> None:
        if self.peers is None:
            return
        m = self.model
        partitioned = self._partition_at(s.time_s)
        if partitioned != self._partitioned:
            self._partitioned = partitioned
            self.log(f"fault: zenoh partition {'begins' if partitioned else 'ends'} at mission "
                     f"t={s.time_s - self.t0:.2f} s")
        table = self.peers.table
        time_us = int(round(s.time_s * 1e6))
        share = shares_state_at(s.time_s, self.control_rate, self.share_rate)
        if share and not partitioned:
            R = quat_to_rotation(s.attitude)
            self.peers.publish(time_us, displaced_point(m, s.position, R),
                               displaced_point_velocity(m, R, s.velocity_body, s.rates))
        if self.lockstep and not share:  # peers publish at the same steps: nothing to wait for
            self.peers.pump(s.time_s, partitioned)
        elif self.lockstep and not self._link_faults:  # use the peers' states of this same step
            if not self.peers.wait(lambda: len(table.missing_states(time_us, table.alive)), s.time_s,
                                   self.mission.spec.zenoh.lockstep_timeout_s):
                self.peer_wait_timeouts += 1
                if self.peer_wait_timeouts in (1, 10, 100):
                    missing = table.missing_states(time_us, table.alive)
                    self.log(f"lockstep: no state of {missing} for t={s.time_s:.3f} s within "
                             f"{self.mission.spec.zenoh.lockstep_timeout_s:g} s wall "
                             f"(count {self.peer_wait_timeouts})")
        else:  # real time: the freshest state; its age (same time base assumed) is logged
            self.peers.pump(s.time_s, partitioned)
            if self.phase is Phase.ENGAGED:  # the ages of the data the control uses
                for rec in table.peers.values():
                    self.peer_ages.add(s.time_s - rec.state.time_us * 1e-6)
        table.note_status_changes(s.time_s)
        for kind, pid in table.events:
            self.log(f"peer {pid}: {kind}")
        table.events.clear()

    def _partition_at(self, now: float) -> bool:
        if self.t0 is None or not self._partitions:
            return False
        t = now - self.t0 + 1e-9  # autopilot stamps are whole milliseconds
        return any(t >= a and (b is None or t < b) for a, b in self._partitions)

    def _peers_ready(self, now: float) -> bool:
        """Before engaging, wait (up to 20 s of autopilot time) for every mission peer."""
        if self.peers is None or self.expected_peers <= self.peers.table.alive:
            return True
        if now - self.first_state_t > 20.0:
            if not self._said_missing:
                self.log(f"engaging without peers {sorted(self.expected_peers - self.peers.table.alive)}")
                self._said_missing = True
            return True
        return False

    def _limited(self, rates, thrust):
        """Never send what an autopilot cannot take: rates within +-MAX_RATE_RAD_S, finite
        values only (a diverging loop sends level rates at hover thrust and says so)."""
        rates = np.asarray(rates, float)
        if not (np.all(np.isfinite(rates)) and np.isfinite(thrust)):
            if not self._said_nonfinite:
                self.log("controller output not finite: sending level rates at hover thrust")
                self._said_nonfinite = True
            return np.zeros(3), self.model.mass * self.model.gravity / self.rate_model.max_thrust
        clipped = np.clip(rates, -MAX_RATE_RAD_S, MAX_RATE_RAD_S)
        if not self._said_clipped and np.any(clipped != rates):
            self.log(f"rate setpoint beyond {MAX_RATE_RAD_S:g} rad/s clipped (first at |w| = "
                     f"{np.abs(rates).max():.3g} rad/s)")
            self._said_clipped = True
        return clipped, float(thrust)

    def _command_params(self, cmd: int):
        if cmd == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            return (1.0,)
        if self.phase is Phase.ENDING:
            return self.profile.mode_params("hold" if self.mission.spec.end_action == "hold" else "land")
        return self.profile.mode_params("offboard")

    def control_step(self, t: float, s: VehicleState):
        """Guidance and the saturated controller for mission time t -> (rates, thrust)."""
        m = self.model
        R = quat_to_rotation(s.attitude)
        h = self.horizon
        pc_h, R_h, vb_h, w_h = predict_state(m, s.position, R, s.velocity_body, s.rates,
                                             self.last_wrench, h)
        p_o = displaced_point(m, s.position, R)
        others = self.mission.obstacles
        radius = None
        others_v = np.zeros_like(others)
        if self.peers is not None and self.guidance.nsb is not None:
            # stale peers keep a growing radius; the velocity-aware sphere adds to it, never less
            pos, rad, _, vel = self.peers.table.avoidance_set(s.time_s, self.guidance.nsb.d)
            others = np.vstack([others, pos])
            others_v = np.vstack([others_v, vel])
            radius = np.concatenate([np.full(len(self.mission.obstacles), self.guidance.nsb.d), rad])[None]
        ref = self.guidance.reference(t, p_o[None], others[None], 1.0 / self.control_rate,
                                      radius=radius, others_velocity=others_v[None])
        p_r, v_r, a_r = ref.position[0], ref.velocity[0], ref.acceleration[0]
        e1 = displaced_point(m, pc_h, R_h) - (p_r + h * v_r + 0.5 * h * h * a_r)
        e2 = displaced_point_velocity(m, R_h, vb_h, w_h) - (v_r + h * a_r)
        u = control(m, R_h, vb_h, w_h, e1, e2, a_r)
        tz = yaw_torque(m, self.yaw, R_h, w_h)
        wrench = np.array([u[2], u[0], u[1], tz])
        self.last_wrench = wrench
        return rate_setpoint(self.rate_model, wrench, w_h)


def run_companion(mission, vehicle_id: str, connection: str, baud: int = 57600,
                  profile: str = "px4", set_thrust_option: bool = False, stop=None,
                  heartbeat_timeout_s: float = 10.0, zenoh_settings=None, lockstep: bool = False,
                  report_path=None, state_source: str = "auto", busy_wait_s: float = 0.0) -> int:
    try:
        link = MavlinkLink(connection, baud=baud, system_id=mission.vehicle(vehicle_id).index + 1,
                           busy_wait_s=busy_wait_s)
    except LinkError as exc:
        print(f"companion {vehicle_id}: {exc}", file=sys.stderr)
        return EXIT_LINK
    key_file = mission.spec.sitl.signing_key_file
    if key_file is not None:
        from companion.link.signing import SigningKeyError, enable_signing, load_key
        try:
            enable_signing(link.conn.mav, load_key(key_file), link_id=mission.vehicle(vehicle_id).index)
        except SigningKeyError as exc:
            print(f"companion {vehicle_id}: {exc}", file=sys.stderr)
            link.close()
            return EXIT_BAD_INPUT
    peers = None
    if zenoh_settings is not None and len(mission.vehicles) > 1:
        from companion.peers.table import PeerTable
        from companion.peers.zenoh_link import ZenohPeers
        z = mission.spec.zenoh
        try:
            peers = ZenohPeers(mission.spec.swarm, vehicle_id, zenoh_settings,
                               PeerTable(vehicle_id, z.stale_after_s, z.peer_timeout_s))
        except Exception as exc:  # noqa: BLE001 - zenoh reports config/bind errors as exceptions
            print(f"companion {vehicle_id}: cannot open the Zenoh session: {exc}", file=sys.stderr)
            link.close()
            return EXIT_LINK
    comp = Companion(mission, vehicle_id, link, profile, set_thrust_option=set_thrust_option,
                     peers=peers, lockstep=lockstep, state_source=state_source)
    import gc
    gc.freeze()  # start-up objects (schema, dialects) leave the collector: shorter pauses in the loop
    try:
        return comp.run(stop=stop, heartbeat_timeout_s=heartbeat_timeout_s)
    except LinkError as exc:
        comp.log(f"{exc} on {connection}; is the autopilot running and sending to this endpoint?")
        return EXIT_LINK
    finally:
        if peers is not None:
            comp.log(f"peer payloads dropped: {peers.table.dropped or 'none'}; "
                     f"lockstep waits timed out: {comp.peer_wait_timeouts}")
            ages = comp.peer_ages
            if ages.count:
                comp.log(f"peer data age: p50 {ages.percentile(50) * 1e3:.1f} ms, "
                         f"p99 {ages.percentile(99) * 1e3:.1f} ms, max {ages.max_s * 1e3:.1f} ms")
            peers.close()
        link.close()
        if report_path is not None:
            _write_report(report_path, comp, peers)


def _memory_mb() -> dict:
    """Peak resident set (VmHWM; getrusage's ru_maxrss would include the parent's size
    at fork), and at exit the proportional (PSS: shared pages split among the processes
    using them) and unique (USS) sets, in MB; empty where /proc is missing (not Linux)."""
    out = {}
    try:
        with open("/proc/self/status", encoding="ascii") as f:
            for line in f:
                if line.startswith("VmHWM:"):
                    out["peak_rss_mb"] = int(line.split()[1]) / 1024.0
        with open("/proc/self/smaps_rollup", encoding="ascii") as f:
            kb = {line.split(":")[0]: int(line.split()[1]) for line in f if line.endswith("kB\n")}
        out["pss_mb"] = kb.get("Pss", 0) / 1024.0
        out["uss_mb"] = (kb.get("Private_Clean", 0) + kb.get("Private_Dirty", 0)) / 1024.0
    except (OSError, ValueError, IndexError):
        pass
    return out


def _write_report(path, comp: Companion, peers) -> None:
    """The companion's counters as JSON (the runner folds them into summary.json)."""
    import json
    import os
    report = {
        "phase": comp.phase.value,
        **_memory_mb(),
        "mavlink": {"rx_messages": comp.link.stats.rx_messages, "rx_bad": comp.link.stats.rx_bad,
                    "tx_setpoints": comp.link.stats.tx_setpoints, "tx_commands": comp.link.stats.tx_commands},
        "peers": None if peers is None else {
            "dropped": dict(peers.table.dropped), "lockstep_timeouts": comp.peer_wait_timeouts,
            "published": peers.published,
            "seen": sorted(peers.table.peers),
            "age_p50_s": comp.peer_ages.percentile(50),
            "age_max_s": float(comp.peer_ages.max_s) if comp.peer_ages.count else None},
    }
    tmp = f"{path}.tmp"
    with open(tmp, "w", encoding="utf-8") as f:
        json.dump(report, f, indent=2)
    os.replace(tmp, path)

