"""The autopilot's inner loop for N vehicles over one control tick.

Per physics step: body-rate PID (:mod:`sitl.vehicle.rate_loop`) -> mixer
(:mod:`sitl.vehicle.mixer`) -> RK4 dynamics (:mod:`sitl.vehicle.dynamics`). Two back ends
compute the same thing: ``numpy`` (the readable reference) and ``compiled``
(:mod:`sitl.vehicle.kernels`, needs the optional numba). ``auto`` takes the compiled
one when numba is installed.
"""

from __future__ import annotations

import numpy as np

from companion.lib.model import Airframe
from sitl.vehicle import kernels
from sitl.vehicle.dynamics import QuadrotorDynamics
from sitl.vehicle.mixer import Mixer
from sitl.vehicle.px4_rate_control import Px4RateControl, Px4RateParams
from sitl.vehicle.rate_loop import RateLoop, RateLoopGains
from sitl.vehicle.state import QW, STATE_SIZE, W, Z

BACKENDS = ("auto", "numpy", "compiled", "python")


class InnerLoop:
    def __init__(self, airframe: Airframe, dt: float, substeps: int, n: int, motor_lag: bool = False,
                 gains: RateLoopGains | Px4RateParams | None = None, backend: str = "auto",
                 angular_damping=None):
        """``gains``: the physical PID's (default) or PX4's parameters (:class:`Px4RateParams`,
        PX4's RateControl structure); ``angular_damping`` (3,) 1/s, see QuadrotorDynamics."""
        if backend not in BACKENDS:
            raise ValueError(f"backend must be one of {BACKENDS}, not {backend!r}")
        if backend == "compiled" and kernels.rate_mode_tick_compiled is None:
            raise ValueError("backend 'compiled' needs numba: pip install 'quadswarm[fast]'")
        if backend == "auto":
            backend = "numpy" if kernels.rate_mode_tick_compiled is None else "compiled"
        self.backend = backend  # "python" runs the kernel uncompiled (tests only: slow)
        self.airframe = airframe
        self.dt = float(dt)
        self.substeps = int(substeps)
        self.n = n
        self.dyn = QuadrotorDynamics(airframe, dt, motor_lag=motor_lag, angular_damping=angular_damping)
        self.mixer = Mixer(airframe)
        self.rate_loop = (Px4RateControl(airframe, n, gains) if isinstance(gains, Px4RateParams)
                          else RateLoop(airframe.inertia, n, gains or RateLoopGains()))
        self._rotors = np.zeros((n, 4))
        af = airframe
        self._consts = (af.allocation.copy(), np.linalg.inv(af.allocation), af.rotor_speed_max ** 2,
                        af.rotor_speed_max, 1.0 / af.mass, af.inertia.copy(), 1.0 / af.inertia,
                        np.concatenate([af.damping, self.dyn.angular_damping]), self.dyn.gravity,
                        1.0 / af.motor_time_constant)
        if self.backend == "compiled":
            self._warm_up()

    def _warm_up(self) -> None:
        """Compile (or load from numba's cache) now, before any endpoint is served:
        the first compilation takes seconds, longer than a companion waits for a heartbeat."""
        x = np.zeros((1, STATE_SIZE))
        x[0, QW] = 1.0
        self._run_kernel(kernels.rate_mode_tick_compiled, x, np.zeros((1, 3)), np.zeros(1), np.ones(1, bool),
                         np.zeros((1, 4)), np.zeros(1, bool), np.zeros((1, 3)), np.ones((1, 4)),
                         np.zeros((1, 3)), np.zeros((1, 3)), 1, np.zeros((1, 4)))

    def tick(self, x, rate_sp, thrust, active, fixed, idle, force=None, efficiency=None):
        """Advance ``x`` (N, 17) by ``substeps`` steps -> (new x, last rotor command (N, 4)).

        ``active`` rows follow the body-rate setpoints ``rate_sp`` (N, 3) with thrust
        ``thrust`` (N,) in N; the others take the ``fixed`` wrench (N, 4); ``idle``
        rows get zero rotor speeds. ``force`` (N, 3) NED and ``efficiency`` (N, 4)
        are the disturbance and rotor-degradation faults, or None.
        """
        if self.backend == "numpy":
            return self._tick_numpy(x, rate_sp, thrust, active, fixed, idle, force, efficiency)
        n = x.shape[0]
        x = np.array(x, float, order="C")
        # writable copies: numba compiles a read-only array (what broadcast_to gives) as another type,
        # which took seconds on a cold cache the moment a gust began (the companion lost its autopilot)
        force = np.zeros((n, 3)) if force is None else np.array(np.broadcast_to(force, (n, 3)), float)
        eff = np.ones((n, 4)) if efficiency is None else np.array(np.broadcast_to(efficiency, (n, 4)), float)
        kernel = kernels.rate_mode_tick_compiled if self.backend == "compiled" else kernels.rate_mode_tick
        self._run_kernel(kernel, x, rate_sp, thrust, active, fixed, idle, force, eff,
                         self.rate_loop.integral, self.rate_loop.previous, self.substeps, self._rotors)
        return x, self._rotors.copy()

    def _run_kernel(self, kernel, x, rate_sp, thrust, active, fixed, idle, force, eff, integral,
                    prev_error, substeps, rotors_out) -> None:
        """The kernel's call: contiguous arrays of the types it was compiled for, the gains
        as they are now (PARAM_SET may have changed them), the airframe constants."""
        g = self.rate_loop.gains

        def c(a, dtype=float):
            return np.ascontiguousarray(a, dtype)
        if self.rate_loop.px4:
            i_limit, px4 = 0.0, np.concatenate([g.k, g.int_lim, self.rate_loop.tau_max]).astype(float)
        else:
            i_limit, px4 = float(g.i_limit), np.zeros(0)
        kernel(x, c(rate_sp), c(thrust), c(active, np.bool_), c(fixed), c(idle, np.bool_), c(force), c(eff),
               integral, prev_error, c(g.p), c(g.i), c(g.d), c(g.ff), i_limit, px4, self.dt, substeps,
               self.dyn.motor_lag, self.dyn.ground, *self._consts, self.dyn.lag_substeps, rotors_out)

    def _tick_numpy(self, x, rate_sp, thrust, active, fixed, idle, force, efficiency):
        active = np.asarray(active, bool)
        idle_rows = np.flatnonzero(idle)
        all_rates = bool(active.all())
        any_rates = bool(active.any())
        rotors = None
        for _ in range(self.substeps):
            if any_rates:
                tau = self.rate_loop.torque(rate_sp, x[:, W], self.dt, None if all_rates else active,
                                            x[:, Z] < 0.0)
                if all_rates:  # the common case: no fancy indexing in the physics loop
                    wrench = np.column_stack([thrust, tau])
                else:
                    wrench = np.where(active[:, None], np.column_stack([thrust, tau]), fixed)
            else:
                wrench = fixed
            rotors = self.mixer.rotor_speeds(wrench)
            if idle_rows.size:
                rotors[idle_rows] = 0.0
            x = self.dyn.step(x, rotors, force, efficiency)
        return x, rotors
