"""The adaptive classical Runge-Kutta method: its order, its error estimate and its stability limit.

Its accuracy on the sail (the contract against the Dopri8 reference) is
checked with the other methods in tests/test_rosenbrock.py, which shares
that reference run.
"""

import diffrax
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from esail_jax._solvers.rk4 import RK4
from test_rosenbrock import _oscillator  # the driven van der Pol oscillator the W-methods' order test uses


@jax.jit
def _final(dt):
    """The state at t = 2 after fixed steps of ``dt`` (traced: one compile)."""
    sol = diffrax.diffeqsolve(diffrax.ODETerm(_oscillator), RK4(), 0.0, 2.0, dt, jnp.array([2.0, 0.0]),
                              stepsize_controller=diffrax.ConstantStepSize(), max_steps=4096)
    return sol.ys[-1]


@jax.jit
def _one_step_error(h):
    """The embedded error estimate of one step of ``h`` from (2, 0) at t = 0."""
    solver, term, y0 = RK4(), diffrax.ODETerm(_oscillator), jnp.array([2.0, 0.0])
    state = solver.init(term, 0.0, h, y0, None)
    y1, err, _, _, _ = solver.step(term, 0.0, h, y0, None, state, False)
    return y1, err


def _final_from(h):
    """The state at t = ``h`` from (2, 0), by Dopri8 steps of h / 64 (error ~1e-20)."""
    sol = diffrax.diffeqsolve(diffrax.ODETerm(_oscillator), diffrax.Dopri8(), 0.0, h, h / 64, jnp.array([2.0, 0.0]),
                              stepsize_controller=diffrax.ConstantStepSize(), max_steps=64)
    return sol.ys[-1]


def test_order_four_on_a_nonlinear_problem():
    """Fixed steps of 1/16, 1/32, 1/64 s against steps of 1/2048 s: the error falls 16x per halving.

    A nonlinear, time-dependent problem checks the nonlinear order conditions, not only the
    stability polynomial. Measured orders 4.06, 4.03; bounds: [3.8, 4.2]."""
    ref = _final(1.0 / 2048)
    e = [float(jnp.linalg.norm(_final(dt) - ref)) for dt in (1 / 16, 1 / 32, 1 / 64)]
    orders = np.log2(np.array(e[:-1]) / np.array(e[1:]))
    assert np.all((orders > 3.8) & (orders < 4.2)), (e, orders)


def test_embedded_estimate_is_third_order():
    """The error estimate of one step scales as h^4 (a third-order local error), and it bounds the
    step's true error, which scales as h^5 (the fourth-order solution is the one kept), from above.

    Measured at h = 0.1, 0.05, 0.025 s: the estimate's order 4.17, 4.07; the true error 0.41, 0.23,
    0.12 of the estimate. Bounds: orders in [3.8, 4.3]; true error below half the estimate, and its
    share at least 1.7x smaller per halving."""
    est, share = [], []
    for h in (0.1, 0.05, 0.025):
        y1, err = _one_step_error(h)
        est.append(float(jnp.linalg.norm(err)))
        share.append(float(jnp.linalg.norm(y1 - _final_from(h))) / est[-1])
    orders = np.log2(np.array(est[:-1]) / np.array(est[1:]))
    assert np.all((orders > 3.8) & (orders < 4.3)), (est, orders)
    assert share[0] < 0.5 and np.all(np.array(share[:-1]) / np.array(share[1:]) > 1.7), share


@pytest.mark.parametrize("z, bounded", [(2.80, True), (2.85, False)])
def test_imaginary_axis_stability_limit(z, bounded):
    """An undamped oscillation at ``omega h = z``: stable up to ``2 sqrt 2 = 2.828`` (|R| < 1),
    decaying below it (|R(2.80 i)| = 0.93 per step), growing beyond (|R(2.85 i)| = 1.055: 1e23
    in 1 000 steps).

    This is the limit the tethers' axial modes set on the step (``h < 2.83 / omega_max``)."""
    omega = 10.0
    rotate = lambda t, y, args: jnp.stack([omega * y[1], -omega * y[0]])
    sol = diffrax.diffeqsolve(diffrax.ODETerm(rotate), RK4(), 0.0, 1000 * z / omega, z / omega,
                              jnp.array([1.0, 0.0]), stepsize_controller=diffrax.ConstantStepSize(), max_steps=1001)
    amplitude = float(jnp.linalg.norm(sol.ys[-1]))
    assert (amplitude <= 1.0) if bounded else (amplitude > 1e10), amplitude
