"""The companion's MAVLink session (pymavlink): heartbeat, streams, commands,
parameters and the setpoint sender. A thin shell: no control logic here.

Connection strings are pymavlink's: ``udpin:HOST:PORT`` (listen, the PX4
offboard convention, e.g. ``udpin:127.0.0.1:14540``), ``udpout:HOST:PORT``,
``tcp:HOST:PORT``, or a serial device with ``--baud`` (pyserial; a pseudo-terminal
too, e.g. the bundled SITL's ``/dev/pts/N``), whose streams then have a bandwidth
budget (:mod:`companion.link.bandwidth`).
"""

from __future__ import annotations

import errno
import time
from collections import deque
from dataclasses import dataclass, field

import companion.lib.mavlink.codec  # noqa: F401, I001  (selects MAVLink 2 before mavutil loads)
from companion.lib.mavlink.codec import mavlink, reset_parser
from pymavlink import mavutil  # after the codec: see above

COMPANION_COMPONENT = mavlink.MAV_COMP_ID_ONBOARD_COMPUTER


class LinkError(RuntimeError):
    """The link cannot be opened or the autopilot does not answer."""


@dataclass
class LinkStats:
    rx_messages: int = 0
    rx_bad: int = 0
    rx_other_system: int = 0  # messages of other MAVLink systems than the autopilot, dropped
    tx_setpoints: int = 0
    tx_commands: int = 0
    by_type: dict = field(default_factory=dict)


class MavlinkLink:
    def __init__(self, connection: str, baud: int = 57600, system_id: int = 1,
                 component_id: int = COMPANION_COMPONENT, busy_wait_s: float = 0.0, target_system: int = 0):
        """``target_system``: the MAVLink system id of this companion's autopilot; 0 takes the
        first autopilot heard (one autopilot per link). Where a link carries several
        (a radio mesh, a router, ports shared by mistake), name it: the others' messages
        then neither pin the link nor count as its autopilot's."""
        self.busy_wait_s = max(0.0, float(busy_wait_s))
        try:
            self.conn = mavutil.mavlink_connection(connection, baud=baud, source_system=system_id,
                                                   source_component=component_id, autoreconnect=True,
                                                   robust_parsing=True)
        except Exception as exc:  # noqa: BLE001 - pymavlink raises many kinds
            raise LinkError(f"cannot open MAVLink connection {connection!r}: {exc}") from None
        self.conn.mav.robust_parsing = True
        # a serial device's baud rate, for the bandwidth budget (companion.link.bandwidth); None: UDP, TCP
        self.serial_baud = int(self.conn.baud) if isinstance(self.conn, mavutil.mavserial) else None
        self._pin_udp_peer()
        self._corked = None  # frames held by cork() until uncork()
        self._write = self.conn.write
        self.conn.write = self._write_or_hold
        self.stats = LinkStats()
        self.target_system = int(target_system)
        self.target_component = 0
        self.last_heard_wall: float | None = None  # anything from the autopilot, once found
        self.heartbeat = None
        self._last_own_hb = 0.0

    def _pin_udp_peer(self) -> None:
        """pymavlink's udpin answers every address that ever sent it a datagram, garbage
        included, and its parser carries messages over from one datagram into the next.
        Parse each datagram whole instead, remember which address each message came from,
        and answer only the autopilot (pinned when a valid autopilot message arrives, in
        :meth:`recv`)."""
        self._sender = None
        conn = self.conn
        if not (isinstance(conn, mavutil.mavudp) and conn.udp_server):
            return
        port = conn.port
        queue: deque = deque()  # (message, the address of its datagram)

        def recv_msg():
            if not queue:
                conn.pre_message()
                try:
                    data, addr = port.recvfrom(65535)
                except OSError as exc:
                    if exc.errno in (errno.EAGAIN, errno.EWOULDBLOCK, errno.ECONNREFUSED):
                        return None
                    raise
                reset_parser(conn.mav)
                queue.extend((m, addr) for m in conn.mav.parse_buffer(data) or [])
                if not queue:
                    return None
            msg, self._sender = queue.popleft()
            conn.post_message(msg)
            return msg
        conn.recv_msg = recv_msg

    def _write_or_hold(self, buf):
        if self._corked is not None:
            self._corked.append(bytes(buf))
            return len(buf)
        return self._write(buf)

    def cork(self) -> None:
        """Hold every frame sent until :meth:`uncork` (a host's lockstep round: the SITL,
        which waits for every answer anyway, wakes once for them all)."""
        if self._corked is None:
            self._corked = []

    def uncork(self) -> None:
        held, self._corked = self._corked, None
        for buf in held or ():
            self._write(buf)

    @property
    def signed(self) -> bool:
        """Whether this link signs what it sends (MAVLink 2 signing: 13 bytes more a frame)."""
        return bool(getattr(self.conn.mav.signing, "sign_outgoing", False))

    def close(self) -> None:
        try:
            self.conn.close()
        except Exception:  # noqa: BLE001
            pass

    # -- receive ------------------------------------------------------------
    def recv(self, timeout: float):
        """The next message, or None after ``timeout`` wall seconds."""
        self.send_heartbeat_if_due()
        try:
            msg = None
            if self.busy_wait_s > 0:  # poll first: a sleeping process wakes ~50 us late
                end = time.perf_counter() + min(self.busy_wait_s, timeout)
                while msg is None and time.perf_counter() < end:
                    msg = self.conn.recv_match(blocking=False)
            if msg is None:
                msg = self.conn.recv_match(blocking=True, timeout=timeout)
        except Exception:  # noqa: BLE001 - malformed input must never stop the loop
            self.stats.rx_bad += 1
            return None
        return self._received(msg)

    def recv_batch(self, timeout: float) -> list:
        """The next message (waiting up to ``timeout`` wall seconds) and every one already
        here after it, in order: what a companion that fell behind has to catch up on."""
        first = self.recv(timeout) if timeout > 0 else None  # 0: what is here, no wait
        out = [] if first is None else [first]
        while True:
            try:
                msg = self.conn.recv_match(blocking=False)
            except Exception:  # noqa: BLE001
                self.stats.rx_bad += 1
                continue
            if msg is None:
                return out
            msg = self._received(msg)
            if msg is not None:
                out.append(msg)

    def fileno(self) -> int | None:
        """The socket to select() on (UDP and TCP links), or None."""
        port = getattr(self.conn, "port", None)
        return port.fileno() if hasattr(port, "fileno") else None

    def _received(self, msg):
        if msg is None:
            return None
        mtype = msg.get_type()
        if mtype == "BAD_DATA":
            self.stats.rx_bad += 1
            return None
        self.stats.rx_messages += 1
        self.stats.by_type[mtype] = self.stats.by_type.get(mtype, 0) + 1
        from_autopilot = (msg.get_srcComponent() == mavlink.MAV_COMP_ID_AUTOPILOT1
                          and self.target_system in (0, msg.get_srcSystem()))
        if from_autopilot and self.heartbeat is not None:
            # alive while it sends anything: at 20 % loss three 1 Hz heartbeats in a row go missing
            self.last_heard_wall = time.monotonic()
        if from_autopilot and self._sender is not None and self.conn.clients != {self._sender}:
            self.conn.clients = {self._sender}  # answer the autopilot only
            self.conn.clients_last_alive = {self._sender: time.time()}
        if mtype == "HEARTBEAT" and msg.get_srcComponent() == mavlink.MAV_COMP_ID_AUTOPILOT1 \
                and msg.type != mavlink.MAV_TYPE_GCS:
            if self.target_system in (0, msg.get_srcSystem()):
                self.target_system = msg.get_srcSystem()
                self.target_component = msg.get_srcComponent()
                self.last_heard_wall = time.monotonic()
                self.heartbeat = msg
        if self.target_system and msg.get_srcSystem() != self.target_system:
            self.stats.rx_other_system += 1  # another vehicle's: never taken for this one's
            return None
        return msg

    def wait_heartbeat(self, deadline_s: float, stop=None):
        """The autopilot's first heartbeat; LinkError if none within ``deadline_s``, or if
        ``stop()`` says so first (a SIGTERM or Ctrl-C while no autopilot answers)."""
        start = time.monotonic()
        end = start + deadline_s
        while time.monotonic() < end:
            if stop is not None and stop():
                raise LinkError(f"stopped after {time.monotonic() - start:.1f} s without an autopilot heartbeat")
            msg = self.recv(min(0.2, max(0.0, end - time.monotonic())))
            if msg is not None and msg.get_type() == "HEARTBEAT" and self.heartbeat is msg:
                return msg
        raise LinkError(f"no autopilot heartbeat within {deadline_s:g} s")

    def autopilot_silent_for(self) -> float:
        if self.last_heard_wall is None:
            return float("inf")
        return time.monotonic() - self.last_heard_wall

    # -- send ---------------------------------------------------------------
    def send_heartbeat_if_due(self) -> None:
        now = time.monotonic()
        if now - self._last_own_hb >= 1.0:
            self.conn.mav.heartbeat_send(mavlink.MAV_TYPE_ONBOARD_CONTROLLER,
                                         mavlink.MAV_AUTOPILOT_INVALID, 0, 0, mavlink.MAV_STATE_ACTIVE)
            self._last_own_hb = now

    def command(self, command: int, *params: float, confirmation: int = 0) -> None:
        p = list(params) + [0.0] * (7 - len(params))
        self.conn.mav.command_long_send(self.target_system, self.target_component, command,
                                        confirmation, *p)
        self.stats.tx_commands += 1

    def set_message_interval(self, msg_id: int, rate_hz: float) -> None:
        self.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 1e6 / rate_hz if rate_hz > 0 else -1)

    def send_rates(self, time_boot_ms: int, rates, thrust: float, type_mask: int) -> None:
        self.conn.mav.set_attitude_target_send(
            int(time_boot_ms) & 0xFFFFFFFF, self.target_system, self.target_component, type_mask,
            [1.0, 0.0, 0.0, 0.0], float(rates[0]), float(rates[1]), float(rates[2]), float(thrust))
        self.stats.tx_setpoints += 1

    def request_param(self, name: str) -> None:
        self.conn.mav.param_request_read_send(self.target_system, self.target_component,
                                              name.encode(), -1)

    def set_param(self, name: str, value: float, param_type: int = mavlink.MAV_PARAM_TYPE_REAL32) -> None:
        self.conn.mav.param_set_send(self.target_system, self.target_component, name.encode(),
                                     float(value), param_type)
