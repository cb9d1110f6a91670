"""Nodal-position finite elements of a tether (docs/model.md section 3).

Every function here is the kernel of ONE two-node rod element: node
positions ``xa, xb`` (3,) m, velocities ``va, vb`` (3,) m/s, unstretched
length ``l0`` m, axial stiffness ``ea = E A`` N, linear density ``rho``
kg/m. They are written with the xyz axis first and reduce only over it, so
the same code is lifted over (tethers, elements) by broadcasting arrays
shaped (3, t, e) -- the vectorisation ``jax.vmap`` would produce, without
its batched dot products, which are slow on XLA:CPU.
"""

import jax.numpy as jnp

from .._runtime import precision  # noqa: F401  (float64 on)


def _dot(a, b):
    """Dot product over the leading (xyz) axis."""
    return jnp.sum(a * b, axis=0)


def length(d):
    """``|d|`` over the leading (xyz) axis, with a finite derivative (zero) where ``d = 0``.

    A deploying sail's reeled elements have both nodes at the anchor; a plain
    ``sqrt`` there has an infinite slope, and its ``0 * inf`` would make every
    derivative of the run NaN.
    """
    n2 = _dot(d, d)
    return jnp.sqrt(jnp.where(n2 > 0, n2, 1.0)) * (n2 > 0)


def mass_matrix(rho, l0, lumped):
    """Scalar element mass matrix (2, 2) kg; the full one is ``kron(M, I3)``.

    Consistent ``rho l0 / 6 [[2, 1], [1, 2]]`` unless ``lumped`` (a Python
    bool), then ``rho l0 / 2 I``.
    """
    if lumped:
        return rho * l0 / 2.0 * jnp.eye(2)
    return rho * l0 / 6.0 * jnp.array([[2.0, 1.0], [1.0, 2.0]])


def strain(xa, xb, l0):
    """Green-Lagrange strain ``(|xb - xa|^2 - l0^2) / (2 l0^2)`` (dimensionless)."""
    d = xb - xa
    return (_dot(d, d) - l0**2) / (2.0 * l0**2)


def strain_rate(xa, xb, va, vb, l0):
    """Time derivative of :func:`strain` (1/s)."""
    return _dot(xb - xa, vb - va) / l0**2


def tension_only(eps, smooth_width):
    """Strain carried in tension (dimensionless): ``max(eps, 0)``, or a smooth ramp.

    ``smooth_width`` is ``None`` (hard switch, the default for forward runs) or
    a strain scale ``w``; the smooth ramp ``(eps + sqrt(eps^2 + w^2)) / 2`` is
    infinitely differentiable for gradients, has the exact potential
    :func:`strain_energy`, and differs from the hard switch by at most ``w / 2``.
    """
    if smooth_width is None:
        return jnp.maximum(eps, 0.0)
    return 0.5 * (eps + jnp.sqrt(eps**2 + smooth_width**2))


def _ramp_integral(eps, w):
    """Antiderivative of the smooth ramp in strain."""
    root = jnp.sqrt(eps**2 + w**2)
    return 0.25 * (eps**2 + eps * root + w**2 * jnp.arcsinh(eps / w))


def axial_force(xa, xb, va, vb, l0, ea, damping, smooth_width=None):
    """Second Piola-Kirchhoff axial force ``N = EA (eps_+ + damping deps/dt)`` (N).

    Damping (Kelvin-Voigt, ``damping`` in s) acts only while the element is taut.
    """
    eps = strain(xa, xb, l0)
    taut = _taut(eps, smooth_width)
    return ea * (tension_only(eps, smooth_width) + damping * taut * strain_rate(xa, xb, va, vb, l0))


def _taut(eps, smooth_width):
    """Slope of :func:`tension_only` in strain: 1 taut, 0 slack (a smooth step for the smooth ramp)."""
    if smooth_width is None:
        return jnp.where(eps > 0.0, 1.0, 0.0)
    return 0.5 * (1.0 + eps / jnp.sqrt(eps**2 + smooth_width**2))


def internal_forces(xa, xb, va, vb, l0, ea, damping, smooth_width=None):
    """Elastic (and damping) forces on the two nodes, ``(fa, fb)`` each (3,) N.

    ``fb = -N (xb - xa) / l0 = -dU/dxb`` for the strain energy
    ``U = 1/2 EA l0 eps_+^2``; ``fa = -fb``.
    """
    n = axial_force(xa, xb, va, vb, l0, ea, damping, smooth_width)
    fb = -n * (xb - xa) / l0
    return -fb, fb


def strain_energy(xa, xb, l0, ea, smooth_width=None):
    """Strain energy (J): ``1/2 EA l0 eps_+^2``, or the smooth ramp's potential.

    The smooth potential is zero at the smallest possible Green strain, -1/2.
    """
    eps = strain(xa, xb, l0)
    if smooth_width is None:
        return 0.5 * ea * l0 * jnp.maximum(eps, 0.0) ** 2
    return ea * l0 * (_ramp_integral(eps, smooth_width) - _ramp_integral(-0.5, smooth_width))


def tension(xa, xb, va, vb, l0, ea, damping, smooth_width=None):
    """Tension magnitude (N): the true force ``N |xb - xa| / l0`` carried by the element."""
    n = axial_force(xa, xb, va, vb, l0, ea, damping, smooth_width)
    return n * length(xb - xa) / l0


def tangent_stiffness(xa, xb, va, vb, l0, ea, damping, shift, smooth_width=None):
    """Symmetric tangent stiffness (3, 3, ...) N/m of the element's internal force, damping folded in.

    ``K = max(N, 0) / l0 I + (1 + shift damping) EA taut / l0^3 d d^T`` for
    ``d = xb - xa``: the geometric and material stiffness ``-dfb/dd`` plus
    ``shift`` (1/s) times the damping matrix ``-dfb/d(vb - va)``. What is left
    out (the damping force's dependence on positions, ~damping |dv| / |d|)
    would make it unsymmetric; the linearly implicit step does not need it.
    The element's 6 x 6 stiffness is ``[[K, -K], [-K, K]]``.
    """
    eps = strain(xa, xb, l0)
    n = axial_force(xa, xb, va, vb, l0, ea, damping, smooth_width)
    d = xb - xa
    material = (1.0 + shift * damping) * ea * _taut(eps, smooth_width) / l0**3
    eye = jnp.eye(3).reshape((3, 3) + (1,) * (d.ndim - 1))
    return jnp.maximum(n, 0.0) / l0 * eye + material * d[:, None] * d[None, :]
