"""The central spacecraft (hub) in natural coordinates (docs/model.md section 2).

Hub coordinates are four "points" stored as columns of a ``(3, 4)`` array
``p = [p_i, p_j, u, v]``: the CM ``p_i``, a second axis point
``p_j = p_i + d e_x``, and the unit vectors ``u``, ``v`` along ``Yb``, ``Zb``.
A body point ``(x, y, z)`` sits at ``p @ natural_coefficients(x, y, z, d)``.
We take ``d = H`` (the hub height), the choice that makes the paper's mass
matrix (7) exact; the constraints use the same ``d``.
"""

import jax.numpy as jnp

from .._runtime import precision  # noqa: F401  (float64 on)


def natural_coefficients(x, y, z, d):
    """Coefficients ``c = [1 - x/d, x/d, y, z]`` (4,) of body point (x, y, z) m."""
    c1 = x / d
    return jnp.stack([1.0 - c1, c1, y * jnp.ones_like(c1), z * jnp.ones_like(c1)])


def mass_matrix(mass, radius, height, d):
    """Scalar NCF mass matrix (4, 4) of a solid cylinder, CM at ``p_i`` (kg, kg m^2).

    The full 12x12 matrix is ``kron(M, I3)``.
    """
    a = height**2 / (12.0 * d**2)
    q = radius**2 / 4.0
    z = jnp.zeros_like(a)
    return mass * jnp.array(
        [[1.0 + a, -a, z, z], [-a, a, z, z], [z, z, q, z], [z, z, z, q]]
    )


def inertia_body(mass, radius, height):
    """Cylinder inertia about its CM in body axes (3, 3), kg m^2; Xb = symmetry axis."""
    jt = mass * (3.0 * radius**2 + height**2) / 12.0
    return jnp.diag(jnp.stack([mass * radius**2 / 2.0, jt, jt]))


def frame(p, d):
    """Rotation body->inertial ``A = [e_x, u, v]`` (3, 3) from hub points ``p`` (3, 4)."""
    return jnp.stack([(p[:, 1] - p[:, 0]) / d, p[:, 2], p[:, 3]], axis=1)


def _pair_products(e, u, v):
    """``[e.e, u.u, v.v, e.u, e.v, u.v]`` (6,) of three vectors (3,), in one reduction."""
    return jnp.sum(jnp.stack([e, u, v, e, e, u]) * jnp.stack([e, u, v, u, v, v]), axis=1)


def constraints(p, d):
    """The six rigid-body constraints (21) (6,), zero on a rigid hub."""
    return _pair_products(p[:, 1] - p[:, 0], p[:, 2], p[:, 3]) - jnp.stack([d**2, 1.0, 1.0, 0.0, 0.0, 0.0])


def constraint_jacobian(p):
    """Jacobian of :func:`constraints` w.r.t. the 12 hub coordinates, (6, 4, 3).

    Entry ``[k, a, :]`` is ``d Phi_k / d p[:, a]``.
    """
    e = p[:, 1] - p[:, 0]
    u, v = p[:, 2], p[:, 3]
    z = jnp.zeros(3)
    rows = [
        [-2 * e, 2 * e, z, z],
        [z, z, 2 * u, z],
        [z, z, z, 2 * v],
        [-u, u, e, z],
        [-v, v, z, e],
        [z, z, v, u],
    ]
    return jnp.stack([jnp.stack(r) for r in rows])


def jacobian_action(jac, x):
    """``Phi_q x`` (6,) for hub columns ``x`` (3, 4) and the Jacobian ``jac`` (6, 4, 3)."""
    return jnp.sum(jac * x.T[None], axis=(1, 2))


def jacobian_transpose_action(jac, lam):
    """``Phi_q^T lam`` as hub columns (3, 4) for multipliers ``lam`` (6,)."""
    return jnp.sum(jac * lam[:, None, None], axis=0).T


def constraint_schur(jac, minv_hub):
    """Schur complement ``Phi_q M^-1 Phi_q^T`` (6, 6) from the hub block ``minv_hub`` (4, 4) of ``M^-1``."""
    mj = jnp.sum(minv_hub[None, :, :, None] * jac[:, None, :, :], axis=2)  # (6, 4, 3)
    return jnp.sum(jac[:, None] * mj[None], axis=(2, 3))


def schur_solve(schur, rhs):
    """``schur^-1 rhs`` (6,) for the Schur complement (6, 6) of :func:`constraint_schur`.

    Gauss-Jordan elimination without pivoting, which is stable for a
    symmetric positive definite matrix: six broadcast row operations, which
    XLA:CPU runs in a fraction of the time of LAPACK's LU and its two
    triangular solves (~1 us of a ~15 us right-hand side, docs/performance.md).
    """
    aug = jnp.concatenate([schur, rhs[:, None]], axis=1)
    for k in range(schur.shape[0]):
        row = aug[k] / aug[k, k]
        aug = (aug - aug[:, k : k + 1] * row[None, :]).at[k].set(row)
    return aug[:, -1]


def constraint_rate(p, pd):
    """``Phi_q p'`` (6,): the velocity-level constraint residual."""
    return jacobian_action(constraint_jacobian(p), pd)


def constraint_curvature(pd):
    """``(d/dt Phi_q) p'`` (6,): the velocity-squared terms of the acceleration constraint."""
    return 2.0 * _pair_products(pd[:, 1] - pd[:, 0], pd[:, 2], pd[:, 3])


def angular_velocity(p, pd, d):
    """Inertial angular velocity (3,) rad/s, ``w = 1/2 sum_k e_k x de_k/dt`` (18)."""
    a = frame(p, d)
    ad = frame(pd, d)
    return 0.5 * jnp.sum(jnp.cross(a.T, ad.T), axis=0)


def angular_acceleration(p, pdd, d):
    """Inertial angular acceleration (3,) rad/s^2, ``1/2 sum_k e_k x d2e_k/dt2`` (19)."""
    return angular_velocity(p, pdd, d)


def torque_force(tau, p):
    """Generalized force (3, 4) of a torque ``tau`` (3,) N m on the hub, (14)-(16).

    ``f1 = tau_perp_u x u`` on ``u`` and ``f2 = tau_par_u x v`` on ``v``; exact
    by virtual work for a rigid hub, signs kept.
    """
    u, v = p[:, 2], p[:, 3]
    tau_par = (tau @ u) * u
    tau_perp = tau - tau_par
    z = jnp.zeros(3)
    return jnp.stack([z, z, jnp.cross(tau_perp, u), jnp.cross(tau_par, v)], axis=1)


def gravity_gradient_potential(r_sun, a, inertia_b, mu):
    """Potential (J) of the gravity-gradient torque (MacCullagh): ``-mu/(2R^3) (tr J - 3 R^T J R / R^2)``."""
    j = a @ inertia_b @ a.T
    r2 = r_sun @ r_sun
    return -mu / (2.0 * r2 * jnp.sqrt(r2)) * (jnp.trace(j) - 3.0 * (r_sun @ j @ r_sun) / r2)
