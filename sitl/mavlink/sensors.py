"""Sensor models behind the telemetry: IMU (specific force, gyro, magnetometer,
barometer), altitude, and the geodetic position about the mission's home.

Each is a message builder taking (server, endpoint), as in :mod:`sitl.mavlink.telemetry`.
"""

from __future__ import annotations

import math

import numpy as np

from companion.frames import GRAVITY, euler_from_rotation, quat_to_rotation
from companion.link.mavlink_codec import mavlink
from sitl.vehicle.state import P, Q, THRUST, V, W, Z, landed, ned_velocity

EARTH_RADIUS_M = 6378137.0
MAGNETIC_FIELD_NED_GAUSS = np.array([0.21, 0.01, 0.43])
SEA_LEVEL_HPA = 1013.25


def geodetic(home, p):
    """(lat deg, lon deg, alt m AMSL) of a NED position about ``home`` (flat earth)."""
    lat0, lon0, alt0 = home
    lat = lat0 + math.degrees(p[0] / EARTH_RADIUS_M)
    lon = lon0 + math.degrees(p[1] / (EARTH_RADIUS_M * math.cos(math.radians(lat0))))
    return lat, lon, alt0 - p[2]


def global_position(s, ep):
    x = s.x_meas[ep.index]
    lat, lon, alt = geodetic(s.home, x[P])
    v = ned_velocity(x)
    hdg = (math.degrees(euler_from_rotation(quat_to_rotation(x[Q]))[2]) % 360.0) * 100
    return mavlink.MAVLink_global_position_int_message(
        s.time_boot_ms, int(lat * 1e7), int(lon * 1e7), int(alt * 1000), int(-x[Z] * 1000),
        int(v[0] * 100), int(v[1] * 100), int(v[2] * 100), int(hdg) % 36000)


def highres_imu(s, ep):
    x = s.x_meas[ep.index]
    R = quat_to_rotation(x[Q])
    af = s.airframe
    # specific force in body axes: thrust and drag (what an accelerometer reads)
    f = np.array([0.0, 0.0, -s.last_wrench[ep.index, THRUST] / af.mass]) - af.damping * x[V]
    if landed(s.x[ep.index]):
        f = -GRAVITY * R[2, :]
    mag = R.T @ MAGNETIC_FIELD_NED_GAUSS
    amsl = s.home[2] - x[Z]
    pressure = SEA_LEVEL_HPA * (1 - 2.25577e-5 * amsl) ** 5.25588
    return mavlink.MAVLink_highres_imu_message(int(s.t * 1e6), *f, *x[W], *mag, pressure,
                                               0.0, amsl, 25.0, 0x1FFF, 0)


def altitude(s, ep):
    z = s.x[ep.index, Z]
    amsl = s.home[2] - z
    return mavlink.MAVLink_altitude_message(int(s.t * 1e6), amsl, amsl, -z, -z, -z, -z)


def home_position(s, ep):
    start = s.mission.vehicles[ep.index].start
    la, lo, al = geodetic(s.home, start)
    return mavlink.MAVLink_home_position_message(int(la * 1e7), int(lo * 1e7), int(al * 1000),
                                                 *start, [1, 0, 0, 0], 0, 0, 0, int(s.t * 1e6))
