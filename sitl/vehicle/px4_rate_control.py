"""PX4's body-rate controller (``RateControl``, mc_rate_control), and what PX4 SIH runs it on.

    u = K (P e + I int(e) - D d(omega)/dt) + FF omega_sp,  e = omega_sp - omega,  u in [-1, 1]
    tau = u * tau_max

as PX4 v1.15 ``RateControl::update``: the D term on the measured rate's derivative
(not the error's), the integrator (K I already in it) limited to +-MC_*_INT_LIM
and held while landed, its gain reduced for large errors (PX4's i_factor over
400 deg/s), the output normalised: 1 is the torque the control allocator gives
for a unit command, ``tau_max`` (:func:`unit_torque`, PX4's normalisation of the
pseudo-inverse's columns). No gyroscopic compensation. Not modelled: the gyro's
40 Hz and the D term's 30 Hz low-pass filters (IMU_GYRO_CUTOFF, IMU_DGYRO_CUTOFF),
the stop of integration on allocator saturation.

Values: PX4 v1.15.4 on airframe 10040 (sihsim_quadx), read on the real SITL
(~/.cache/quadswarm/ident/REPORT.md): MC_ROLLRATE_P/I/D 0.15/0.2/0.003, the same
on pitch, MC_YAWRATE_P/I 0.2/0.1, K 1, FF 0, INT_LIM 0.3. SIH's angular damper
SIH_KDW 0.025 N m s (``Ma_B = -KDW w_B``, sih.cpp) is physics the airframe schema
cannot say; :data:`SIH_ANGULAR_DAMPING` carries it for the dynamics.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

I_FACTOR_RATE = np.radians(400.0)  # rad/s: PX4's integrator gain falls off with the error over this


def _axes(roll, pitch, yaw):
    return field(default_factory=lambda: np.array([roll, pitch, yaw], float))


@dataclass
class Px4RateParams:
    """MC_ROLLRATE_* / MC_PITCHRATE_* / MC_YAWRATE_* and MC_RR/PR/YR_INT_LIM, per axis."""
    p: np.ndarray = _axes(0.15, 0.15, 0.2)
    i: np.ndarray = _axes(0.2, 0.2, 0.1)
    d: np.ndarray = _axes(0.003, 0.003, 0.0)
    ff: np.ndarray = _axes(0.0, 0.0, 0.0)
    k: np.ndarray = _axes(1.0, 1.0, 1.0)
    int_lim: np.ndarray = _axes(0.3, 0.3, 0.3)


# airframe name -> PX4's rate-loop parameters on it (the px4 personality flies these)
PX4_RATE_PARAMS = {"px4_sih_quadx": Px4RateParams}
# airframe name -> angular damping, N m s per axis (SIH_KDW)
SIH_ANGULAR_DAMPING = {"px4_sih_quadx": (0.025, 0.025, 0.025)}


def unit_torque(airframe) -> np.ndarray:
    """tau_max (3,), N m: the torque of a normalised command 1 per axis, as PX4's
    ControlAllocationPseudoInverse normalises it (roll and pitch together so that
    a full command drives the most effective actuators, yaw by its largest entry)."""
    b = airframe.allocation[1:] * airframe.rotor_speed_max ** 2  # torque per unit actuator command
    mix = np.linalg.pinv(b)
    scale = np.empty(3)
    for a in range(2):
        col = mix[:, a]
        used = int((np.abs(col) > 1e-3 * np.abs(mix).max()).sum())
        scale[a] = np.sqrt(col @ col / (used / 2.0))
    scale[:2] = scale[:2].max()
    scale[2] = mix[:, 2].max()
    return 1.0 / scale


def px4_rate_params(airframe, autopilots) -> Px4RateParams | None:
    """PX4's rate-loop parameters when a px4 personality flies an airframe PX4 has tuned
    (None: the physical PID of :mod:`sitl.vehicle.rate_loop`, the paper missions' loop).
    One rate loop per fleet: a px4 vehicle in it decides."""
    make = PX4_RATE_PARAMS.get(airframe.name)
    return make() if make is not None and "px4" in autopilots else None


def angular_damping(airframe) -> np.ndarray:
    """The simulated airframe's angular damping per axis, 1/s (KDW over the inertia)."""
    kdw = SIH_ANGULAR_DAMPING.get(airframe.name)
    return np.zeros(3) if kdw is None else np.asarray(kdw, float) / airframe.inertia


class Px4RateControl:
    """PX4's rate controller for N vehicles: torques (N, 3) in N m. Pure and batched."""

    px4 = True

    def __init__(self, airframe, n: int, params: Px4RateParams | None = None):
        self.gains = params or Px4RateParams()
        self.tau_max = unit_torque(airframe)
        self.integral = np.zeros((n, 3))  # PX4's _rate_int: K I int(e), limited
        self.previous = np.zeros((n, 3))  # the measured rate of the last step (the D term)

    def reset(self, rows) -> None:
        self.integral[rows] = 0.0
        self.previous[rows] = 0.0

    def normalised(self, rate_sp, omega, dt: float, airborne, active=None) -> np.ndarray:
        """u (N, 3) in [-1, 1]; ``airborne`` rows (of ``active`` ones) integrate."""
        g = self.gains
        err = rate_sp - omega
        u = g.k * (g.p * err - g.d * (omega - self.previous) / dt) + self.integral + g.ff * rate_sp
        rows = np.asarray(airborne, bool) if active is None else np.asarray(airborne, bool) & active
        i_factor = np.maximum(0.0, 1.0 - (err[rows] / I_FACTOR_RATE) ** 2)
        self.integral[rows] = np.clip(self.integral[rows] + i_factor * g.k * g.i * err[rows] * dt,
                                      -g.int_lim, g.int_lim)
        if active is None:
            self.previous = np.array(omega, float)
        else:
            self.previous[active] = omega[active]
        return np.clip(u, -1.0, 1.0)

    def torque(self, rate_sp, omega, dt: float, active=None, airborne=None) -> np.ndarray:
        """Torques (N, 3) for body-rate setpoints (N, 3)."""
        airborne = np.ones(len(omega), bool) if airborne is None else airborne
        return self.normalised(rate_sp, omega, dt, airborne, active) * self.tau_max
