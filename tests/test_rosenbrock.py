"""The linearly implicit Rosenbrock-W methods: their order, the condensed step solve, and the model
(where the default RK4 is checked beside them against the same Dopri8 reference run).

The small sail shares tests/sails.py's structure with the dynamics tests;
every run here has N_SAVES saved times, so each method compiles once.
"""

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import esail_jax as es
from esail_jax._model import hub, initial, stiffness, tether
from esail_jax._solvers import rosenbrock
from esail_jax._model.dynamics import State, elastic_force, vector_field
from esail_jax._drivers.gradients import observables_fn
from esail_jax._model.model import model_from_config
from esail_jax._drivers.simulate import solve
from esail_jax._model.reel import Segment
from esail_jax._model.system import assemble
from sails import small_sail, tiny_gradient_sail

N_SAVES = 13


# ------------------------------------------------------------------ the method


def _oscillator(t, y, args):
    """A damped nonlinear oscillator (van der Pol, mu = 0.5) plus a time-dependent drive."""
    return jnp.stack([y[1], -y[0] - 0.5 * (y[0] ** 2 - 1.0) * y[1] + 0.1 * jnp.sin(t)])


def _jacobian(y):
    return jnp.array([[0.0, 1.0], [-1.0 - y[0] * y[1], -0.5 * (y[0] ** 2 - 1.0)]])


def _linearisation(scale):
    """``W = scale x`` the exact Jacobian (``scale`` = 0: no Jacobian at all)."""
    return rosenbrock.Linearisation(
        lambda t, y, args, shift: (shift, scale * _jacobian(y)),
        lambda factors, r, args: jnp.linalg.solve(factors[0] * jnp.eye(2) - factors[1], r),
    )


def _fixed_step_errors(cls, scale, dts):
    """Errors at t = 2 of fixed steps ``dts`` against steps of 1/1024 (one compile: dt is traced)."""
    solver = cls(linearisation=_linearisation(scale))

    @jax.jit
    def final(dt):
        sol = diffrax.diffeqsolve(
            diffrax.ODETerm(_oscillator), solver, 0.0, 2.0, dt, jnp.array([2.0, 0.0]),
            stepsize_controller=diffrax.ConstantStepSize(), max_steps=2048,
        )
        return sol.ys[-1]

    ref = final(1.0 / 1024)
    return [float(jnp.linalg.norm(final(dt) - ref)) for dt in dts]


@pytest.mark.parametrize(
    "cls, scale, order",
    [
        (rosenbrock.Ros34PW2, 1.0, 3), (rosenbrock.Ros34PW2, 0.0, 3), (rosenbrock.Ros34PW2, 0.5, 3),
        (rosenbrock.Ros34PW3, 1.0, 4), (rosenbrock.Ros34PW3, 0.0, 3),
    ],
)
def test_order_of_convergence_whatever_w(cls, scale, order):
    """A W-method keeps its order with any ``W``: ROS34PW2 is order 3 with the exact Jacobian,
    half of it or none; ROS34PW3 is order 4 with the exact one and 3 otherwise.

    Errors at h = 1/20, 1/40, 1/80 against h = 1/1024 of a non-autonomous van der Pol
    oscillator; the observed order must be within 0.3 of the nominal one (measured 2.9-3.1 and
    3.9-4.1; a wrong coefficient drops it by at least 1).
    """
    errors = _fixed_step_errors(cls, scale, (0.05, 0.025, 0.0125))
    observed = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    assert np.all(np.abs(observed - order) < 0.3), (errors, observed)


def _stiff_tracking_error(cls, with_time_derivative, lam=1e4, h=0.1):
    """Largest error over t in [0, 1] of fixed steps ``h`` on ``y' = -lam (y - sin t)`` from its slow solution."""
    lin = rosenbrock.Linearisation(
        lambda t, y, args, shift: shift + lam,
        lambda factors, r, args: r / factors,
        (lambda t, y, args: lam * jnp.cos(t) * jnp.ones_like(y)) if with_time_derivative else None,
    )
    slow = lambda t: (lam**2 * jnp.sin(t) - lam * jnp.cos(t)) / (lam**2 + 1.0)  # the solution with no transient
    ts = jnp.linspace(0.0, 1.0, 11)
    sol = diffrax.diffeqsolve(
        diffrax.ODETerm(lambda t, y, args: -lam * (y - jnp.sin(t))), cls(linearisation=lin), 0.0, 1.0, h,
        slow(jnp.zeros(1)), saveat=diffrax.SaveAt(ts=ts), stepsize_controller=diffrax.ConstantStepSize(),
    )
    return float(jnp.max(jnp.abs(sol.ys[:, 0] - slow(ts))))


def test_time_derivative_of_a_stiff_moving_equilibrium():
    """A stiff mode whose equilibrium moves (``y' = -1e4 (y - sin t)``, steps of 0.1 s, 1e3 times its
    time constant): ROS34PW3 follows it to 4e-5 with ``df/dt`` in the stages and lags it by 3e-3
    without (measured); ROS34PW2 follows it to 6e-8 either way (its stage weights of ``df/dt``
    cancel here). A wrong weight ``d_i`` breaks the first bound. This is what a deploying sail's
    growing root element does (``stiffness.time_derivative``).
    """
    good, bad = _stiff_tracking_error(rosenbrock.Ros34PW3, True), _stiff_tracking_error(rosenbrock.Ros34PW3, False)
    assert good < 1e-4 and bad > 20 * good, (good, bad)
    assert _stiff_tracking_error(rosenbrock.Ros34PW2, True) < 1e-6


# ------------------------------------------------------- the condensed step solve


@pytest.mark.parametrize(
    "overrides",
    [{}, {"aux_tether.enabled": False}, {"main_tether.elements": 1, "aux_tether.elements": 1},
     {"main_tether.mass_matrix": "lumped"}],
    ids=["aux ring", "no aux", "one element", "lumped"],
)
def test_condensed_solve_is_the_dense_one(overrides):
    """``stiffness.factor``/``solve`` against the dense matrix ``s^2 M - dF/dq - s dF/dv`` from autodiff.

    A perturbed spinning equilibrium (some elements slack, with Kelvin-Voigt damping) at
    rest: there the tangent stiffness is the exact Jacobian (the term it leaves out is
    proportional to the relative node velocities). The matrix-free product and the
    condensed solve must match the dense ones to 1e-10 relative (round-off of a
    condition number ~1e4 is 1e-12).
    """
    cfg = small_sail(**{"initial.state": "equilibrium", "main_tether.damping": 0.3, "aux_tether.damping": 0.2,
                        **overrides})
    model = model_from_config(cfg)
    system = assemble(model.structure, model.params)
    y = initial.start(system, "equilibrium")
    rng = np.random.default_rng(1)
    q = y.q + jnp.asarray(rng.normal(0.0, 0.5, y.q.shape)).at[:, :4].set(0.0)
    x, b = jnp.asarray(rng.normal(size=q.shape)), jnp.asarray(rng.normal(size=q.shape))
    _check_against_dense(State(q, jnp.zeros_like(q)), system, x, b)


@pytest.mark.parametrize("active", [1, 2, 3], ids=["root element only", "part deployed", "fully deployed"])
def test_condensed_solve_of_a_deploying_sail(active):
    """The same for a deploying sail (4 tethers of capacity 3 elements, 100 -> 300 m, aux ring)
    halfway through a segment: the root element joins the anchor straight to the remote unit
    (one element out), to the second interior node past a reeled one (two), or to the first
    (all three); reeled nodes have their unit dummy mass, the reel's mass is on the anchor,
    lengths and masses are the growing ones at that time. Same tolerances as above.
    """
    cfg = small_sail(**{"main_tether.count": 4, "main_tether.elements": 3, "main_tether.damping": 0.3,
                        "deployment.enabled": True, "deployment.initial_length": 100.0,
                        "deployment.final_length": 300.0, "deployment.speed": 1.0})
    model = model_from_config(cfg)
    length = 100.0 * active + 50.0 * (active < 3)
    segment = Segment(t_ref=jnp.asarray(0.0), length=jnp.asarray(length), rate=jnp.asarray(1.0),
                      active=jnp.asarray(active, jnp.int32))
    system = assemble(model.structure, model.params, segment)
    t = 20.0
    y = initial.start(system.at(t), "equilibrium")
    assert int(jnp.sum(system.node_active)) == active + 1
    rng = np.random.default_rng(2)
    q = y.q + jnp.asarray(rng.normal(0.0, 0.5, y.q.shape)).at[:, :4].set(0.0)
    x, b = jnp.asarray(rng.normal(size=q.shape)), jnp.asarray(rng.normal(size=q.shape))
    _check_against_dense(State(q, jnp.zeros_like(q)), system, x, b, t)


def test_time_derivative_of_the_growing_tethers():
    """``stiffness.time_derivative`` is ``M^-1 dF/dt`` of the tethers' forces at a fixed state: against
    a central difference of ``F(t)`` over +-1 ms on the part-deployed sail of the test above
    (1e-6 of its largest entry; the difference's truncation is ~1e-7 of it), and None without
    deployment.
    """
    cfg = small_sail(**{"main_tether.count": 4, "main_tether.elements": 3, "deployment.enabled": True,
                        "deployment.initial_length": 100.0, "deployment.final_length": 300.0,
                        "deployment.speed": 1.0})
    model = model_from_config(cfg)
    segment = Segment(t_ref=jnp.asarray(0.0), length=jnp.asarray(150.0), rate=jnp.asarray(1.0),
                      active=jnp.asarray(1, jnp.int32))
    system = assemble(model.structure, model.params, segment)
    t = 20.0
    y = initial.start(system.at(t), "equilibrium")
    f_t = stiffness.time_derivative(jnp.asarray(t), y, system)
    dt = 1e-3  # the root element's 1e-3 m of growth against its ~2e-2 m of stretch: no slack switch crossed
    diff = (elastic_force(y.q, y.qd, system.at(t + dt)) - elastic_force(y.q, y.qd, system.at(t - dt))) / (2 * dt)
    momentum_rate = system.at(t).mass_action(f_t.qd)
    assert float(jnp.max(jnp.abs(f_t.q))) == 0.0
    np.testing.assert_allclose(momentum_rate, diff, rtol=0, atol=1e-6 * float(jnp.abs(diff).max()))
    plain = model_from_config(small_sail())
    assert stiffness.time_derivative(0.0, y, assemble(plain.structure, plain.params)) is None


def _check_against_dense(y, system, x, b, t=0.0):
    """The condensed product and solves of :func:`_condensed_and_dense` against the dense ones (1e-10 relative)."""
    rate = jnp.asarray(np.random.default_rng(3).normal(size=6))
    action, stiff_x, u, u_dense, held, held_dense, phi = _condensed_and_dense(y, system, x, b, rate, t)
    np.testing.assert_allclose(action.ravel(), stiff_x, rtol=0, atol=1e-10 * jnp.abs(action).max())
    for got, want in ((u, u_dense), (held, held_dense)):
        assert float(jnp.linalg.norm(got.ravel() - want)) <= 1e-10 * float(jnp.linalg.norm(want))
    scale = float(jnp.abs(phi).max() * jnp.abs(held).max())
    np.testing.assert_allclose(phi @ held.ravel(), rate, rtol=0, atol=1e-10 * scale)


@eqx.filter_jit
def _condensed_and_dense(y, system, x, b, rate, t=0.0, shift=0.7):
    """The stiffness action and the condensed velocity solve on ``x``, ``b`` (3, n) at time ``t`` (s), free
    and held to ``Phi_q u = rate`` (6,), with their dense versions and the dense ``Phi_q`` (6, 3 n)."""
    n = y.q.size
    now = system.at(t)
    dq = jax.jacfwd(lambda z: elastic_force(z, y.qd, now))(y.q).reshape(n, n)
    dv = jax.jacfwd(lambda z: elastic_force(y.q, z, now))(y.qd).reshape(n, n)
    stiff_dense = -(dq + shift * dv)
    mass = now.mass_action(jnp.eye(y.q.shape[1]))  # scalar (n/3, n/3); (3, n/3) arrays flatten xyz-major
    dense = shift**2 * jnp.kron(jnp.eye(3), mass) + stiff_dense
    jac = hub.constraint_jacobian(y.q[:, :4])  # (6, 4, 3): [k, point, xyz]
    phi = jnp.zeros((6, 3, y.q.shape[1])).at[:, :, :4].set(jnp.swapaxes(jac, 1, 2)).reshape(6, n)
    saddle = jnp.block([[dense, phi.T], [phi, jnp.zeros((6, 6))]])
    factors = stiffness.factor(t, y, system, shift)
    action = stiffness.stiffness_action(x, factors, now)
    u = stiffness.velocity_solve(factors, b, now)
    held = stiffness.velocity_solve(factors, b, now, rate)
    held_dense = jnp.linalg.solve(saddle, jnp.concatenate([b.ravel(), rate]))[:n]
    return action, stiff_dense @ x.ravel(), u, jnp.linalg.solve(dense, b.ravel()), held, held_dense, phi


@pytest.mark.parametrize("beta", [1.0, 3.0])
def test_the_stage_solve_is_exact_across_the_constraints(beta):
    """Across the hub's constraints the stage solve ``u = (s I - J)^-1 r`` uses the right-hand side's own
    Jacobian: at a spinning equilibrium (the hub turning), ``Phi_q ((s I - J) u - r)_v`` (6,), ``J`` the
    whole right-hand side's by forward mode, is the one term ``W`` leaves out there, ``Phi_q(q'') u_q``,
    to 1e-10 of ``|Phi_q r_v|`` (measured 2e-16), and that term is at most 1e-5 of it (measured
    2.6e-6: the hub's accelerations are of the order of its spin squared).

    With ``W`` held to ``Phi_q`` alone (the hub's turning, ``Phi_q(q')``, left out) the thrust case
    above measured 1.4e-3 of the hub spin's swing at rtol 1e-9; with it, 5.2e-5, as with the
    exact Jacobian as ``W`` (its whole right-hand side's, dense).
    """
    cfg = small_sail(**{"initial.state": "equilibrium", "solver.constraint_stabilization": beta})
    model = model_from_config(cfg)
    system = assemble(model.structure, model.params)
    y = initial.start(system, "equilibrium")
    rng = np.random.default_rng(4)
    r = State(*(jnp.asarray(rng.normal(size=y.q.shape)) for _ in range(2)))
    assert float(jnp.abs(y.qd[:, 2:4]).max()) > 0  # the hub's axes turn
    residual, left_out, scale = _across(y, system, r, 3.0)
    np.testing.assert_allclose(residual, left_out, rtol=0, atol=1e-10 * float(scale))
    assert float(jnp.abs(left_out).max()) <= 1e-5 * float(scale)


@eqx.filter_jit
def _across(y, system, r, shift):
    """``Phi_q ((s I - J) u - r)_v`` (6,) for the stage solve ``u`` of ``r``, the part of it ``W`` leaves out,
    ``Phi_q(q'') u_q`` (6,), and ``max |Phi_q r_v|``."""
    u = stiffness.solve(stiffness.factor(0.0, y, system, shift), r, system)
    ju = jax.jvp(lambda z: vector_field(0.0, z, system), (y,), (u,))[1]
    jac = hub.constraint_jacobian(y.q[:, :4])
    residual = hub.jacobian_action(jac, shift * u.qd[:, :4] - ju.qd[:, :4] - r.qd[:, :4])
    accel = vector_field(0.0, y, system).qd[:, :4]
    left_out = hub.jacobian_action(hub.constraint_jacobian(accel), u.q[:, :4])  # Phi_q(q'') u_q
    return residual, left_out, jnp.abs(hub.jacobian_action(jac, r.qd[:, :4])).max()


@pytest.mark.parametrize("cls", [rosenbrock.Ros34PW2, rosenbrock.Ros34PW3], ids=["ros34pw2", "ros34pw3"])
def test_a_step_past_the_explicit_limit_is_stable(cls):
    """One step of 2 s, four times RK4's stability limit (0.49 s: the fastest axial mode, 5.7 rad/s),
    on a spinning equilibrium of 4 tethers of 10 km in 4 elements with an aux ring: the step map's
    spectral radius (its Jacobian by forward mode) stays within 5e-3 of one.

    The sail's own growth over 2 s is exp(2 x 3.6e-5) (the Jacobian's largest real part); measured
    1.0016 (ROS34PW2) and 1.0008 (ROS34PW3). With ``W`` not held to the hub's constraints the
    constraints' Baumgarte rates (2 beta, beta^2 at beta = 1/s) are left explicit, and the radius is
    49.6 and 5 594.
    """
    cfg = small_sail(**{"initial.state": "equilibrium", "main_tether.length": 10000.0})
    model = model_from_config(cfg)
    system = assemble(model.structure, model.params)
    y0 = initial.start(system, "equilibrium")
    radius = _step_map_radius(cls(), y0, system, 2.0)
    assert radius <= 1.0 + 5e-3, radius


@eqx.filter_jit
def _step_map_radius(solver, y0, system, h):
    """Spectral radius of the Jacobian of one step of ``h`` s from ``y0`` (no after-step projection)."""
    shape, half = y0.q.shape, y0.q.size
    term = diffrax.ODETerm(vector_field)

    def step(z):
        y = State(z[:half].reshape(shape), z[half:].reshape(shape))
        y1 = solver.step(term, 0.0, h, y, system, vector_field(0.0, y, system), False)[0]
        return jnp.concatenate([y1.q.ravel(), y1.qd.ravel()])

    jac = jax.jacfwd(step)(jnp.concatenate([y0.q.ravel(), y0.qd.ravel()]))
    return jnp.abs(jnp.linalg.eigvals(jac)).max()


def test_slack_elements_have_no_stiffness():
    """An element shorter than its rest length carries no force, so no tangent stiffness."""
    xa, xb = jnp.zeros((3, 2)), jnp.array([[0.9, 1.1], [0.0, 0.0], [0.0, 0.0]])
    k = tether.tangent_stiffness(xa, xb, xa, xa, 1.0, 100.0, 0.0, 1.0)
    assert float(jnp.abs(k[..., 0]).max()) == 0.0
    # the taut one: EA/l0^3 d d^T + N/l0 I along x (N = EA eps, eps = (1.21 - 1)/2)
    np.testing.assert_allclose(k[0, 0, 1], 100.0 * 1.21 + 100.0 * 0.105, rtol=1e-14)


# ------------------------------------------------------------- the model


def _run(method, rtol, start, duration, **overrides):
    cfg = small_sail(**{"solver.method": method, "solver.rtol": rtol, "solver.atol": rtol, "initial.state": start,
                        "output.duration": duration, "output.save_interval": duration / (N_SAVES - 1), **overrides})
    sol = solve(model_from_config(cfg))
    assert sol.result == diffrax.RESULTS.successful
    return {k: np.asarray(v) for k, v in sol.observables.items()}, sol


SERIES = ("spin_rate", "hub_spin_rate", "coning_angle_mean", "nutation_angle", "tension_main", "thrust_b")


@pytest.fixture(scope="module")
def thrust_runs():
    """alpha = 30 deg from the spinning equilibrium, 120 s: the reference, ROS34PW2 and RK4 (the
    default method, at the default rtol).

    (ROS34PW3 shares every part but its tableau, checked by the order test; at rtol 1e-7 it
    measured 8.5e-5 of the hub spin's swing here.)
    """
    kw = {"attitude.sail_angle_deg": 30.0}
    return {
        "reference": _run("dopri8", 1e-10, "equilibrium", 120.0, **kw),
        "ros34pw2": _run("ros34pw2", 1e-8, "equilibrium", 120.0, **kw),
        "rk4": _run("rk4", 1e-8, "equilibrium", 120.0, **kw),
    }


@pytest.mark.parametrize("method", ["ros34pw2", "rk4"])
@pytest.mark.slow
def test_thrust_case_matches_the_explicit_reference(thrust_runs, method):
    """The accuracy contract, reduced sail: spin rates, coning, nutation, root tensions and thrust
    within 1e-3 of each series' swing of the Dopri8 reference at rtol 1e-10.

    The hub's spin rate swings by only 2.3e-7 rad/s in these 120 s, so it sets the tolerance:
    ROS34PW2 at rtol 1e-8 measured 2.7e-4 of it (1 297 steps; 5.2e-5 at 1e-9). Every other
    series is within 1.4e-4 (the nutation angle, near zero here, is the least well conditioned).
    RK4 at rtol 1e-8 (5 495 steps) measured 3.6e-4 on the nutation angle and at most 2.5e-6 elsewhere.
    """
    ref, _ = thrust_runs["reference"]
    obs, _ = thrust_runs[method]
    for name in SERIES:
        a, b = obs[name], ref[name]
        swing = np.ptp(b, axis=0).max()
        assert swing > 0, name
        assert np.abs(a - b).max() <= 1e-3 * swing, (name, np.abs(a - b).max() / swing)


@pytest.mark.parametrize("method, energy_bound, momentum_bound", [("ros34pw2", 2e-5, 1e-5), ("rk4", 1e-9, 1e-12)])
@pytest.mark.slow
def test_free_flight_conserves_and_keeps_the_constraints(method, energy_bound, momentum_bound):
    """No thrust, gravity or control, rtol 1e-7 from the spinning equilibrium, 120 s.

    Neither method conserves energy or angular momentum exactly; they drift by its local errors.
    ROS34PW2, 130 steps of ~rtol each, measured: energy 5.6e-4 J of 57 J (9.8e-6), angular
    momentum 4.9e-6 relative; bounds 2e-5 of the spin kinetic energy (~48 J) and 1e-5 relative.
    With the exact Jacobian as ``W`` it takes the same 130 steps and drifts 5.6e-4 J; with the
    hub free in ``W`` (its Baumgarte rates explicit) the error test held it to 205 steps (1.6e-4 J).
    RK4, 3 241 steps at its stability limit, far inside the tolerance: energy 1.7e-11 relative, angular momentum 2e-14; bounds 1e-9 and 1e-12 (Dopri8 at the same
    rtol, 2 352 steps: 3e-12 and 1e-15). The hub constraint residual stays at or below 1e-10 (the
    projection after every step; measured 2e-16)."""
    obs, _ = _run(method, 1e-7, "equilibrium", 120.0,
                  **{"environment.thrust": False, "environment.gravity": False})
    e, h = obs["energy"], obs["angular_momentum"]
    assert np.abs(e - e[0]).max() < energy_bound * 0.5 * 4 * 1.5 * (0.004 * 1001.0) ** 2
    assert np.abs(h - h[0]).max() < momentum_bound * np.linalg.norm(h[0])
    assert obs["constraint_residual"].max() <= 1e-10


@pytest.mark.parametrize("method, dt", [("ros34pw2", 0.5), ("rk4", 0.05)])
@pytest.mark.slow
def test_forward_mode_derivative_matches_finite_differences(method, dt):
    """Forward-mode derivatives through fixed ROS34PW2 steps of 0.5 s or RK4 steps of 0.05 s (the tiny gradient sail,
    smooth switches, hub + remote control towards 0.0041 rad/s, 20 s) against central
    differences of the same discrete map, one compile: each column of d(readout)/d ln p to
    1e-5 of its norm (central differences at h = 1e-4 relative: ~1e-8 truncation, ~1e-9
    round-off)."""
    cfg = tiny_gradient_sail(**{"solver.method": method, "solver.dt0": dt, "solver.max_steps": round(20.0 / dt) + 8,
                                "control.gain_hub": 10.0, "control.gain_remote": 10.0,
                                "control.desired_spin_rate": 0.0041,
                                "output.duration": 20.0, "output.save_interval": 10.0})
    wrt = ("control.gain_hub", "main_tether.length", "main_tether.youngs_modulus")
    f = observables_fn(cfg, wrt=wrt, adjoint="forward")
    v0 = f.values0

    def readout(values):
        obs = f(values)
        return jnp.stack([obs["hub_omega_b"][-1, 0], obs["spin_rate"][-1], obs["tension_main"][-1, 0],
                          obs["control_torque"][-1]])

    tangent = jax.jit(lambda values, direction: jax.jvp(readout, (values,), (direction,)))
    base = np.abs(np.asarray(tangent(v0, {k: jnp.asarray(0.0) for k in wrt})[0]))
    for key in wrt:
        unit = {k: jnp.asarray(float(k == key)) for k in wrt}
        p = abs(float(v0[key]))
        ad = np.asarray(tangent(v0, unit)[1]) * p / base
        h = 1e-4 * p
        up = np.asarray(tangent({**v0, key: v0[key] + h}, unit)[0])
        down = np.asarray(tangent({**v0, key: v0[key] - h}, unit)[0])
        fd = (up - down) / (2 * h) * p / base
        assert np.linalg.norm(fd) > 1e-6, (key, fd)  # the readout depends on it: the check is not void
        assert np.linalg.norm(ad - fd) <= 1e-5 * np.linalg.norm(fd), (key, ad, fd)


@pytest.mark.slow
def test_shared_sweep_matches_single_runs():
    """A ``shared``-step sweep integrates its members with the same W-method: two members
    against their own runs, to the tolerance (1e-7 relative: shared steps differ)."""
    cfg = small_sail(**{"solver.method": "ros34pw2", "initial.state": "equilibrium",
                        "output.duration": 60.0, "output.save_interval": 5.0})
    ds = es.sweep(cfg, {"hub.spin_rate": [0.004, 0.0045]}, mode="shared")
    assert list(ds["status"].values) == ["ok", "ok"]
    for i, w in enumerate((0.004, 0.0045)):
        single = es.simulate(cfg.replace(**{"hub.spin_rate": w}))
        a, b = ds["spin_rate"].values[i], single["spin_rate"].values
        assert np.abs(a - b).max() <= 1e-6 * np.abs(b).max()
