"""Unit tests of the physics kernels (docs/model.md sections 2, 3, 5).

Every test compares a kernel with an independent reference (autodiff, an
analytic formula, a quadrature, exact decimal arithmetic) and states its
tolerance and why. float64 is enabled in ``conftest.py``.
"""

import subprocess
import sys
from decimal import Decimal, getcontext

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from esail_jax._model import dynamics, environment, gather, hub, initial, system, tether
from esail_jax._model import mass as mass_ops
from esail_jax._model.constants import AU, ELEMENTARY_CHARGE, MU_SUN, PROTON_MASS, VACUUM_PERMITTIVITY
from esail_jax._model.smallops import small_matmul
from esail_jax._model.system import Params, Structure

EPS = np.finfo(np.float64).eps  # 2.2e-16


# --------------------------------------------------------------------------
# helpers
# --------------------------------------------------------------------------


def random_orthogonal(rng, proper=True):
    """Haar-random orthogonal matrix (3, 3); a rotation (det +1) when ``proper``."""
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))[None, :]
    if proper and np.linalg.det(q) < 0:
        q[:, 0] = -q[:, 0]
    return q


def unit(v):
    return v / np.linalg.norm(v)


def element_at_strain(rng, l0, eps):
    """Random element (xa, xb) whose Green strain is ``eps``."""
    length = l0 * np.sqrt(1.0 + 2.0 * eps)
    xa = rng.normal(size=3)
    xb = xa + length * unit(rng.normal(size=3))
    return jnp.asarray(xa), jnp.asarray(xb)


def dense_mass(sysm):
    """The reduced mass matrix (n, n) kg of a System, assembled densely from its mass action."""
    return np.asarray(sysm.mass_action(jnp.eye(sysm.structure.n_points)))


def rel_err(a, b):
    a, b = np.asarray(a), np.asarray(b)
    return np.max(np.abs(a - b)) / np.max(np.abs(b))


# jitted once per Structure (static): eager dispatch of the assembly is slow on CPU
_assemble = jax.jit(system.assemble, static_argnums=0)
_evaluate = jax.jit(dynamics.evaluate)
_nodes = jax.jit(gather.nodes, static_argnums=1)
_scatter = jax.jit(gather.scatter, static_argnums=3)

Z3 = jnp.zeros(3)
L0 = 2.0
EA = 1.0e3


# --------------------------------------------------------------------------
# 1. tether element
# --------------------------------------------------------------------------


def _forces(xa, xb, sw=None, va=Z3, vb=Z3, damping=0.0):
    return tether.internal_forces(xa, xb, va, vb, L0, EA, damping, sw)


def _neg_grad_energy(xa, xb, sw=None):
    ga, gb = jax.grad(lambda a, b: tether.strain_energy(a, b, L0, EA, sw), argnums=(0, 1))(xa, xb)
    return -ga, -gb


@pytest.mark.parametrize("eps", [1e-6, 1e-3, 0.02, 0.3])
def test_internal_force_is_minus_energy_gradient_hard(eps):
    rng = np.random.default_rng(1)
    xa, xb = element_at_strain(rng, L0, eps)
    fa, fb = _forces(xa, xb)
    ga, gb = _neg_grad_energy(xa, xb)
    # Same expression evaluated two ways (closed form vs autodiff) on O(1)
    # inputs: float64 round-off, ~1e-15 relative; 1e-12 leaves margin.
    assert rel_err(fb, gb) < 1e-12
    assert rel_err(fa, ga) < 1e-12
    assert np.linalg.norm(fb) > 0.0
    # Newton's third law: exact by construction (fa = -fb).
    np.testing.assert_array_equal(np.asarray(fa), -np.asarray(fb))


@pytest.mark.parametrize("eps", [-0.05, -3e-3, -1e-3, -1e-4, 0.0, 1e-4, 1e-3, 3e-3, 0.05])
def test_internal_force_is_minus_energy_gradient_smooth(eps):
    rng = np.random.default_rng(2)
    sw = 1e-3
    xa, xb = element_at_strain(rng, L0, eps)
    fa, fb = _forces(xa, xb, sw)
    ga, gb = _neg_grad_energy(xa, xb, sw)
    # In compression the ramp (eps + sqrt(eps^2+w^2))/2 ~ w^2/(4|eps|) is a
    # cancellation; autodiff of the potential sums O(|eps|) terms to get it,
    # amplifying round-off by |eps|/ramp <= 4 (|eps|/w)^2 = 1e4 here:
    # ~1e-12 relative, so 1e-10.
    assert rel_err(fb, gb) < 1e-10
    assert rel_err(fa, ga) < 1e-10
    assert np.linalg.norm(fb) > 0.0  # the smooth ramp carries a little force in compression


@pytest.mark.parametrize("eps", [-0.4, -0.1, -1e-3, -1e-9])
def test_hard_switch_zero_force_in_compression(eps):
    rng = np.random.default_rng(3)
    xa, xb = element_at_strain(rng, L0, eps)
    assert float(tether.strain(xa, xb, L0)) < 0.0
    va, vb = jnp.asarray(rng.normal(size=3)), jnp.asarray(rng.normal(size=3))
    for damping in (0.0, 0.5):  # Kelvin-Voigt damping must be off while slack too
        fa, fb = _forces(xa, xb, None, va, vb, damping)
        # exact: the switch multiplies by 0.0 (no tolerance)
        assert np.all(np.asarray(fa) == 0.0) and np.all(np.asarray(fb) == 0.0)
        assert float(tether.tension(xa, xb, va, vb, L0, EA, damping)) == 0.0
    assert float(tether.strain_energy(xa, xb, L0, EA)) == 0.0


@pytest.mark.parametrize("lumped", [False, True])
def test_mass_matrix_spd_and_total_mass(lumped):
    rho, l0 = 1.155e-5, 1000.0 / 7.0
    m = np.asarray(tether.mass_matrix(rho, l0, lumped))
    full = np.kron(m, np.eye(3))
    # symmetric: exact (entries are the same float product)
    np.testing.assert_array_equal(full, full.T)
    ev = np.linalg.eigvalsh(full)
    # positive definite: smallest eigenvalue rho l0 / 6 (consistent) or rho l0 / 2
    # (lumped), far above round-off (~1e-16 rho l0)
    assert ev.min() > 0.1 * rho * l0
    # total mass: sum of kron(M, I3) / 3 = rho l0; a handful of float64 ops, 1e-14
    assert abs(full.sum() / 3.0 - rho * l0) < 1e-14 * rho * l0
    # rigid translation: 1/2 v^T M v = 1/2 (rho l0) |v|^2
    v = np.tile(np.array([0.3, -1.2, 0.7]), 2)
    assert abs(v @ full @ v - rho * l0 * (v[:3] @ v[:3])) < 1e-13 * rho * l0


@pytest.mark.parametrize("sw", [None, 1e-3])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_internal_forces_frame_invariant(sw, seed):
    rng = np.random.default_rng(10 + seed)
    xa, xb = element_at_strain(rng, L0, 0.05 * rng.uniform(-1.0, 1.0))
    va, vb = jnp.asarray(rng.normal(size=3)), jnp.asarray(rng.normal(size=3))
    q = random_orthogonal(rng, proper=False)
    c = 10.0 * rng.normal(size=3)
    fa, fb = _forces(xa, xb, sw, va, vb, damping=0.1)
    ga, gb = _forces(q @ xa + c, q @ xb + c, sw, q @ va, q @ vb, damping=0.1)
    # A translation by |c| ~ 10 costs ~|c| eps_64 ~ 2e-15 absolute in xb - xa;
    # the strain amplifies relative length errors by ~2/|eps| (<= 1e3 for the
    # smallest strains drawn): < 1e-11 relative.
    scale = max(np.linalg.norm(fb), 1e-30)
    assert np.linalg.norm(gb - q @ fb) < 1e-11 * scale
    assert np.linalg.norm(ga - q @ fa) < 1e-11 * scale


@pytest.mark.parametrize("sw", [None, 1e-3])
def test_tension_is_force_magnitude(sw):
    rng = np.random.default_rng(4)
    for eps in (1e-4, 0.01, 0.2):
        xa, xb = element_at_strain(rng, L0, eps)
        # damped, stretching element (positive strain rate) keeps N > 0
        d = xb - xa
        va, vb = Z3, 1e-2 * d
        t = tether.tension(xa, xb, va, vb, L0, EA, 0.3, sw)
        _, fb = _forces(xa, xb, sw, va, vb, damping=0.3)
        # same product N |d| / l0 formed in two orders: round-off, 1e-13
        assert abs(float(t) - float(jnp.linalg.norm(fb))) < 1e-13 * float(t)


def test_smooth_ramp_within_half_width_of_hard_switch():
    w = 1e-3
    grid = jnp.concatenate([jnp.linspace(-0.05, 0.05, 2001), jnp.linspace(-5 * w, 5 * w, 2001)])
    hard = tether.tension_only(grid, None)
    smooth = tether.tension_only(grid, w)
    diff = np.asarray(smooth - hard)
    # exact bound w/2 (attained at eps = 0); 1e-15 absolute for round-off
    assert np.all(diff >= -1e-15)
    assert diff.max() <= w / 2 + 1e-15
    assert diff.max() > 0.49 * w  # the grid contains eps = 0
    # and the same bound on the nodal force of an element: |dfb| <= EA (w/2) |d| / l0
    rng = np.random.default_rng(5)
    for eps in np.linspace(-0.02, 0.02, 41):
        xa, xb = element_at_strain(rng, L0, eps)
        _, fh = _forces(xa, xb, None)
        _, fs = _forces(xa, xb, w)
        bound = EA * (w / 2) * float(jnp.linalg.norm(xb - xa)) / L0
        assert float(jnp.linalg.norm(fs - fh)) <= bound * (1.0 + 1e-12)


# --------------------------------------------------------------------------
# 2. hub in natural coordinates
# --------------------------------------------------------------------------


def _rigid_hub(rng, d_over_h=1.0):
    """Random hub (q, qd, A, v_cm, w, m, r, H, d) in rigid motion."""
    m = rng.uniform(100.0, 2000.0)
    r = rng.uniform(0.3, 2.0)
    height = rng.uniform(0.3, 2.0)
    d = d_over_h * height
    a = random_orthogonal(rng)
    p_i = rng.normal(size=3) * 5.0
    q = np.stack([p_i, p_i + d * a[:, 0], a[:, 1], a[:, 2]], axis=1)
    v_cm = rng.normal(size=3)
    w = rng.normal(size=3)
    qd = np.stack([v_cm, v_cm + np.cross(w, d * a[:, 0]), np.cross(w, a[:, 1]), np.cross(w, a[:, 2])], axis=1)
    return q, qd, a, v_cm, w, m, r, height, d


@pytest.mark.parametrize("d_over_h", [1.0, 0.5, 2.0])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_hub_kinetic_energy(d_over_h, seed):
    rng = np.random.default_rng(100 + seed)
    q, qd, a, v, w, m, r, height, d = _rigid_hub(rng, d_over_h)
    mm = np.asarray(hub.mass_matrix(m, r, height, d))
    ke = 0.5 * np.sum(qd * (qd @ mm))
    jb = np.diag([m * r**2 / 2, m * (3 * r**2 + height**2) / 12, m * (3 * r**2 + height**2) / 12])
    wb = a.T @ w
    ref = 0.5 * m * v @ v + 0.5 * wb @ jb @ wb
    # O(1) sums of positive-ish terms; the translational/rotational cross
    # terms cancel between the p_i and p_j blocks (cancellation factor ~ (1+a)):
    # round-off ~1e-15, tolerance 1e-12
    assert abs(ke - ref) < 1e-12 * ref
    np.testing.assert_allclose(np.asarray(hub.inertia_body(m, r, height)), jb, rtol=1e-15)
    np.testing.assert_allclose(np.asarray(hub.frame(jnp.asarray(q), d)), a, atol=1e-14)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_hub_constraints_and_rate_vanish(seed):
    rng = np.random.default_rng(200 + seed)
    q, qd, a, v, w, m, r, height, d = _rigid_hub(rng)
    q, qd = jnp.asarray(q), jnp.asarray(qd)
    # entries are O(d^2) and O(1) quantities rebuilt from an orthonormal
    # matrix: round-off ~1e-15, atol 1e-12
    assert np.max(np.abs(np.asarray(hub.constraints(q, d)))) < 1e-12
    assert np.max(np.abs(np.asarray(hub.constraint_rate(q, qd)))) < 1e-12
    # ... and they are not identically zero off the constraint manifold
    assert np.max(np.abs(np.asarray(hub.constraints(q * 1.01, d)))) > 1e-3
    assert np.max(np.abs(np.asarray(hub.constraint_rate(q, qd + 0.1 * q)))) > 1e-3


@pytest.mark.parametrize("seed", [0, 1])
def test_hub_constraint_jacobian_matches_autodiff(seed):
    rng = np.random.default_rng(300 + seed)
    d = 1.3
    for q in (jnp.asarray(_rigid_hub(rng)[0]), jnp.asarray(rng.normal(size=(3, 4)))):
        jac_ad = jax.jacfwd(lambda x: hub.constraints(x, d))(q)  # (6, 3, 4): [k, i, a]
        jac_ad = jnp.transpose(jac_ad, (0, 2, 1))  # -> [k, a, i]
        jac = hub.constraint_jacobian(q)
        assert jac.shape == (6, 4, 3)
        # the Jacobian is linear in q with integer coefficients: round-off only
        np.testing.assert_allclose(np.asarray(jac), np.asarray(jac_ad), rtol=0, atol=1e-13)


def test_hub_jacobian_products_equal_the_dense_ones():
    """The broadcast forms of ``Phi_q x``, ``Phi_q^T lam``, ``Phi_q M^-1 Phi_q^T`` and ``small_matmul``
    equal the dense matrix products (O(1) numbers, sums of at most 12 terms: 1e-13)."""
    rng = np.random.default_rng(350)
    q, x = jnp.asarray(rng.normal(size=(3, 4))), jnp.asarray(rng.normal(size=(3, 4)))
    lam, a = jnp.asarray(rng.normal(size=6)), rng.normal(size=(4, 4))
    minv = jnp.asarray(a @ a.T)
    jac = hub.constraint_jacobian(q)
    dense = np.asarray(jac).reshape(6, 12)  # columns (a, i)
    kron = np.kron(np.asarray(minv), np.eye(3))
    np.testing.assert_allclose(hub.jacobian_action(jac, x), dense @ np.asarray(x).T.ravel(), rtol=0, atol=1e-13)
    np.testing.assert_allclose(np.asarray(hub.jacobian_transpose_action(jac, lam)).T.ravel(),
                               dense.T @ np.asarray(lam), rtol=0, atol=1e-13)
    np.testing.assert_allclose(hub.constraint_schur(jac, minv), dense @ kron @ dense.T, rtol=0, atol=1e-12)
    b2, b3 = rng.normal(size=(4, 5)), rng.normal(size=(4, 6, 7))
    np.testing.assert_allclose(small_matmul(np.asarray(x), b2), np.asarray(x) @ b2, rtol=0, atol=1e-13)
    np.testing.assert_allclose(small_matmul(np.asarray(x), b3), np.einsum("ik,kte->ite", np.asarray(x), b3),
                               rtol=0, atol=1e-13)


@pytest.mark.parametrize("d_over_h", [1.0, 0.1, 10.0])
@pytest.mark.parametrize("seed", [0, 1])
def test_schur_solve_matches_lapack(d_over_h, seed):
    """The multipliers' 6 x 6 solve (Gauss-Jordan without pivoting) against LAPACK's, on hubs of
    random size and mass, the axis-point distance from 0.1 to 10 hub heights (the Schur
    complement's condition 3 to 7e5; measured errors <= 2e-16 relative): within 10 cond(S) eps."""
    rng = np.random.default_rng(360 + seed)
    q, _, _, _, _, m, r, height, d = _rigid_hub(rng, d_over_h)
    schur = hub.constraint_schur(hub.constraint_jacobian(jnp.asarray(q)),
                                 jnp.asarray(np.linalg.inv(np.asarray(hub.mass_matrix(m, r, height, d)))))
    rhs = rng.normal(size=6)
    got = np.asarray(hub.schur_solve(schur, jnp.asarray(rhs)))
    ref = np.linalg.solve(np.asarray(schur), rhs)
    assert np.linalg.norm(got - ref) < 10 * np.linalg.cond(np.asarray(schur)) * EPS * np.linalg.norm(ref)


@pytest.mark.parametrize("seed", [0, 1])
def test_hub_constraint_curvature_is_second_directional_derivative(seed):
    rng = np.random.default_rng(400 + seed)
    d = 0.8
    q = jnp.asarray(rng.normal(size=(3, 4)))
    qd = jnp.asarray(rng.normal(size=(3, 4)))
    phi = lambda s: hub.constraints(q + s * qd, d)
    second = jax.jacfwd(jax.jacfwd(phi))(0.0)
    # Phi is quadratic: exact second derivative, round-off on O(1) numbers
    np.testing.assert_allclose(np.asarray(hub.constraint_curvature(qd)), np.asarray(second), rtol=0, atol=1e-13)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_hub_angular_velocity(seed):
    rng = np.random.default_rng(500 + seed)
    q, qd, a, v, w, m, r, height, d = _rigid_hub(rng)
    w_got = np.asarray(hub.angular_velocity(jnp.asarray(q), jnp.asarray(qd), d))
    # O(1) cross products: round-off, 1e-12 relative
    assert np.linalg.norm(w_got - w) < 1e-12 * np.linalg.norm(w)


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_hub_torque_force_virtual_work(seed):
    rng = np.random.default_rng(600 + seed)
    q, _, a, _, _, _, _, _, d = _rigid_hub(rng)
    tau = rng.normal(size=3)
    f = np.asarray(hub.torque_force(jnp.asarray(tau), jnp.asarray(q)))
    for _ in range(3):
        dth = rng.normal(size=3)
        dq = np.stack([np.zeros(3), np.cross(dth, q[:, 1] - q[:, 0]), np.cross(dth, q[:, 2]), np.cross(dth, q[:, 3])], axis=1)
        work = np.sum(f * dq)
        # O(1) products; a few terms cancel: round-off ~1e-15, tolerance 1e-12
        assert abs(work - tau @ dth) < 1e-12 * np.linalg.norm(tau) * np.linalg.norm(dth)
        # no work in a rigid virtual translation
        dc = rng.normal(size=3)
        dq_t = np.stack([dc, dc, np.zeros(3), np.zeros(3)], axis=1)
        assert abs(np.sum(f * dq_t)) < 1e-14 * np.linalg.norm(tau) * np.linalg.norm(dc)


def _cylinder_quadrature(m, r, height, n_x=6, n_r=6, n_phi=16):
    """Points (N, 3) in body axes (x = symmetry axis) and masses (N,) of a solid cylinder.

    Gauss-Legendre in x, Gauss-Legendre in radius with the rho weight folded
    in, trapezoid in angle: exact for polynomials of degree < 2 n_x, 2 n_r - 1, n_phi.
    """
    tx, wx = np.polynomial.legendre.leggauss(n_x)
    x, wx = 0.5 * height * tx, 0.5 * height * wx
    tr, wr = np.polynomial.legendre.leggauss(n_r)
    rr, wr = 0.5 * r * (tr + 1.0), 0.5 * r * wr * (0.5 * r * (tr + 1.0))
    ph = 2.0 * np.pi * np.arange(n_phi) / n_phi
    wp = np.full(n_phi, 2.0 * np.pi / n_phi)
    X, R, P = np.meshgrid(x, rr, ph, indexing="ij")
    W = wx[:, None, None] * wr[None, :, None] * wp[None, None, :]
    pts = np.stack([X, R * np.cos(P), R * np.sin(P)], axis=-1).reshape(-1, 3)
    dm = (m / (np.pi * r**2 * height)) * W.reshape(-1)
    return pts, dm


def test_cylinder_quadrature_sanity():
    m, r, height = 700.0, 0.9, 1.4
    pts, dm = _cylinder_quadrature(m, r, height)
    j = np.einsum("n,nij->ij", dm, np.eye(3)[None] * np.sum(pts**2, 1)[:, None, None] - pts[:, :, None] * pts[:, None, :])
    # quadrature exact for the degree-2 moments: round-off, 1e-13
    np.testing.assert_allclose(j, np.asarray(hub.inertia_body(m, r, height)), rtol=1e-13, atol=1e-13 * m)
    assert abs(dm.sum() - m) < 1e-13 * m


def _closed_form_torque(big_r, a, jb, mu):
    """The gravity-gradient torque (13), ``3 mu / R^3  Rhat x (J Rhat)``, with ``J = A jb A^T``."""
    rh = unit(big_r)
    return 3 * mu / np.linalg.norm(big_r) ** 3 * np.cross(rh, a @ np.asarray(jb) @ a.T @ rh)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_tidal_load_gives_the_hub_its_gravity_gradient_torque(seed):
    """The hub's share of the tidal load ``M (G q)`` (docs/model.md section 5), solved with
    the hub constraints, turns the hub as the point-mass sum of a uniform cylinder's gravity does.
    """
    rng = np.random.default_rng(700 + seed)
    q, _, a, _, _, m, r, height, d = _rigid_hub(rng)
    q[:, :2] -= q[:, :1]  # the CM at the reference point, where G is taken
    mu = 1.0
    big_r = 1e4 * unit(rng.normal(size=3))
    g = np.asarray(environment.tidal_tensor(jnp.asarray(big_r), mu))
    mass = np.asarray(hub.mass_matrix(m, r, height, d))
    f = ((g @ q) @ mass).T.reshape(12)  # index 3 a + i, as the Jacobian's columns
    jac = np.asarray(hub.constraint_jacobian(jnp.asarray(q))).reshape(6, 12)
    kkt = np.block([[np.kron(mass, np.eye(3)), jac.T], [jac, np.zeros((6, 6))]])
    qdd = np.linalg.solve(kkt, np.concatenate([f, np.zeros(6)]))[:12].reshape(4, 3).T  # at rest: no curvature
    jb = hub.inertia_body(m, r, height)
    torque = a @ np.asarray(jb) @ a.T @ np.asarray(hub.angular_acceleration(jnp.asarray(q), jnp.asarray(qdd), d))
    pts, dm = _cylinder_quadrature(m, r, height)
    rho = pts @ a.T  # inertial offsets from the CM
    y = big_r[None, :] + rho
    g_pts = -mu * y / np.linalg.norm(y, axis=1)[:, None] ** 3
    torque_ref = np.sum(dm[:, None] * np.cross(rho, g_pts), axis=0)
    # the quadrupole (tidal) field's truncation is O((r/|R|)^2) = 1e-8 relative
    # (the octupole vanishes by the cylinder's central symmetry); the naive
    # point-mass sum cancels its monopole part, ~|R|/r eps_64 = 2e-12: tol 1e-6
    assert np.linalg.norm(torque - torque_ref) < 1e-6 * np.linalg.norm(torque_ref)
    # against the closed form: an 18 x 18 KKT solve of condition ~1e4, round-off: 1e-10
    closed = _closed_form_torque(big_r, a, jb, mu)
    assert np.linalg.norm(torque - closed) < 1e-10 * np.linalg.norm(closed)
    # the CM, at the reference point, does not accelerate (G 0 = 0); the scale is the
    # torque's point acceleration |tau| / (m r), round-off 1e-10 of it
    assert np.linalg.norm(qdd[:, 0]) < 1e-10 * np.linalg.norm(closed) / (m * r)


@pytest.mark.parametrize("seed", [0, 1])
def test_gravity_gradient_potential_matches_point_mass_sum(seed):
    """Potential of the gravity gradient = -mu sum dm (1/|R+rho| - 1/|R|)."""
    rng = np.random.default_rng(750 + seed)
    m, r, height, mu = 1000.0, 1.0, 1.0, 1.0
    a = random_orthogonal(rng)
    big_r = 1e4 * unit(rng.normal(size=3))
    pts, dm = _cylinder_quadrature(m, r, height)
    rho = pts @ a.T
    y = big_r[None, :] + rho
    ny, nr = np.linalg.norm(y, axis=1), np.linalg.norm(big_r)
    # 1/|y| - 1/|R| without cancellation
    inv_diff = -(2 * rho @ big_r + np.sum(rho**2, 1)) / ((nr + ny) * nr * ny)
    pot_ref = -mu * np.sum(dm * inv_diff)
    got = float(hub.gravity_gradient_potential(jnp.asarray(big_r), jnp.asarray(a), hub.inertia_body(m, r, height), mu))
    # the monopole cancels exactly (sum dm rho = 0), the dipole term -mu R.rho/R^3
    # sums to round-off ~ eps |R|/r = 2e-12 relative; truncation O((r/R)^2): tol 1e-6
    assert abs(got - pot_ref) < 1e-6 * abs(pot_ref)


def test_gravity_gradient_potential_generates_torque():
    """tau . dtheta = -dV for a virtual rotation A -> (I + skew(dtheta)) A."""
    rng = np.random.default_rng(760)
    m, r, height, mu = 1000.0, 1.0, 1.0, 1.0
    a = jnp.asarray(random_orthogonal(rng))
    big_r = jnp.asarray(1e4 * unit(rng.normal(size=3)))
    jb = hub.inertia_body(m, r, height)

    def pot(dth):
        # (I + skew(dth)) A has the same first derivative at dth = 0 as expm(skew(dth)) A
        w = jnp.array([[0.0, -dth[2], dth[1]], [dth[2], 0.0, -dth[0]], [-dth[1], dth[0], 0.0]])
        return hub.gravity_gradient_potential(big_r, (jnp.eye(3) + w) @ a, jb, mu)

    tau_from_pot = -np.asarray(jax.grad(pot)(jnp.zeros(3)))
    tau = _closed_form_torque(np.asarray(big_r), np.asarray(a), jb, mu)
    # both are O(1) float64 expressions of the same quantities: 1e-10 relative
    assert np.linalg.norm(tau_from_pot - tau) < 1e-10 * np.linalg.norm(tau)


# --------------------------------------------------------------------------
# 3. Euler's equations
# --------------------------------------------------------------------------


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_hub_only_lagrange_solve_gives_euler_equations(seed):
    rng = np.random.default_rng(800 + seed)
    q, qd, a, v, w, m, r, height, d = _rigid_hub(rng)
    tau = rng.normal(size=3) * 50.0
    mm = np.kron(np.asarray(hub.mass_matrix(m, r, height, d)), np.eye(3))  # index 3 a + i
    jac = np.asarray(hub.constraint_jacobian(jnp.asarray(q))).reshape(6, 12)
    curv = np.asarray(hub.constraint_curvature(jnp.asarray(qd)))
    f = np.asarray(hub.torque_force(jnp.asarray(tau), jnp.asarray(q))).T.reshape(12)
    kkt = np.block([[mm, jac.T], [jac, np.zeros((6, 6))]])
    sol = np.linalg.solve(kkt, np.concatenate([f, -curv]))
    qdd = sol[:12].reshape(4, 3).T
    wd = np.asarray(hub.angular_acceleration(jnp.asarray(q), jnp.asarray(qdd), d))
    jin = a @ np.asarray(hub.inertia_body(m, r, height)) @ a.T
    lhs = jin @ wd + np.cross(w, jin @ w)
    # an 18x18 KKT solve with condition ~1e4 on O(m) entries: round-off
    # ~1e-12 relative to the largest term; tolerance 1e-10
    scale = max(np.linalg.norm(tau), np.linalg.norm(np.cross(w, jin @ w)))
    assert np.linalg.norm(lhs - tau) < 1e-10 * scale
    # the CM does not accelerate under a pure torque
    assert np.linalg.norm(qdd[:, 0]) < 1e-10 * scale / m


_NEAR_FREE = Structure(count=3, main_elements=1, aux=False, control_mode="hub")


def _near_free_hub_system(gain):
    p = Params(
        gravity=0.0, thrust=0.0, spin_rate=0.3, main_length=1.0, main_linear_density=1e-9,
        remote_unit_mass=1e-9, main_youngs_modulus=1e-6, gain_hub=gain, max_torque=1e3,
        desired_spin_rate=2.0,
    )
    return _assemble(_NEAR_FREE, p)


@pytest.mark.parametrize("gain", [0.0, 40.0])  # torque-free, and a hub control torque about Xb
@pytest.mark.parametrize("seed", [0, 1])
def test_full_dynamics_hub_obeys_euler(gain, seed):
    sysm = _near_free_hub_system(gain)
    rng = np.random.default_rng(900 + seed)
    q = initial.unstretched(sysm).q
    w = jnp.asarray(rng.normal(size=3))
    qd = initial.rigid_velocity(q, w)
    ev = _evaluate(0.0, dynamics.State(q, qd), sysm)
    d = sysm.d
    w_got = np.asarray(hub.angular_velocity(ev.hub, ev.hub_rate, d))
    np.testing.assert_allclose(w_got, np.asarray(w), rtol=1e-13, atol=1e-14)
    wd = np.asarray(hub.angular_acceleration(ev.hub, ev.accel[:, :4], d))
    a = np.asarray(hub.frame(ev.hub, d))
    jin = a @ np.asarray(sysm.inertia_b) @ a.T
    tau = np.asarray(ev.control_torque)
    if gain > 0:
        assert np.linalg.norm(tau) > 1.0  # the check is not vacuous
    else:
        assert np.all(tau == 0.0)
    lhs = jin @ wd + np.cross(np.asarray(w), jin @ np.asarray(w))
    # Tethers: 1e-9 kg each at ~1-2 m from the hub CM, i.e. ~1e-9 kg m^2
    # against J ~ 300 kg m^2 (~1e-11 relative), elastic forces ~EA eps_64 ~1e-30 N:
    # tolerance 1e-9 of the largest Euler term
    scale = max(np.linalg.norm(tau), np.linalg.norm(np.cross(np.asarray(w), jin @ np.asarray(w))))
    assert np.linalg.norm(lhs - tau) < 1e-9 * scale
    # hub CM stays unaccelerated
    assert np.linalg.norm(np.asarray(ev.accel[:, 0])) < 1e-9 * scale / float(sysm.params.hub_mass)


# --------------------------------------------------------------------------
# 4. environment
# --------------------------------------------------------------------------


def _thrust_ref(v_perp, n, te, voltage, rw, k):
    """Eq. (28) written out literally with numpy."""
    r0 = 2.0 * np.sqrt(VACUUM_PERMITTIVITY * te / (n * ELEMENTARY_CHARGE))
    vp = np.linalg.norm(v_perp)
    expo = PROTON_MASS * vp**2 / (ELEMENTARY_CHARGE * voltage) * np.log(r0 / rw)
    return k * PROTON_MASS * n * r0 * vp * v_perp / np.sqrt(np.exp(expo) - 1.0)




def _thrust(tangent, wind, n=7.3e6, te=12.0, voltage=20e3, k=11.74):
    return environment.thrust_per_length(jnp.asarray(tangent), jnp.asarray(wind), n, te, voltage, 3.69e-5, k)


def test_thrust_at_1au():
    pos = jnp.array([AU, 0.0, 0.0])
    n, te = environment.plasma_at(pos, 7.3e6, 12.0, 0.0)
    # at exactly 1 au: n = n_1au, T = T_1au (1e-14: AU / |pos| = 1 up to rounding)
    assert abs(float(n) - 7.3e6) < 1e-14 * 7.3e6 and abs(float(te) - 12.0) < 1e-14 * 12.0
    wind = 4e5 * unit(np.asarray(pos))
    f = np.asarray(_thrust([0.0, 1.0, 0.0], wind, float(n), float(te)))
    # docs/model.md section 5: ~3.09e-7 N/m; tolerance 0.5% as docs/model.md quotes 3 digits
    assert abs(np.linalg.norm(f) - 3.09e-7) < 0.005 * 3.09e-7
    # along v_perp (= the wind here), exactly no other component
    assert f[0] > 0 and f[1] == 0.0 and f[2] == 0.0


@pytest.mark.parametrize("angle", [0.05, 0.4, 1.0, np.pi / 2])
def test_thrust_matches_literal_formula(angle):
    rng = np.random.default_rng(11)
    wind = 4e5 * unit(rng.normal(size=3))
    perp = unit(np.cross(wind, rng.normal(size=3)))
    tangent = np.cos(angle) * unit(wind) + np.sin(angle) * perp
    v_perp = wind - (wind @ tangent) * tangent
    f = np.asarray(_thrust(tangent, wind))
    ref = _thrust_ref(v_perp, 7.3e6, 12.0, 20e3, 3.69e-5, 11.74)
    # exp(x) - 1 vs expm1(x) with x = O(1e-1..1): round-off of the literal
    # form ~eps/x; O(10) float64 ops: tolerance 1e-12 relative
    assert np.linalg.norm(f - ref) < 1e-12 * np.linalg.norm(ref)


def test_thrust_zero_at_zero_voltage():
    tangent, wind = np.array([0.0, 1.0, 0.0]), np.array([4e5, 0.0, 0.0])
    f = np.asarray(_thrust(tangent, wind, voltage=0.0))
    assert np.all(f == 0.0)  # exact: switched off with where
    g = np.asarray(jax.jacfwd(lambda t: _thrust(t, wind, voltage=0.0))(jnp.asarray(tangent)))
    assert np.all(np.isfinite(g))


@pytest.mark.parametrize("voltage", [1.0, 20.0])
def test_thrust_gradient_finite_at_low_voltage(voltage):
    """At a few volts a v_perp^2 ~ 1e3..1e4: expm1 overflows to inf, the thrust
    underflows to 0 (correct), and its derivative must stay finite (0), not NaN."""
    tangent, wind = np.array([0.0, 1.0, 0.0]), np.array([4e5, 0.0, 0.0])
    f = np.asarray(_thrust(tangent, wind, voltage=voltage))
    assert np.all(np.isfinite(f)) and np.linalg.norm(f) < 1e-100
    g = np.asarray(jax.jacfwd(lambda t: _thrust(t, wind, voltage=voltage))(jnp.asarray(tangent)))
    assert np.all(np.isfinite(g))
    gv = float(jax.grad(lambda v: _thrust(tangent, wind, voltage=v)[0])(voltage))
    assert np.isfinite(gv)


def test_thrust_linear_in_coefficient():
    tangent, wind = unit(np.array([0.2, 1.0, -0.3])), np.array([4e5, 0.0, 0.0])
    f1 = np.asarray(_thrust(tangent, wind, k=3.09))
    f2 = np.asarray(_thrust(tangent, wind, k=2 * 3.09))
    f3 = np.asarray(_thrust(tangent, wind, k=11.74))
    # a single multiplication by k: 1e-15 relative
    assert np.linalg.norm(f2 - 2 * f1) < 1e-15 * np.linalg.norm(f2)
    assert np.linalg.norm(f3 - f1 * 11.74 / 3.09) < 1e-14 * np.linalg.norm(f3)


def test_thrust_vanishes_smoothly_as_v_perp_to_zero():
    wind = np.array([4e5, 0.0, 0.0])
    perp = np.array([0.0, 0.6, 0.8])
    # slope f / v_perp as v_perp -> 0: K m_p n r0 / sqrt(a)
    r0 = 2.0 * np.sqrt(VACUUM_PERMITTIVITY * 12.0 / (7.3e6 * ELEMENTARY_CHARGE))
    a = PROTON_MASS * np.log(r0 / 3.69e-5) / (ELEMENTARY_CHARGE * 20e3)
    slope0 = 11.74 * PROTON_MASS * 7.3e6 * r0 / np.sqrt(a)
    norms = []
    # angles straddle the series switch at a v_perp^2 = 1e-12 (angle ~ 1.5e-8)
    for th in np.concatenate([np.logspace(-3, -12, 19), [1.6e-8, 1.4e-8]]):
        tangent = np.cos(th) * unit(wind) + np.sin(th) * perp
        v_perp = wind - (wind @ tangent) * tangent
        vp = np.linalg.norm(v_perp)
        f = np.asarray(_thrust(tangent, wind))
        assert np.all(np.isfinite(f))
        norms.append(np.linalg.norm(f))
        # f = slope(v) v with slope(v)/slope0 = sqrt(x / expm1(x)) = 1 - x/4 + ...:
        # compare with the 2-term series, error O(x^2) <= 1e-5 at th = 1e-3
        x = a * vp**2
        assert abs(np.linalg.norm(f) / (slope0 * vp) - (1 - x / 4)) < 1e-12 + x**2
    assert all(n1 > n2 for n1, n2 in zip(norms[:-3], norms[1:-2]))  # monotone -> 0
    # exactly parallel: zero, and finite gradient w.r.t. the tangent
    tan0 = jnp.asarray(unit(wind))
    assert np.all(np.asarray(_thrust(tan0, wind)) == 0.0)
    jac = lambda t: np.asarray(jax.jacfwd(lambda tt: _thrust(tt, wind))(jnp.asarray(t)))
    j0 = jac(tan0)
    assert np.all(np.isfinite(j0)) and np.abs(j0).max() > 0
    # and the Jacobian is continuous there: at th = 1e-9 it differs by O(th)
    j1 = jac(np.cos(1e-9) * unit(wind) + np.sin(1e-9) * perp)
    assert np.abs(j1 - j0).max() < 1e-6 * np.abs(j0).max()


getcontext().prec = 60


def _decimal_relative_gravity(ref, x, mu):
    """g(ref + x) - g(ref) in 60-digit decimal arithmetic, exact float inputs."""
    R = [Decimal(float(c)) for c in ref]
    X = [Decimal(float(c)) for c in x]
    M = Decimal(float(mu))
    Y = [a + b for a, b in zip(R, X)]
    nr = sum(c * c for c in R).sqrt()
    ny = sum(c * c for c in Y).sqrt()
    out = [-M * yc / ny**3 + M * rc / nr**3 for yc, rc in zip(Y, R)]
    return np.array([float(c) for c in out]), float(-M / ny + M / nr)


@pytest.mark.parametrize("scale", [1.0, 1e3, 1e5, 1e7])
@pytest.mark.parametrize("seed", [0, 1])
def test_tidal_field_matches_exact_gravity_difference(scale, seed):
    """``G x`` (what the model applies) against ``g(ref + x) - g(ref)`` in 60 digits, and the exact potential."""
    rng = np.random.default_rng(1000 + seed)
    ref = AU * unit(rng.normal(size=3))
    x = scale * unit(rng.normal(size=3))
    g = np.asarray(environment.tidal_tensor(jnp.asarray(ref), MU_SUN)) @ x
    g_ref, phi_ref = _decimal_relative_gravity(ref, x, MU_SUN)
    # the neglected second-order term is at most 3 mu |x|^2 / R^4 (x along R; 3e-17 m/s^2
    # at 10 km), and the product itself is round-off, 1e-14 of |g|
    bound = 3 * MU_SUN * scale**2 / AU**4 * (1 + 3 * scale / AU) + 1e-14 * np.linalg.norm(g_ref)
    assert np.linalg.norm(g - g_ref) < bound
    # and the bound is not loose by more than 10x at the larger scales (the term is there)
    if scale >= 1e5:
        assert np.linalg.norm(g - g_ref) > 0.1 * MU_SUN * scale**2 / AU**4
    phi = float(environment.relative_potential(jnp.asarray(ref), jnp.asarray(x), MU_SUN))
    # cancellation-free float64 formula, ~10 ops: 1e-12
    assert abs(phi - phi_ref) < 1e-12 * abs(phi_ref)


def test_relative_potential_gradient_is_minus_full_gravity():
    """grad_x [phi(ref + x) - phi(ref)] = -g(ref + x).

    Note: the gradient of the *relative* potential is minus the *full* gravity
    at ref + x, not minus the gravity relative to the reference (which lacks the constant g(ref)).
    """
    rng = np.random.default_rng(1200)
    for x_scale in (1.0, 1e4):
        ref = AU * unit(rng.normal(size=3))
        x = x_scale * unit(rng.normal(size=3))
        grad = np.asarray(jax.grad(lambda y: environment.relative_potential(jnp.asarray(ref), y, MU_SUN))(jnp.asarray(x)))
        y = ref + x
        full = -MU_SUN * y / np.linalg.norm(y) ** 3
        # no cancellation in the full gravity, O(10) float64 ops: 1e-12
        assert np.linalg.norm(grad + full) < 1e-12 * np.linalg.norm(full)
    assert float(environment.relative_potential(jnp.asarray(ref), jnp.zeros(3), MU_SUN)) == 0.0


# --------------------------------------------------------------------------
# 5. assembly
# --------------------------------------------------------------------------


@jax.jit
def _mass_action_eye(sysm):
    """The raw element-by-element assembly ``M @ I`` (before symmetrisation)."""
    return mass_ops.mass_action(jnp.eye(sysm.structure.n_points), sysm.mass_parts())


@pytest.fixture(scope="module")
def assembled():
    s = Structure(count=4, main_elements=3, aux_elements=2)
    p = Params()
    return s, p, _assemble(s, p)


def test_assembled_mass_matrix_spd(assembled):
    s, p, sysm = assembled
    mass = dense_mass(sysm)
    mass = 0.5 * (mass + mass.T)
    n = s.n_points
    assert mass.shape == (n, n)
    # the raw element-by-element assembly (before symmetrisation) is symmetric:
    # each off-diagonal entry is the same element product, 1e-14 of its scale
    raw = np.asarray(_mass_action_eye(sysm))
    assert np.abs(raw - raw.T).max() < 1e-14 * np.abs(raw).max()
    np.testing.assert_allclose(mass, raw, rtol=0, atol=1e-14 * np.abs(raw).max())
    ev = np.linalg.eigvalsh(mass)
    # smallest node mass ~rho l0 / 6 ~ 6e-3 kg >> round-off 1e-16 * 1e3 kg
    assert ev.min() > 1e-3
    # the hub rows (hub_rows, no longer stored) are those of the inverse (condition ~1e6: 1e-9)
    np.testing.assert_allclose(np.asarray(mass_ops.hub_rows(sysm)) @ mass, np.eye(n)[:4], atol=1e-9)


@pytest.mark.parametrize(
    "structure",
    [Structure(count=4, main_elements=3, aux_elements=2), Structure(count=3, main_elements=1, aux_elements=1),
     Structure(count=5, main_elements=6, aux=False), Structure(count=4, main_elements=4, aux_elements=3,
     main_lumped=True, aux_lumped=True), Structure(count=6, main_elements=2, aux_elements=4, main_lumped=True),
     Structure(count=3, main_elements=5, aux=False, main_lumped=True)],
)
def test_mass_solve_matches_dense(structure):
    """The mass solve equals the dense solve (condition ~1e6: 1e-9 relative); on the lumped sails it
    takes the hub block and the diagonal only (``mass.block_diagonal``), so the dense ``M`` must
    have nothing outside them."""
    sysm = _assemble(structure, Params())
    mass = dense_mass(sysm)
    f = np.random.default_rng(0).normal(size=(3, structure.n_points))
    x = np.asarray(mass_ops.mass_solve(sysm, jnp.asarray(f)))
    expected = np.linalg.solve(mass, f.T).T
    np.testing.assert_allclose(x, expected, rtol=0, atol=1e-9 * np.abs(expected).max())


def test_assembled_total_mass(assembled):
    s, p, sysm = assembled
    expected = float(
        p.hub_mass + s.count * (p.main_linear_density * p.main_length + p.remote_unit_mass)
        + s.aux_count * p.aux_linear_density * p.aux_length
    )
    pos = np.array([k for k in range(s.n_points) if k not in (2, 3)])
    moments = np.asarray(sysm.first_moments)
    # sum of O(10) positive terms of mixed size: 1e-13 relative
    assert abs(moments[pos].sum() - expected) < 1e-13 * expected
    # independent route: a rigid translation c has kinetic energy 1/2 M_tot |c|^2,
    # i.e. the position-coordinate block of the mass matrix sums to M_tot
    mass = dense_mass(sysm)
    assert abs(mass[np.ix_(pos, pos)].sum() - expected) < 1e-12 * expected
    # the first moments are the row sums of that block (CM of a translated system)
    np.testing.assert_allclose(mass[:, pos].sum(axis=1), moments, rtol=0, atol=1e-12 * expected)


@pytest.mark.parametrize(
    "structure",
    [Structure(count=4, main_elements=3, aux_elements=2), Structure(count=3, main_elements=2, aux=False),
     Structure(count=5, main_elements=1, aux_elements=3)],
)
def test_scatter_is_transpose_of_nodes(structure):
    s = structure
    p = Params(spin_plane_offset=0.3)
    coeffs = system.anchor_coefficients(p, s, p.hub_height)
    rng = np.random.default_rng(1300)
    k = 3
    q = jnp.asarray(rng.normal(size=(k, s.n_points)))
    ph, main, aux = _nodes(q, s, coeffs)
    f_hub = jnp.asarray(rng.normal(size=ph.shape))
    f_main = jnp.asarray(rng.normal(size=main.shape))
    f_aux = jnp.asarray(rng.normal(size=aux.shape))
    gen = _scatter(f_hub, f_main, f_aux, s, coeffs)
    assert gen.shape == q.shape
    lhs = float(jnp.sum(gen * q))
    rhs = float(jnp.sum(f_hub * ph) + jnp.sum(f_main * main) + jnp.sum(f_aux * aux))
    # sums of ~100 O(1) products: round-off ~1e-14 absolute
    assert abs(lhs - rhs) < 1e-12 * (1.0 + abs(rhs))
    # the map is not trivially zero
    assert abs(rhs) > 1e-3


# --------------------------------------------------------------------------
# 6. batching and precision of the kernels as the assembly uses them
# --------------------------------------------------------------------------


def test_kernels_broadcast_over_tethers_and_elements():
    """Kernels on (3, t, e) arrays equal the same kernels applied element by element."""
    rng = np.random.default_rng(1400)
    t, e = 2, 3
    l0 = rng.uniform(0.5, 2.0, size=(t, e))
    eps = rng.uniform(-0.05, 0.05, size=(t, e))
    xa = rng.normal(size=(3, t, e))
    dirs = rng.normal(size=(3, t, e))
    xb = xa + dirs / np.linalg.norm(dirs, axis=0) * l0 * np.sqrt(1 + 2 * eps)
    va, vb = rng.normal(size=(3, t, e)), rng.normal(size=(3, t, e))
    args = lambda sl: tuple(jnp.asarray(a[sl]) for a in (xa, xb, va, vb))
    for sw in (None, 1e-3):
        fa, fb = tether.internal_forces(*args((slice(None),)), jnp.asarray(l0), EA, 0.1, sw)
        ten = tether.tension(*args((slice(None),)), jnp.asarray(l0), EA, 0.1, sw)
        for i in range(t):
            for j in range(e):
                ga, gb = tether.internal_forces(*args((slice(None), i, j)), l0[i, j], EA, 0.1, sw)
                # identical arithmetic, different layout: 1e-14 relative
                np.testing.assert_allclose(np.asarray(fb[:, i, j]), np.asarray(gb), rtol=1e-14, atol=1e-300)
                np.testing.assert_allclose(np.asarray(fa[:, i, j]), np.asarray(ga), rtol=1e-14, atol=1e-300)
                tij = tether.tension(*args((slice(None), i, j)), l0[i, j], EA, 0.1, sw)
                np.testing.assert_allclose(float(ten[i, j]), float(tij), rtol=1e-14, atol=1e-300)
    ref = jnp.asarray(AU * unit(rng.normal(size=3)))
    x = jnp.asarray(1e3 * rng.normal(size=(3, t, e)))
    phi = environment.relative_potential(ref, x, MU_SUN)
    wind = jnp.asarray(4e5 * unit(rng.normal(size=3)))
    tang = jnp.asarray(dirs / np.linalg.norm(dirs, axis=0))
    f = environment.thrust_per_length(tang, wind[:, None, None], 7.3e6, 12.0, 20e3, 3.69e-5, 11.74)
    for i in range(t):
        for j in range(e):
            np.testing.assert_allclose(float(phi[i, j]), float(environment.relative_potential(ref, x[:, i, j], MU_SUN)), rtol=1e-14)
            np.testing.assert_allclose(np.asarray(f[:, i, j]), np.asarray(_thrust(tang[:, i, j], wind)), rtol=1e-14, atol=1e-300)


def test_kernels_are_float64_without_prior_x64():
    """Importing an esail_jax kernel in a fresh process (x64 not enabled beforehand) turns
    float64 on (esail_jax._runtime.precision), so a kernel called with Python floats returns float64."""
    code = (
        "import jax\n"
        "from esail_jax._model import tether\n"
        "print(tether.mass_matrix(1.0, 2.0, False).dtype, jax.config.jax_enable_x64)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True)
    dtype, x64 = out.stdout.split()
    assert (dtype, x64) == ("float64", "True")
