"""The compiled inner loop computes what the numpy reference computes."""

import numpy as np
import pytest

from companion.lib.frames import GRAVITY
from sitl.vehicle import kernels
from sitl.vehicle.dynamics import initial_state
from sitl.vehicle.inner_loop import InnerLoop
from sitl.vehicle.rate_loop import RateLoopGains
from sitl.vehicle.state import V, W, Z

BACKENDS = ["python"] + (["compiled"] if kernels.rate_mode_tick_compiled is not None else [])


def _scenario(airframe, n, rng):
    x = initial_state(rng.uniform(-5, 5, (n, 3)) - [0, 0, 5], rng.uniform(-3, 3, n))
    x[:, V] = rng.normal(0, 2, (n, 3))
    x[:, W] = rng.normal(0, 1, (n, 3))
    x[0, Z], x[0, V.start + 2] = -0.001, 3.0  # about to touch the ground
    hover = airframe.mass * GRAVITY
    rate_sp = rng.normal(0, 2, (n, 3))
    rate_sp[1] = [30.0, -30.0, 40.0]  # saturates the mixer: yaw is given up first
    thrust = rng.uniform(0.3, 1.6, n) * hover
    active = rng.random(n) < 0.7
    active[:2] = True
    idle = ~active & (rng.random(n) < 0.5)
    fixed = np.column_stack([np.full(n, hover), rng.normal(0, 0.05, (n, 3))])
    force = rng.normal(0, 0.5, (n, 3))
    eff = np.ones((n, 4))
    eff[2, 1] = 0.6
    return x, rate_sp, thrust, active, fixed, idle, force, eff


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("motor_lag", [False, True])
@pytest.mark.parametrize("disturbed", [False, True])
def test_backend_matches_numpy_reference(airframe, backend, motor_lag, disturbed):
    rng = np.random.default_rng(7)
    n = 9
    x, rate_sp, thrust, active, fixed, idle, force, eff = _scenario(airframe, n, rng)
    if not disturbed:
        force = eff = None
    gains = RateLoopGains()
    gains.d[:] = [0.01, 0.01, 0.0]  # exercise the D and feedforward terms too
    gains.ff[:] = [0.02, 0.0, 0.01]
    ref = InnerLoop(airframe, 0.002, 5, n, motor_lag=motor_lag, gains=gains, backend="numpy")
    other = InnerLoop(airframe, 0.002, 5, n, motor_lag=motor_lag, gains=gains, backend=backend)
    xr, xo = x.copy(), x.copy()
    for _ in range(4):
        xr, rr = ref.tick(xr, rate_sp, thrust, active, fixed, idle, force, eff)
        xo, ro = other.tick(xo, rate_sp, thrust, active, fixed, idle, force, eff)
    assert np.max(np.abs(xr - xo)) < 1e-9
    assert np.max(np.abs(rr - ro)) < 1e-9
    assert np.max(np.abs(ref.rate_loop.integral - other.rate_loop.integral)) < 1e-12
    assert xr[0, 2] == 0.0 and xo[0, 2] == 0.0  # ground contact in both
    assert np.all(rr[idle] == 0.0)


def test_compiled_backend_needs_numba(airframe, monkeypatch):
    monkeypatch.setattr(kernels, "rate_mode_tick_compiled", None)
    with pytest.raises(ValueError, match="numba"):
        InnerLoop(airframe, 0.002, 5, 1, backend="compiled")
    assert InnerLoop(airframe, 0.002, 5, 1).backend == "numpy"


@pytest.mark.skipif(kernels.rate_mode_tick_compiled is None, reason="numba is in the test extra")
def test_a_fault_mid_flight_needs_no_compile_beyond_the_warm_up(airframe):
    """A gust or a degraded rotor arriving mid-flight (force / efficiency from the fault
    schedule, broadcast to every vehicle) runs the kernel the warm-up compiled: on a cold numba
    cache another specialisation took seconds of lockstep, and the companion lost its autopilot."""
    loop = InnerLoop(airframe, 0.002, 5, 2, backend="compiled")
    signatures = list(kernels.rate_mode_tick_compiled.signatures)
    x = initial_state(np.array([[0.0, 0.0, -5.0], [3.0, 0.0, -5.0]]), np.zeros(2))
    args = (np.zeros((2, 3)), np.full(2, airframe.mass * GRAVITY), np.ones(2, bool), np.zeros((2, 4)),
            np.zeros(2, bool))
    loop.tick(x, *args)
    gust = np.array([[4.0, 0.0, 0.0], [0.0, 0.0, 0.0]])  # (N, 3), as FaultSchedule.force gives it
    loop.tick(x, *args, force=gust, efficiency=np.array([[1.0, 0.5, 1.0, 1.0], [1.0, 1.0, 1.0, 1.0]]))
    loop.tick(x, *args, force=np.array([4.0, 0.0, 0.0]), efficiency=np.array([1.0, 0.5, 1.0, 1.0]))
    assert list(kernels.rate_mode_tick_compiled.signatures) == signatures
    # the force and efficiency arguments (6, 7) are never read-only, another type to numba
    assert not any("readonly" in str(sig[6]) + str(sig[7]) for sig in signatures), signatures
