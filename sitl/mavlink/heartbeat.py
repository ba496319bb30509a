"""Heartbeat and modes: the vehicle's HEARTBEAT (type, PX4 autopilot, base and custom
mode, system state) at 1 Hz of autopilot time and at least once per wall second
while the clock stalls; the peers' heartbeats (a companion gates lockstep, a ground
station does not); STATUSTEXT for the autopilot's mode changes and events; TIMESYNC.
"""

from __future__ import annotations

import time

from companion.link.mavlink_codec import mavlink


def heartbeat_message(ap):
    return mavlink.MAVLink_heartbeat_message(
        mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, ap.base_mode, ap.mode.custom_mode,
        mavlink.MAV_STATE_ACTIVE if ap.armed else mavlink.MAV_STATE_STANDBY, 3)


class Heartbeats:
    HANDLES = ("HEARTBEAT", "TIMESYNC")

    def __init__(self, server):
        self.s = server
        self._last_wall = [0.0] * server.n
        self.on_event = None  # optional callback(vehicle index, text) for each STATUSTEXT

    def handle(self, ep, msg) -> None:
        if msg.get_type() == "TIMESYNC":
            if msg.tc1 == 0:  # a request: answer with our time
                self.s.transport.send(ep, mavlink.MAVLink_timesync_message(int(self.s.t * 1e9), msg.ts1))
        elif msg.type == mavlink.MAV_TYPE_ONBOARD_CONTROLLER:  # companions gate lockstep; GCSs do not
            ep.companion_seen_wall = time.monotonic()

    def tick(self, ep, due: bool) -> None:
        """The heartbeat of this tick's telemetry, when one is due (1 Hz of autopilot time)."""
        if due:
            self.s.transport.send(ep, heartbeat_message(self.s.autopilots[ep.index]))
            self._last_wall[ep.index] = time.monotonic()

    def wall(self) -> None:
        """At least one heartbeat per wall second, even when the clock stalls."""
        now = time.monotonic()
        for ep in self.s.transport.endpoints:
            if now - self._last_wall[ep.index] >= 1.0:
                self.s.transport.send_now(ep, heartbeat_message(self.s.autopilots[ep.index]))
                self._last_wall[ep.index] = now

    def flush_statustext(self, i: int) -> None:
        ep = self.s.transport.endpoints[i]
        for severity, text in self.s.autopilots[i].take_messages():
            self.s.transport.send(ep, mavlink.MAVLink_statustext_message(severity, text.encode(), 0, 0))
            if self.on_event is not None:
                self.on_event(i, text)
