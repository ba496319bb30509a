"""The compiled control step of one vehicle: packs what :class:`companion.core.step.ControlCore`
knows into the kernel's vectors (:mod:`companion.control.compiled`; laid out as
:mod:`companion.lib.layout`), keeps the reference filter's state, and gives back what
the numpy step gives.

Two or more active avoidance rows whose matrix is ill-conditioned (cond > 1e2: peers
nearly in one plane or line) are left to numpy's :func:`~companion.control.nsb.nsb_velocity`
between two kernel calls; everything else is compiled.
"""

from __future__ import annotations

import gc
import logging
import os
import threading
import time

import numpy as np

from companion.control.nsb import nsb_velocity
from companion.lib.layout import (CST, CST_G, CST_MASS, DES, DES_SIZE, MEM, MEM_STARTED, OUT_ACTIVE, OUT_SIZE, RM,
                                  ROWS_SIZE, ST, TR, WORK_SIZE)
from companion.lib.limits import MAX_RATE_RAD_S
from companion.lib.state import VehicleState

BACKENDS = ("auto", "numpy", "compiled", "python")
_EMPTY3 = np.zeros((0, 3))
_EMPTY1 = np.zeros(0)
_warm = {"thread": None, "started": 0.0, "seconds": None, "error": None, "pid": None}  # one warm-up per process
_lock = threading.Lock()
log = logging.getLogger(__name__)


def _kernels():
    """companion.control.compiled, imported only for a core that may take it: it imports numba
    (about 35 MB; loading the compiled kernel another 35 MB, see the README)."""
    from companion.control import compiled  # lazy: numba's 35 MB only for a core that takes it
    return compiled


def available() -> bool:
    """Whether numba is installed (the compiled kernel exists); imports it."""
    return _kernels().control_step_compiled is not None


def _arr(x):
    """x as a C-contiguous, writable float64 array (one numba signature for every call)."""
    if type(x) is np.ndarray and x.dtype == np.float64 and x.flags.c_contiguous and x.flags.writeable:
        return x
    return np.array(x, float)


def _work(rows: int) -> np.ndarray:
    """combine_rows' scratch for up to ``rows`` avoidance rows."""
    return np.zeros((max(rows, 3) + WORK_SIZE, 3))


def _nsb_fields(gd) -> dict:
    """The CST fields of the guidance: NSB's parameters and the reference filter's (all 0.0 without NSB)."""
    n = gd.nsb
    if n is None:
        return dict.fromkeys(("NSB", "RADIUS", "LAMBDA1", "L2", "S_MAX1", "S_MAX2", "SATURATED", "CIRCULATION",
                              "K_V", "TAU", "ACCEL_MAX"), 0.0)
    k_v, *_ = np.asarray(n.k_v, float).reshape(-1)  # the one vehicle's
    return {"NSB": 1.0, "RADIUS": n.d, "LAMBDA1": n.lambda1, "L2": np.broadcast_to(np.asarray(n.lambda2, float), 3),
            "S_MAX1": n.s_max1, "S_MAX2": n.s_max2, "SATURATED": float(n.saturated), "CIRCULATION": n.circulation,
            "K_V": float(k_v), "TAU": gd.filter_tau, "ACCEL_MAX": gd.accel_max}


class CompiledStep:
    """One vehicle's step through the kernel. ``core``: the ControlCore it stands in for
    (its model, yaw gains, guidance, horizon and rate model, read when this is built;
    the rate model again whenever it is replaced, e.g. by the hover-thrust calibration)."""

    def __init__(self, core, python: bool = False):
        self.k = compiled = _kernels()
        self.python = python
        self.kernel = compiled.control_step if python else compiled.control_step_compiled
        m, y, gd = core.model, core.yaw, core.guidance
        n = gd.nsb
        (self.vehicle,) = gd.vehicles
        self.params = n
        self.cst = CST.pack(MASS=m.mass, J=m.inertia, D=m.damping, DELTA=m.delta, KP=m.kp, KD=m.kd,
                            SWING=m.swing_damping, G=m.gravity, HORIZON=core.horizon, DT=core.dt, HEADING=y.heading,
                            YAW_KP=y.kp, YAW_KD=y.kd, **_nsb_fields(gd))
        self.d = 0.0 if n is None else float(n.d)
        self.mem = MEM.zeros()
        self.compiled_rows = 0  # steps with two or more active rows combined in the kernel
        self.numpy_rows = 0  # ... and by numpy (ill-conditioned rows)
        self.rows = np.zeros((8, ROWS_SIZE))
        self.work = _work(8)
        self._rm_for = object()  # the rate model self.rm was packed from
        self.rm = RM.zeros()
        self._done = compiled.DONE
        traj = self.vehicle.trajectory
        self._static = self._circle = None
        fenced = self.vehicle.fence is not None  # its reference held inside (companion.lib.fence), as numpy's
        if traj is None:
            self._static = DES.pack(P=np.asarray(self.vehicle.held_reference(0.0)[0], float), V=0.0, A=0.0)
        elif traj.type == "circle" and not fenced:
            self._circle = TR.pack(C=traj.center, R=traj.radius_m, RATE=traj.angular_rate_rad_s,
                                   PHASE=traj.phase_rad, PLANE=np.asarray(self.vehicle.plane, float).ravel())
            self._circle_fn = compiled.circle_reference if python else compiled.circle_reference_compiled

    def restart(self) -> None:
        """The reference filter starts again where the vehicle is, at the next step."""
        self.mem[:] = 0.0

    @property
    def filter_state(self):
        """(p_r, p_r_dot, p_r_ddot) of the reference filter for the next step, or None before its start."""
        if self.mem[MEM_STARTED] == 0.0:
            return None
        return self.mem[MEM.P].copy(), self.mem[MEM.V].copy(), self.mem[MEM.A].copy()

    def _rate_model(self, rate_model):
        if rate_model is self._rm_for:
            return self.rm
        rm = RM.zeros()
        if rate_model is not None:
            gain = np.ones(3) if rate_model.gain is None else rate_model.gain
            rm = RM.pack(BW=rate_model.bandwidth, MAX_THRUST=rate_model.max_thrust, J=rate_model.inertia, GAIN=gain,
                         ON=1.0, HOVER=self.cst[CST_MASS] * self.cst[CST_G] / rate_model.max_thrust,
                         MAX_RATE=MAX_RATE_RAD_S)
        self.rm, self._rm_for = rm, rate_model
        return rm

    def step(self, state, peers, t: float, last_wrench, rate_model):
        """The kernel's output vector (layout.OUT) for one sampled state."""
        st = ST.pack(P=state.position, Q=state.attitude, V=state.velocity_body, W=state.rates)
        if self._static is not None:
            des = self._static
        elif self._circle is not None:
            des = np.empty(DES_SIZE)
            self._circle_fn(self._circle, float(t), des)
        else:
            p_d, v_d, a_d = self.vehicle.held_reference(t)
            des = DES.pack(P=p_d, V=v_d, A=a_d)
        others = _arr(peers.positions)
        vel = _EMPTY3 if peers.velocities is None else _arr(peers.velocities)
        rad = _EMPTY1 if peers.radius is None else _arr(peers.radius)
        if self.rows.shape[0] < others.shape[0]:
            self.rows = np.zeros((others.shape[0], ROWS_SIZE))
            self.work = _work(others.shape[0])
        out = np.empty(OUT_SIZE)
        rm = self._rate_model(rate_model)
        last = _arr(last_wrench)
        if self.kernel(st, des, others, vel, rad, self.mem, last, self.cst, rm, _EMPTY1, False, self.rows,
                       self.work, out) == self._done:
            self.compiled_rows += out[OUT_ACTIVE] >= 2
            return out
        # ill-conditioned rows: numpy's supervisor on the same inputs (the filter's state before its step)
        m = self.mem
        ref = nsb_velocity(m[None, MEM.P], des[None, DES.P], des[None, DES.V], others[None], self.params,
                           radius=None if peers.radius is None else rad[None], velocity=m[None, MEM.V],
                           others_velocity=None if peers.velocities is None else vel[None])
        (v_ref,), (active,) = ref.velocity, ref.active
        self.kernel(st, des, others, vel, rad, self.mem, last, self.cst, rm, v_ref, True, self.rows,
                    self.work, out)
        out[OUT_ACTIVE] = active
        self.numpy_rows += 1
        return out


def start_warm_up(core, probe_peers) -> None:
    """Compile the kernel (or load it from numba's cache) in a background thread, once per
    process, from the core's construction: the companion answers its autopilot meanwhile (a
    first compilation takes seconds: 16 companions at once would miss the runner's connect
    deadline), and the ready phase covers it. The first step waits for it (:func:`wait_ready`).
    ``probe_peers``: the core's Surroundings of one far peer, the probe step's input."""
    with _lock:
        if _warm["thread"] is not None:
            if _warm["pid"] != os.getpid() and _warm["seconds"] is not None:  # forked from a warm process
                _warm["pid"] = os.getpid()
                log.info("%s", describe(forked=True))
            return
        _warm["pid"] = os.getpid()
        probe = CompiledStep(core)
        _warm["started"] = time.perf_counter()
        _warm["thread"] = threading.Thread(target=_warm_run, args=(probe, core.rate_model, probe_peers),
                                           name="control-step-jit",
                                           daemon=True)
        _warm["thread"].start()


def _warm_run(probe, rate_model, probe_peers) -> None:
    s = VehicleState(0.0, np.zeros(3), np.array([1.0, 0, 0, 0]), np.zeros(3), np.zeros(3))
    try:
        probe.step(s, probe_peers, 0.0, np.zeros(4), rate_model)
        _warm["seconds"] = time.perf_counter() - _warm["started"]
        # numba's objects (~80 000) would stay in the collector's generations: a full collection
        # 13 -> 47 ms (a control step's jitter), the interpreter's exit 0.2 -> 1.3 s. Out of them:
        gc.freeze()
        log.info("%s", describe())
    except Exception as e:  # noqa: BLE001 - any failure to compile: the numpy path flies
        _warm["error"] = f"{type(e).__name__}: {e}"


def describe(forked: bool = False) -> str:
    """The log line that says the compiled step is in use, and when it was ready
    (``forked``: in a process forked from one that had loaded it, e.g. the runner's fork server)."""
    if forked:
        return (f"control step: compiled (numba; ready at start-up: loaded in {_warm['seconds'] * 1e3:.0f} ms "
                "by the process this one was forked from)")
    return (f"control step: compiled (numba; ready {_warm['seconds'] * 1e3:.0f} ms after start-up, "
            "compiled in the background)")


def warmed_up() -> bool:
    """Whether the background warm-up has ended (compiled, or failed: then numpy flies)."""
    thread = _warm["thread"]
    return thread is None or not thread.is_alive()


def wait_ready() -> tuple[float, str | None]:
    """Wait for the background warm-up: (seconds waited, error or None)."""
    t0 = time.perf_counter()
    _warm["thread"].join()
    return time.perf_counter() - t0, _warm["error"]
