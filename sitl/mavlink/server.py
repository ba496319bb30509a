"""The SITL autopilot: one MAVLink 2 UDP endpoint per vehicle, behaving like
PX4 to standard clients, over the paper's dynamics.

Vehicle i is system i+1, component MAV_COMP_ID_AUTOPILOT1; it sends from
``local_port_base + i`` to ``offboard_port_base + i`` (PX4: 14580 -> 14540)
and answers whoever talks to it. Per control tick: telemetry out, commands
and setpoints in, flight logic, then the body-rate loop, mixer and dynamics
at the physics rate. Clock: real time times ``speed``, or lockstep (physics
waits until every connected companion has answered the latest telemetry,
with a wall-clock timeout that is counted and reported).
"""

from __future__ import annotations

import heapq
import math
import select
import socket
import struct
import sys
import time
from dataclasses import dataclass, field

import numpy as np

from companion.control.guidance import controller_model, yaw_gains
from companion.control.prediction import predict_state
from companion.control.saturated import (control, displaced_point, displaced_point_velocity,
                                         yaw_torque)
from companion.frames import GRAVITY, euler_from_rotation, quat_to_rotation
from companion.link.mavlink_codec import mavlink, new_codec, reset_parser
from companion.link.signing import enable_signing
from sitl.autopilot.machine import (MAV_RESULT_ACCEPTED, MAV_RESULT_UNSUPPORTED, Autopilot, Output,
                            Params, Setpoint)
from sitl.vehicle.dynamics import initial_state, rotation_matrices
from sitl.testing.faults import FaultSchedule
from sitl.vehicle.inner_loop import InnerLoop

MAV_COMP_ID_AUTOPILOT1 = 1
EARTH_RADIUS_M = 6378137.0

# Default stream intervals (Hz); clients change them with MAV_CMD_SET_MESSAGE_INTERVAL.
DEFAULT_STREAMS_HZ = {
    mavlink.MAVLINK_MSG_ID_SYS_STATUS: 2.0,
    mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 2.0,
    mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 10.0,  # before the attitude: a client pairing
    mavlink.MAVLINK_MSG_ID_ATTITUDE: 10.0,            # the two gets the same step's position
    mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 10.0,
    mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 5.0,
    mavlink.MAVLINK_MSG_ID_HIGHRES_IMU: 5.0,
    mavlink.MAVLINK_MSG_ID_ALTITUDE: 2.0,
    mavlink.MAVLINK_MSG_ID_ODOMETRY: 10.0,
    mavlink.MAVLINK_MSG_ID_HOME_POSITION: 0.2,
    mavlink.MAVLINK_MSG_ID_SYSTEM_TIME: 1.0,
    mavlink.MAVLINK_MSG_ID_TIMESYNC: 1.0,
}
STREAMABLE = set(DEFAULT_STREAMS_HZ) | {mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
                                        mavlink.MAVLINK_MSG_ID_HEARTBEAT}

ATT_IGNORE, THROTTLE_IGNORE, RATE_IGNORE_ALL = 128, 64, 7
BUNDLE_MAX_BYTES = 1200  # telemetry datagrams stay under a 1280-byte (IPv6 minimum) MTU


@dataclass
class LinkCounters:
    rx_messages: int = 0
    rx_bad: int = 0
    rx_setpoints: int = 0
    rx_setpoints_rejected: int = 0
    rx_commands: int = 0
    rx_ignored: int = 0
    tx_messages: int = 0
    lockstep_timeouts: int = 0
    rx_lost_fault: int = 0  # frames dropped by a link_blackout / packet_loss fault
    tx_lost_fault: int = 0


@dataclass
class Endpoint:
    index: int
    sysid: int
    sock: socket.socket
    peer: tuple
    mav: object
    streams_hz: dict = field(default_factory=lambda: dict(DEFAULT_STREAMS_HZ))
    next_due: dict = field(default_factory=dict)
    counters: LinkCounters = field(default_factory=LinkCounters)
    companion_seen_wall: float | None = None
    answered_ms: int = -1  # time_boot_ms of the latest setpoint
    tlog: object = None  # open binary file, or None
    lost_this_tick: bool = False  # a fault dropped a frame: lockstep does not wait for it
    await_ms: int | None = None  # stamp of the state sample delivered this tick (lockstep waits for its answer)
    out_queue: list = field(default_factory=list)  # (release time, seq, frame, stamp): latency faults
    in_queue: list = field(default_factory=list)  # (release time, seq, message)
    bundle: list | None = None  # frames of this tick's telemetry, sent as one datagram


class TickTiming:
    """Wall-clock instants of each tick's telemetry and of each vehicle's answer to it."""

    def __init__(self, n: int):
        self.tick_wall: dict[int, float] = {}  # time_boot_ms -> wall time the state went out
        self.latency: list[list[float]] = [[] for _ in range(n)]  # state out -> setpoint in, s
        self.arrivals: list[list[float]] = [[] for _ in range(n)]  # setpoint arrival wall times
        self.stamps: list[list[int]] = [[] for _ in range(n)]  # the time_boot_ms each answers
        self.recording = True

    def on_tick(self, stamp_ms: int, wall: float) -> None:
        if self.recording:
            self.tick_wall[stamp_ms] = wall

    def on_answer(self, i: int, stamp_ms: int, wall: float) -> None:
        sent = self.tick_wall.get(stamp_ms)
        if self.recording and sent is not None:
            self.latency[i].append(wall - sent)
            self.arrivals[i].append(wall)
            self.stamps[i].append(stamp_ms)


class SitlServer:
    """All vehicles of a mission behind their MAVLink endpoints."""

    def __init__(self, mission, speed: float = 1.0, lockstep: bool = False,
                 offboard_port_base: int | None = None, local_port_base: int | None = None,
                 log=None, tlog_dir=None, signing_key: bytes | None = None, backend: str = "auto",
                 busy_wait_s: float = 0.0):
        self.mission = mission
        sim, spec = mission.spec.simulation, mission.spec.sitl
        self.speed = float(speed)
        self.lockstep = bool(lockstep)
        self.log = log or (lambda msg: print(msg, file=sys.stderr))
        self.n = len(mission.vehicles)
        self.dt_tick = 1.0 / sim.control_rate_hz
        self.substeps = int(round(sim.physics_rate_hz / sim.control_rate_hz))
        self.dt_phys = 1.0 / sim.physics_rate_hz
        af = mission.airframe
        self.airframe = af
        self.inner = InnerLoop(af, self.dt_phys, self.substeps, self.n, motor_lag=sim.motor_lag,
                               backend=backend)
        self.mixer, self.rate_loop = self.inner.mixer, self.inner.rate_loop
        self.hold_model = controller_model(mission)
        self.hold_yaw = yaw_gains(mission)
        self.x = initial_state([v.start for v in mission.vehicles],
                               [v.start_heading for v in mission.vehicles])
        self.hold_ref = self.x[:, 0:3].copy()
        self.last_wrench = np.zeros((self.n, 4))
        self.autopilots = [Autopilot(Params(offboard_loss_timeout_s=spec.offboard_loss_timeout_s))
                           for _ in mission.vehicles]
        self.max_thrust = af.max_total_thrust
        self.lockstep_timeout = spec.lockstep_timeout_s
        self.busy_wait_s = max(0.0, float(busy_wait_s))  # lockstep: poll this long before select()
        self.home = (spec.home_lat_deg, spec.home_lon_deg, spec.home_alt_m)
        self.tick = 0
        self.boot_wall = time.time()
        self._last_hb_wall = [0.0] * self.n
        base_off = spec.offboard_port_base if offboard_port_base is None else offboard_port_base
        base_loc = spec.local_port_base if local_port_base is None else local_port_base
        self.endpoints: list[Endpoint] = []
        for i, v in enumerate(mission.vehicles):
            sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
            sock.bind((spec.bind_address, base_loc + i))
            sock.setblocking(False)
            self.endpoints.append(Endpoint(i, i + 1, sock, (spec.bind_address, base_off + i),
                                           new_codec(i + 1, MAV_COMP_ID_AUTOPILOT1)))
        self.params = _param_table(self)
        self.faults = FaultSchedule(mission)
        self.mission_t0 = None  # autopilot time at which mission time starts; faults wait for it
        self.x_meas = self.x  # the state as the telemetry reports it (noise faults)
        self.signing = signing_key is not None
        if signing_key is not None:
            for ep in self.endpoints:
                enable_signing(ep.mav, signing_key, link_id=ep.index)
        if tlog_dir is not None:  # telemetry logs as pymavlink writes them: >Q usec + raw frame
            for ep, v in zip(self.endpoints, mission.vehicles):
                ep.tlog = open(f"{tlog_dir}/{v.id}.tlog", "wb")
        self.on_tick = None  # optional callback(server) after each tick (recording)
        self.timing: TickTiming | None = None  # wall-clock timing of ticks and answers (bench)
        self.on_event = None  # optional callback(vehicle index, text) for each STATUSTEXT
        self._seq = 0  # tie-breaker for the latency queues

    # -- time ---------------------------------------------------------------
    @property
    def t(self) -> float:
        return self.tick * self.dt_tick

    @property
    def mission_t(self) -> float:
        """Mission time (the faults' clock); negative until the mission starts."""
        return -1.0 if self.mission_t0 is None else self.t - self.mission_t0

    @property
    def time_boot_ms(self) -> int:
        return int(round(self.t * 1000))

    def close(self) -> None:
        for ep in self.endpoints:
            ep.sock.close()
            if ep.tlog is not None:
                ep.tlog.close()
                ep.tlog = None

    def _tlog(self, ep, frame: bytes) -> None:
        ep.tlog.write(struct.pack(">Q", int((self.boot_wall + self.t) * 1e6)) + frame)

    # -- main loop ----------------------------------------------------------
    def run(self, duration_s: float | None = None, stop=None) -> None:
        """Run ticks until ``duration_s`` of autopilot time or ``stop()`` is true."""
        wall0 = time.monotonic()
        t0 = self.t
        while duration_s is None or self.t < t0 + duration_s - 1e-9:
            if stop is not None and stop():
                return
            self.step()
            if not self.lockstep and self.speed > 0:
                target = wall0 + (self.t - t0) / self.speed
                self._serve_until(target)

    def step(self, while_waiting=None) -> None:
        """One control tick: telemetry for t, inputs, logic, physics to t + dt.

        ``while_waiting()`` runs once the telemetry is out, while the companions
        compute their answers (recording the state of t costs no wall time there)."""
        for ep in self.endpoints:
            ep.lost_this_tick = False
            ep.await_ms = None
            ep.bundle = []
            self._release_delayed(ep)
        self.x_meas = self.faults.noisy(self.mission_t, self.x)
        if self.timing is not None:
            self.timing.on_tick(self.time_boot_ms, time.perf_counter())
        self._send_telemetry()
        for ep in self.endpoints:
            self._send_bundle(ep)
        if while_waiting is not None:
            while_waiting()
        if self.lockstep:
            self._wait_for_answers()
        else:
            self._poll()
        t = self.t
        R = rotation_matrices(self.x)
        outputs = []
        for i, ap in enumerate(self.autopilots):
            out = ap.update(t, self.x[i, 0:3], self._landed(i))
            outputs.append(out)
            self._flush_statustext(i)
        self._physics(outputs, R)
        self.tick += 1
        if self.on_tick is not None:
            self.on_tick(self)

    def _landed(self, i: int) -> bool:
        x = self.x[i]
        return x[2] >= -1e-3 and float(np.abs(x[3:6]).max()) < 0.2

    def _physics(self, outputs: list[Output], R) -> None:
        n = self.n
        kinds = [o.kind for o in outputs]
        fixed = np.zeros((n, 4))  # wrench for idle / position rows
        rate_rows = [i for i, k in enumerate(kinds) if k in ("rates", "attitude")]
        pos_rows = [i for i, k in enumerate(kinds) if k == "position"]
        idle_rows = [i for i, k in enumerate(kinds) if k == "idle"]
        if pos_rows:
            fixed[pos_rows] = self._hold_wrench(pos_rows, [outputs[i] for i in pos_rows], R)
        rate_sp = np.zeros((n, 3))
        thrust = np.zeros(n)
        for i in rate_rows:
            sp = outputs[i].setpoint
            thrust[i] = sp.thrust * self.max_thrust
            if sp.rates is not None:
                rate_sp[i] = sp.rates
            else:
                rate_sp[i] = _attitude_to_rates(R[i], sp.attitude)
        for i in idle_rows + pos_rows:
            self.rate_loop.reset(i)
        active = np.zeros(n, bool)
        active[rate_rows] = True
        idle = np.zeros(n, bool)
        idle[idle_rows] = True
        tm = self.mission_t
        self.x, rotors = self.inner.tick(self.x, rate_sp, thrust, active, fixed, idle,
                                         self.faults.force(tm), self.faults.rotor_efficiency(tm))
        self.last_wrench = self.mixer.wrench(rotors)

    def _hold_wrench(self, rows, outs, R) -> np.ndarray:
        """The autopilot's own position modes: the saturated controller at torque level."""
        m = self.hold_model
        x = self.x[rows]
        dt = self.dt_tick
        v_ref = np.zeros((len(rows), 3))
        for j, (i, o) in enumerate(zip(rows, outs)):
            self.hold_ref[i, 0:2] = o.target[0:2]
            if o.climb_rate == 0.0:
                self.hold_ref[i, 2] = o.target[2]
            else:
                z = self.hold_ref[i, 2] - o.climb_rate * dt
                if o.climb_rate > 0:  # takeoff: stop at the target altitude
                    z = max(z, o.target[2])
                self.hold_ref[i, 2] = min(z, 0.5)
                v_ref[j, 2] = -o.climb_rate
        Rr, vb, w = R[rows], x[:, 3:6], x[:, 10:13]
        h = 0.5 * dt
        pc_h, R_h, vb_h, w_h = predict_state(m, x[:, 0:3], Rr, vb, w, self.last_wrench[rows], h)
        e1 = displaced_point(m, pc_h, R_h) - (self.hold_ref[rows] + h * v_ref)
        e2 = displaced_point_velocity(m, R_h, vb_h, w_h) - v_ref
        u = control(m, R_h, vb_h, w_h, e1, e2, np.zeros_like(e1))
        tz = yaw_torque(m, self.hold_yaw, R_h, w_h)
        return np.column_stack([np.clip(u[:, 2], 0.0, self.max_thrust), u[:, 0], u[:, 1], tz])

    # -- network --------------------------------------------------------------
    def _poll(self) -> None:
        for ep in self.endpoints:
            self._drain(ep)

    def _serve_until(self, wall_target: float) -> None:
        """Answer traffic until the wall clock reaches wall_target (real-time pacing)."""
        socks = [ep.sock for ep in self.endpoints]
        by_sock = {ep.sock: ep for ep in self.endpoints}
        while True:
            now = time.monotonic()
            self._heartbeats_wall()
            if now >= wall_target:
                return
            ready, _, _ = select.select(socks, [], [], min(wall_target - now, 0.05))
            for s in ready:
                self._drain(by_sock[s])

    def _wait_for_answers(self) -> None:
        """Lockstep: block until every connected companion has answered the state sample it
        was sent this tick (none sent, or a fault lost a frame: no wait)."""
        deadline = time.monotonic() + self.lockstep_timeout
        spin_until = time.perf_counter() + self.busy_wait_s
        by_sock = {ep.sock: ep for ep in self.endpoints}
        while True:
            self._poll()
            waiting = [ep for ep in self.endpoints
                       if ep.companion_seen_wall is not None and ep.await_ms is not None
                       and ep.answered_ms < ep.await_ms and not ep.lost_this_tick]
            if not waiting:
                return
            now = time.monotonic()
            self._heartbeats_wall()
            if now >= deadline:
                for ep in waiting:
                    ep.counters.lockstep_timeouts += 1
                    if ep.counters.lockstep_timeouts in (1, 10, 100, 1000):
                        self.log(f"sitl: vehicle {self.mission.vehicles[ep.index].id}: lockstep "
                                 f"timeout at t={self.t:.3f} s: no answer within "
                                 f"{self.lockstep_timeout} s wall (count {ep.counters.lockstep_timeouts})")
                    # a companion that stays silent no longer gates the clock
                    if now - (ep.companion_seen_wall or now) > 3.0:
                        ep.companion_seen_wall = None
                return
            if time.perf_counter() < spin_until:  # a sleeping process wakes ~50 us late
                continue
            ready, _, _ = select.select([ep.sock for ep in waiting], [], [], min(deadline - now, 0.05))
            for s in ready:
                self._drain(by_sock[s])

    def _drain(self, ep: Endpoint) -> None:
        while True:
            try:
                data, addr = ep.sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                return
            reset_parser(ep.mav)
            try:
                msgs = ep.mav.parse_buffer(data) or []
            except Exception:  # noqa: BLE001 - malformed input is counted, never fatal
                ep.counters.rx_bad += 1
                continue
            if ep.mav.buf_len() > 0:  # a truncated frame at the end of the datagram
                ep.counters.rx_bad += 1
            if self.faults.faults and self.faults.link_down(self.mission_t, ep.index):
                ep.counters.rx_lost_fault += 1
                ep.lost_this_tick = True
                continue
            good = [m for m in msgs if m.get_type() != "BAD_DATA"
                    and not isinstance(m, mavlink.MAVLink_unknown)]
            if good:  # only a sender of valid MAVLink becomes the peer we answer
                ep.peer = addr
                if ep.tlog is not None:
                    for m in good:
                        self._tlog(ep, bytes(m.get_msgbuf()))
            delay = self.faults.delay(self.mission_t, ep.index) if self.faults.faults else 0.0
            for msg in msgs:
                if delay > 0 and msg in good:  # latency fault: it arrived, it acts later
                    if msg.get_type() == "SET_ATTITUDE_TARGET":
                        ep.answered_ms = max(ep.answered_ms, int(msg.time_boot_ms))
                    self._seq += 1
                    heapq.heappush(ep.in_queue, (self.t + delay, self._seq, msg))
                else:
                    self._handle(ep, msg)

    def _send(self, ep: Endpoint, msg) -> None:
        delay = 0.0
        if self.faults.faults:
            if self.faults.link_down(self.mission_t, ep.index):
                ep.counters.tx_lost_fault += 1
                ep.lost_this_tick = True
                return
            delay = self.faults.delay(self.mission_t, ep.index)
        frame = msg.pack(ep.mav)
        stamp = _state_stamp_ms(msg)
        if stamp is not None and ep.streams_hz.get(msg.get_msgId(), 0.0) < 0.999 / self.dt_tick:
            stamp = None  # a state stream slower than the control rate drives no answer
        if delay > 0:  # latency fault: sent at the first tick after t + delay
            self._seq += 1
            heapq.heappush(ep.out_queue, (self.t + delay, self._seq, frame, stamp))
            return
        self._transmit(ep, frame, stamp)

    def _transmit(self, ep: Endpoint, frame: bytes, stamp) -> None:
        if ep.tlog is not None:
            self._tlog(ep, frame)
        if ep.bundle is not None:  # the tick's telemetry: one datagram, as ArduPilot packs UDP
            ep.bundle.append((frame, stamp))
            return
        self._sendto(ep, frame, [stamp])

    def _sendto(self, ep: Endpoint, data: bytes, stamps, count: int = 1) -> None:
        try:
            ep.sock.sendto(data, ep.peer)
            ep.counters.tx_messages += count
        except OSError:
            return
        for stamp in stamps:
            if stamp is not None:  # a state sample a companion answers
                ep.await_ms = stamp if ep.await_ms is None else max(ep.await_ms, stamp)

    def _send_bundle(self, ep: Endpoint) -> None:
        """Send the tick's frames in datagrams of whole messages, each at most
        BUNDLE_MAX_BYTES (one sendto, and one wake-up of the client, per tick)."""
        frames, ep.bundle = ep.bundle, None
        start, size = 0, 0
        for k, (frame, _) in enumerate(frames):
            if size and size + len(frame) > BUNDLE_MAX_BYTES:
                self._send_frames(ep, frames[start:k])
                start, size = k, 0
            size += len(frame)
        if frames:
            self._send_frames(ep, frames[start:])

    def _send_frames(self, ep: Endpoint, frames) -> None:
        self._sendto(ep, b"".join(f for f, _ in frames), [st for _, st in frames], len(frames))

    def _release_delayed(self, ep: Endpoint) -> None:
        while ep.out_queue and ep.out_queue[0][0] <= self.t + 1e-9:
            _, _, frame, stamp = heapq.heappop(ep.out_queue)
            self._transmit(ep, frame, stamp)
        while ep.in_queue and ep.in_queue[0][0] <= self.t + 1e-9:
            self._handle(ep, heapq.heappop(ep.in_queue)[2])

    # -- incoming ---------------------------------------------------------------
    def _handle(self, ep: Endpoint, msg) -> None:
        mtype = msg.get_type()
        if mtype == "BAD_DATA" or isinstance(msg, mavlink.MAVLink_unknown):  # unknown ids: CRC unchecked
            ep.counters.rx_bad += 1
            return
        ep.counters.rx_messages += 1
        target = getattr(msg, "target_system", 0)
        if target not in (0, ep.sysid):
            ep.counters.rx_ignored += 1
            return
        handler = _HANDLERS.get(mtype)
        if handler is None:
            ep.counters.rx_ignored += 1
            return
        try:
            handler(self, ep, msg)
        except (ValueError, TypeError, OverflowError):
            ep.counters.rx_bad += 1

    def _on_heartbeat(self, ep, msg) -> None:
        if msg.type == mavlink.MAV_TYPE_ONBOARD_CONTROLLER:  # companions gate lockstep; GCSs do not
            ep.companion_seen_wall = time.monotonic()

    def _on_set_attitude_target(self, ep, msg) -> None:
        mask = msg.type_mask
        rates = np.array([msg.body_roll_rate, msg.body_pitch_rate, msg.body_yaw_rate], float)
        q = np.array(msg.q, float)
        thrust = float(msg.thrust)
        rates_used = (mask & RATE_IGNORE_ALL) == 0
        att_used = not (mask & ATT_IGNORE)
        ok = (not mask & THROTTLE_IGNORE) and math.isfinite(thrust) and (rates_used or att_used)
        if ok and rates_used:
            ok = bool(np.all(np.isfinite(rates)))
        if ok and not rates_used:
            norm = float(np.linalg.norm(q)) if np.all(np.isfinite(q)) else 0.0
            ok = norm > 0.5
            q = q / norm if ok else q
        if not ok:  # PX4 pitfalls: throttle-ignore or partial rate masks never keep offboard alive
            ep.counters.rx_setpoints_rejected += 1
            return
        ep.counters.rx_setpoints += 1
        ep.answered_ms = max(ep.answered_ms, int(msg.time_boot_ms))
        if self.timing is not None:
            self.timing.on_answer(ep.index, int(msg.time_boot_ms), time.perf_counter())
        self.autopilots[ep.index].on_setpoint(
            Setpoint(self.t, rates if rates_used else None, None if rates_used else q,
                     min(max(thrust, 0.0), 1.0)))

    def _on_command(self, ep, msg) -> None:
        ep.counters.rx_commands += 1
        cmd = msg.command
        if msg.get_type() == "COMMAND_INT":
            p = [msg.param1, msg.param2, msg.param3, msg.param4, msg.x, msg.y, msg.z]
        else:
            p = [msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7]
        if cmd == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
            result = self._set_interval(ep, int(p[0]), p[1])
        elif cmd == mavlink.MAV_CMD_REQUEST_MESSAGE:
            result = self._send_requested(ep, int(p[0]))
        else:
            result = self.autopilots[ep.index].command(self.t, cmd, p, self.x[ep.index, 0:3])
        self._send(ep, mavlink.MAVLink_command_ack_message(
            cmd, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()))
        self._flush_statustext(ep.index)

    def _set_interval(self, ep, msg_id: int, interval_us: float) -> int:
        if msg_id not in STREAMABLE or msg_id == mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            return MAV_RESULT_UNSUPPORTED
        if interval_us < 0:
            ep.streams_hz[msg_id] = 0.0
        elif interval_us == 0:
            ep.streams_hz[msg_id] = DEFAULT_STREAMS_HZ.get(msg_id, 1.0)
        else:
            ep.streams_hz[msg_id] = 1e6 / interval_us
        ep.next_due.pop(msg_id, None)
        return MAV_RESULT_ACCEPTED

    def _send_requested(self, ep, msg_id: int) -> int:
        build = _BUILDERS.get(msg_id)
        if build is None:
            return MAV_RESULT_UNSUPPORTED
        self._send(ep, build(self, ep))
        return MAV_RESULT_ACCEPTED

    def _on_param_request_list(self, ep, msg) -> None:
        names = list(self.params)
        for k, name in enumerate(names):
            self._send(ep, self._param_value(name, k))

    def _on_param_request_read(self, ep, msg) -> None:
        names = list(self.params)
        if msg.param_index >= 0:
            if msg.param_index >= len(names):
                return
            name = names[msg.param_index]
        else:
            name = _param_id(msg.param_id)
            if name not in self.params:
                return
        self._send(ep, self._param_value(name, names.index(name)))

    def _on_param_set(self, ep, msg) -> None:
        name = _param_id(msg.param_id)
        if name not in self.params:
            return
        value = float(msg.param_value)
        getter, setter = self.params[name]
        if setter is not None and math.isfinite(value):
            setter(value)
        self._send(ep, self._param_value(name, list(self.params).index(name)))

    def _param_value(self, name: str, index: int):
        return mavlink.MAVLink_param_value_message(
            name.encode(), float(self.params[name][0]()), mavlink.MAV_PARAM_TYPE_REAL32,
            len(self.params), index)

    def _on_timesync(self, ep, msg) -> None:
        if msg.tc1 == 0:  # a request: answer with our time
            self._send(ep, mavlink.MAVLink_timesync_message(int(self.t * 1e9), msg.ts1))

    # -- outgoing ---------------------------------------------------------------
    def _heartbeats_wall(self) -> None:
        """At least one heartbeat per wall second, even when the clock stalls."""
        now = time.monotonic()
        for ep in self.endpoints:
            if now - self._last_hb_wall[ep.index] >= 1.0:
                self._heartbeat(ep, now, wall=True)

    def _heartbeat(self, ep, now: float, wall: bool = False) -> None:
        if wall:  # liveness while the clock stalls: lost frames apply, sim-time latency cannot
            if not (self.faults.faults and self.faults.link_down(self.mission_t, ep.index)):
                self._transmit(ep, _b_heartbeat(self, ep).pack(ep.mav), None)
        else:
            self._send(ep, _b_heartbeat(self, ep))
        self._last_hb_wall[ep.index] = now

    def _send_telemetry(self) -> None:
        t = self.t
        now = time.monotonic()
        hb_due = self.tick % max(1, int(round(1.0 / self.dt_tick))) == 0
        for ep in self.endpoints:
            if hb_due:
                self._heartbeat(ep, now)
            for msg_id, hz in ep.streams_hz.items():
                if hz <= 0:
                    continue
                due = ep.next_due.get(msg_id, t)
                if t + 1e-9 >= due:
                    self._send(ep, _BUILDERS[msg_id](self, ep))
                    period = max(1.0 / hz, self.dt_tick)
                    ep.next_due[msg_id] = due + period if due + period > t else t + period

    def _flush_statustext(self, i: int) -> None:
        ep = self.endpoints[i]
        for severity, text in self.autopilots[i].take_messages():
            self._send(ep, mavlink.MAVLink_statustext_message(severity, text.encode(), 0, 0))
            if self.on_event is not None:
                self.on_event(i, text)

    def counters(self) -> dict:
        out = {}
        for ep in self.endpoints:
            c = vars(ep.counters).copy()
            if self.signing:  # frames dropped for a missing, wrong or replayed signature
                c["rx_signature_rejected"] = ep.mav.signing.reject_count
            out[self.mission.vehicles[ep.index].id] = c
        return out


def _state_stamp_ms(msg) -> int | None:
    """time_boot_ms of a state message a companion answers (ODOMETRY, ATTITUDE_QUATERNION)."""
    mid = msg.get_msgId()
    if mid == mavlink.MAVLINK_MSG_ID_ODOMETRY:
        return int(round(msg.time_usec / 1000))
    if mid == mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION:
        return int(msg.time_boot_ms)
    return None


def _param_id(raw) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", "replace")
    return str(raw).split("\x00")[0].strip()


def _attitude_to_rates(R, q_sp, gain: float = 6.0) -> np.ndarray:
    """Attitude setpoint -> body rates (P on the rotation error), as an attitude loop."""
    R_sp = quat_to_rotation(q_sp)
    E = R_sp.T @ R
    err = 0.5 * np.array([E[2, 1] - E[1, 2], E[0, 2] - E[2, 0], E[1, 0] - E[0, 1]])
    return -gain * err


def _param_table(server: SitlServer) -> dict:
    aps = server.autopilots
    g = server.rate_loop.gains
    af = server.airframe

    def ap_param(attr):
        def set_all(v):
            for a in aps:
                setattr(a.params, attr, v)
        return (lambda: getattr(aps[0].params, attr), set_all)

    def gain(arr, k):
        return (lambda: arr[k], lambda v: arr.__setitem__(k, v))

    table = {
        "COM_OF_LOSS_T": ap_param("offboard_loss_timeout_s"),
        "COM_OBL_HOLD_T": ap_param("failsafe_hold_s"),
        "COM_DISARM_LAND": ap_param("disarm_after_land_s"),
        "MPC_LAND_SPEED": ap_param("land_speed_m_s"),
        "MIS_TAKEOFF_ALT": ap_param("takeoff_alt_m"),
        "MPC_THR_HOVER": (lambda: af.hover_thrust_fraction, None),
        "SIH_T_MAX": (lambda: af.max_total_thrust / 4.0, None),
        "SIM_T_MAX_TOTAL": (lambda: af.max_total_thrust, None),
    }
    for axis, k in (("ROLL", 0), ("PITCH", 1), ("YAW", 2)):
        table[f"MC_{axis}RATE_P"] = gain(g.p, k)
        table[f"MC_{axis}RATE_I"] = gain(g.i, k)
        table[f"MC_{axis}RATE_D"] = gain(g.d, k)
        table[f"MC_{axis}RATE_FF"] = gain(g.ff, k)
    return table


# -- message builders -------------------------------------------------------------

def _geodetic(server, p):
    lat0, lon0, alt0 = server.home
    lat = lat0 + math.degrees(p[0] / EARTH_RADIUS_M)
    lon = lon0 + math.degrees(p[1] / (EARTH_RADIUS_M * math.cos(math.radians(lat0))))
    return lat, lon, alt0 - p[2]


def _b_heartbeat(s, ep):
    ap = s.autopilots[ep.index]
    return mavlink.MAVLink_heartbeat_message(
        mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, ap.base_mode, ap.mode.custom_mode,
        mavlink.MAV_STATE_ACTIVE if ap.armed else mavlink.MAV_STATE_STANDBY, 3)


def _b_sys_status(s, ep):
    sensors = 0x3F | 0x8000 | 0x200000  # gyro/acc/mag/baro, motors, AHRS-ish bits
    return mavlink.MAVLink_sys_status_message(sensors, sensors, sensors, 100, 16200, 500, 95,
                                              0, ep.counters.rx_bad & 0xFFFF, 0, 0, 0, 0)


def _b_attitude(s, ep):
    x = s.x_meas[ep.index]
    r, p, y = euler_from_rotation(quat_to_rotation(x[6:10]))
    return mavlink.MAVLink_attitude_message(s.time_boot_ms, r, p, y, *x[10:13])


def _b_attitude_quaternion(s, ep):
    x = s.x_meas[ep.index]
    return mavlink.MAVLink_attitude_quaternion_message(s.time_boot_ms, *x[6:10], *x[10:13], [0, 0, 0, 0])


def _ned_velocity(x):
    return quat_to_rotation(x[6:10]) @ x[3:6]


def _b_local_position(s, ep):
    x = s.x_meas[ep.index]
    v = _ned_velocity(x)
    return mavlink.MAVLink_local_position_ned_message(s.time_boot_ms, *x[0:3], *v)


def _b_global_position(s, ep):
    x = s.x_meas[ep.index]
    lat, lon, alt = _geodetic(s, x[0:3])
    v = _ned_velocity(x)
    hdg = (math.degrees(euler_from_rotation(quat_to_rotation(x[6:10]))[2]) % 360.0) * 100
    return mavlink.MAVLink_global_position_int_message(
        s.time_boot_ms, int(lat * 1e7), int(lon * 1e7), int(alt * 1000), int(-x[2] * 1000),
        int(v[0] * 100), int(v[1] * 100), int(v[2] * 100), int(hdg) % 36000)


def _b_highres_imu(s, ep):
    x = s.x_meas[ep.index]
    R = quat_to_rotation(x[6:10])
    w = s.last_wrench[ep.index]
    # specific force in body axes: thrust and drag (what an accelerometer reads)
    f = np.array([0.0, 0.0, -w[0] / s.airframe.mass]) - s.airframe.damping * x[3:6]
    if s._landed(ep.index):
        f = -GRAVITY * R[2, :]
    mag = R.T @ np.array([0.21, 0.01, 0.43])
    pressure = 1013.25 * (1 - 2.25577e-5 * (s.home[2] - x[2])) ** 5.25588
    return mavlink.MAVLink_highres_imu_message(int(s.t * 1e6), *f, *x[10:13], *mag, pressure,
                                               0.0, s.home[2] - x[2], 25.0, 0x1FFF, 0)


def _b_extended_sys_state(s, ep):
    return mavlink.MAVLink_extended_sys_state_message(0, s.autopilots[ep.index].landed_state())


def _b_altitude(s, ep):
    z = s.x[ep.index, 2]
    amsl = s.home[2] - z
    return mavlink.MAVLink_altitude_message(int(s.t * 1e6), amsl, amsl, -z, -z, -z, -z)


def _b_odometry(s, ep):
    x = s.x_meas[ep.index]
    nan9 = [float("nan")] + [0.0] * 20
    return mavlink.MAVLink_odometry_message(
        int(s.t * 1e6), mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_FRAME_BODY_FRD,
        *x[0:3], list(x[6:10]), *x[3:6], *x[10:13], nan9, nan9, 0, mavlink.MAV_ESTIMATOR_TYPE_NAIVE, 100)


def _b_home(s, ep):
    lat, lon, alt = s.home
    start = s.mission.vehicles[ep.index].start
    la, lo, al = _geodetic(s, start)
    return mavlink.MAVLink_home_position_message(int(la * 1e7), int(lo * 1e7), int(al * 1000),
                                                 *start, [1, 0, 0, 0], 0, 0, 0, int(s.t * 1e6))


def _b_autopilot_version(s, ep):
    caps = (mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | mavlink.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
            | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
            | mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2)
    return mavlink.MAVLink_autopilot_version_message(caps, 0x010F0400, 0, 0, 0, [0] * 8, [0] * 8,
                                                     [0] * 8, 0, 0, ep.sysid, [0] * 18)


def _b_system_time(s, ep):
    return mavlink.MAVLink_system_time_message(int((s.boot_wall + s.t) * 1e6), s.time_boot_ms)


def _b_timesync(s, ep):
    return mavlink.MAVLink_timesync_message(0, int(s.t * 1e9))


_BUILDERS = {
    mavlink.MAVLINK_MSG_ID_HEARTBEAT: _b_heartbeat,
    mavlink.MAVLINK_MSG_ID_SYS_STATUS: _b_sys_status,
    mavlink.MAVLINK_MSG_ID_ATTITUDE: _b_attitude,
    mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: _b_attitude_quaternion,
    mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: _b_local_position,
    mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: _b_global_position,
    mavlink.MAVLINK_MSG_ID_HIGHRES_IMU: _b_highres_imu,
    mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: _b_extended_sys_state,
    mavlink.MAVLINK_MSG_ID_ALTITUDE: _b_altitude,
    mavlink.MAVLINK_MSG_ID_ODOMETRY: _b_odometry,
    mavlink.MAVLINK_MSG_ID_HOME_POSITION: _b_home,
    mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION: _b_autopilot_version,
    mavlink.MAVLINK_MSG_ID_SYSTEM_TIME: _b_system_time,
    mavlink.MAVLINK_MSG_ID_TIMESYNC: _b_timesync,
}

_HANDLERS = {
    "HEARTBEAT": SitlServer._on_heartbeat,
    "SET_ATTITUDE_TARGET": SitlServer._on_set_attitude_target,
    "COMMAND_LONG": SitlServer._on_command,
    "COMMAND_INT": SitlServer._on_command,
    "PARAM_REQUEST_LIST": SitlServer._on_param_request_list,
    "PARAM_REQUEST_READ": SitlServer._on_param_request_read,
    "PARAM_SET": SitlServer._on_param_set,
    "TIMESYNC": SitlServer._on_timesync,
}
