"""The parameter microservice: PARAM_REQUEST_LIST / _READ / PARAM_SET over a table of
PX4-named parameters (offboard failsafe, landing, take-off, hover thrust, rate-loop
gains), all REAL32. A set changes every vehicle (one airframe, one tuning)."""

from __future__ import annotations

import math
import struct

from companion.link.mavlink_codec import mavlink

INT_PARAMS = {"COM_OBL_RC_ACT"}  # INT32 on PX4; PX4 carries them bytewise in param_value


def int_bytewise(value: float) -> int:
    """The int32 a PX4 INT32 PARAM_VALUE/PARAM_SET carries in its float's bytes."""
    return struct.unpack("<i", struct.pack("<f", value))[0]


def float_bytewise(value: int) -> float:
    return struct.unpack("<f", struct.pack("<i", int(value)))[0]


def param_id(raw) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", "replace")
    return str(raw).split("\x00")[0].strip()


def param_table(autopilots, rate_gains, airframe) -> dict:
    """name -> (getter, setter or None)."""
    def ap_param(attr, kind=float):
        def set_all(v):
            for a in autopilots:
                setattr(a.params, attr, kind(v))
        return (lambda: getattr(autopilots[0].params, attr), set_all)

    def gain(arr, k):
        return (lambda: arr[k], lambda v: arr.__setitem__(k, v))

    table = {
        "COM_OF_LOSS_T": ap_param("offboard_loss_timeout_s"),
        "COM_OBL_RC_ACT": ap_param("offboard_loss_action", int),
        "COM_DISARM_LAND": ap_param("disarm_after_land_s"),
        "MPC_LAND_SPEED": ap_param("land_speed_m_s"),
        "MIS_TAKEOFF_ALT": ap_param("takeoff_alt_m"),
        "MPC_THR_HOVER": (lambda: airframe.hover_thrust_fraction, None),
        "SIH_T_MAX": (lambda: airframe.max_total_thrust / 4.0, None),
        "SIM_T_MAX_TOTAL": (lambda: airframe.max_total_thrust, None),
    }
    for axis, k in (("ROLL", 0), ("PITCH", 1), ("YAW", 2)):
        table[f"MC_{axis}RATE_P"] = gain(rate_gains.p, k)
        table[f"MC_{axis}RATE_I"] = gain(rate_gains.i, k)
        table[f"MC_{axis}RATE_D"] = gain(rate_gains.d, k)
        table[f"MC_{axis}RATE_FF"] = gain(rate_gains.ff, k)
    return table


class Params:
    HANDLES = ("PARAM_REQUEST_LIST", "PARAM_REQUEST_READ", "PARAM_SET")

    def __init__(self, server, table: dict):
        self.s = server
        self.table = table
        self._names = list(table)

    def handle(self, ep, msg) -> None:
        kind = msg.get_type()
        if kind == "PARAM_REQUEST_LIST":
            for name in self._names:
                self._send_value(ep, name)
            return
        if kind == "PARAM_REQUEST_READ" and msg.param_index >= 0:
            if msg.param_index < len(self._names):
                self._send_value(ep, self._names[msg.param_index])
            return
        name = param_id(msg.param_id)
        if name not in self.table:  # PX4 does not answer an unknown name either
            ep.counters.rx_ignored += 1
            return
        if kind == "PARAM_SET":
            value = float(msg.param_value)
            if name in INT_PARAMS:
                value = float(int_bytewise(value)) if msg.param_type == mavlink.MAV_PARAM_TYPE_INT32 \
                    else float(round(value)) if math.isfinite(value) else value
            setter = self.table[name][1]
            if setter is not None and math.isfinite(value):
                setter(value)
        self._send_value(ep, name)

    def _send_value(self, ep, name: str) -> None:
        value = self.table[name][0]()
        kind = mavlink.MAV_PARAM_TYPE_REAL32
        if name in INT_PARAMS:
            value, kind = float_bytewise(int(value)), mavlink.MAV_PARAM_TYPE_INT32
        self.s.transport.send(ep, mavlink.MAVLink_param_value_message(
            name.encode(), float(value), kind, len(self._names), self._names.index(name)))
