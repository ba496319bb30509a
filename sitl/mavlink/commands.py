"""The command microservice: COMMAND_LONG and COMMAND_INT, each answered with a
COMMAND_ACK. Stream commands go to the telemetry, flight commands to the autopilot."""

from __future__ import annotations

from companion.link.mavlink_codec import mavlink
from sitl.vehicle.state import P


def command_params(msg) -> list:
    """param1..7 of a COMMAND_LONG, or of a COMMAND_INT (x, y, z as params 5-7)."""
    if msg.get_type() == "COMMAND_INT":
        return [msg.param1, msg.param2, msg.param3, msg.param4, msg.x, msg.y, msg.z]
    return [msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7]


class Commands:
    HANDLES = ("COMMAND_LONG", "COMMAND_INT")

    def __init__(self, server):
        self.s = server

    def handle(self, ep, msg) -> None:
        s = self.s
        ep.counters.rx_commands += 1
        cmd, p = msg.command, command_params(msg)
        if cmd == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
            result = s.telemetry.set_interval(ep, int(p[0]), p[1])
        elif cmd == mavlink.MAV_CMD_REQUEST_MESSAGE:
            result = s.telemetry.send_requested(ep, int(p[0]))
        else:
            result = s.autopilots[ep.index].command(s.t, cmd, p, s.x[ep.index, P])
        s.transport.send(ep, mavlink.MAVLink_command_ack_message(
            cmd, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()))
        s.heartbeats.flush_statustext(ep.index)
