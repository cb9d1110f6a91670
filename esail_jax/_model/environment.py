"""Sun, reference orbit and solar wind (docs/model.md section 5).

Positions in the simulation are stored relative to a reference point moving
on the analytic circular Kepler orbit of the initial CM (or on a straight
line when gravity is off), so that metre-level strains are not lost in the
1 au offset. Gravity then enters as the tidal field of the reference point
(:func:`tidal_tensor`), and the gravitational energy as the difference from
the reference's own potential, evaluated without cancellation.
"""

import jax.numpy as jnp

from .._runtime import precision  # noqa: F401  (float64 on)
from .constants import AU, ELEMENTARY_CHARGE, PROTON_MASS, VACUUM_PERMITTIVITY


def reference_orbit(t, r0, mu, gravity):
    """Reference position and velocity, each (3,), at time ``t`` (s).

    With ``gravity`` true: the circular orbit of radius ``r0`` (m) in the
    ecliptic from ``[r0, 0, 0]`` with velocity ``+Ys``; otherwise the straight
    line with the same initial velocity. ``gravity`` is a 0/1 array.
    """
    v0 = jnp.sqrt(mu / r0)
    wt = jnp.sqrt(mu / r0**3) * t
    zero = 0.0 * t
    on = gravity > 0
    pos = jnp.stack([jnp.where(on, r0 * jnp.cos(wt), r0), jnp.where(on, r0 * jnp.sin(wt), v0 * t), zero])
    vel = jnp.stack([jnp.where(on, -v0 * jnp.sin(wt), zero), jnp.where(on, v0 * jnp.cos(wt), v0), zero])
    return pos, vel


def _dot(a, b):
    """Dot product over the leading (xyz) axis; trailing axes broadcast."""
    return jnp.sum(a * b, axis=0)


def _col(ref, x):
    """``ref`` (3,) shaped to broadcast against ``x`` (3, ...)."""
    return ref.reshape((3,) + (1,) * (x.ndim - 1))


def tidal_tensor(ref, mu):
    """Gravity-gradient tensor ``G`` (3, 3) 1/s^2 at ``ref``: ``-(mu/r^3) (I - 3 rhat rhat^T)``.

    The whole sail's solar gravity relative to the reference is its linear
    tidal field, ``g(ref + x) - g(ref) = G x + O(mu |x|^2 / r^4)``: the
    neglected term is below 3e-17 m/s^2 within 10 km of the reference at
    1 au. In a linear field every material point of the hub and the
    tethers accelerates at ``G x``; the position field is linear in the
    coordinates, so the consistent load is ``M (G q)`` for the reduced mass
    matrix ``M`` and each coordinate's free acceleration is just ``G q``:
    the hub's CM gravity, its gravity-gradient torque (13) and the
    tethers' and remote units' gravity in one product (docs/model.md section 5).
    """
    r2 = ref @ ref
    rhat = ref / jnp.sqrt(r2)
    return -mu / (r2 * jnp.sqrt(r2)) * (jnp.eye(3) - 3.0 * jnp.outer(rhat, rhat))


def relative_potential(ref, x, mu):
    """``phi(ref + x) - phi(ref)`` (...) J/kg with ``phi = -mu/|X|``, cancellation-free; x (3, ...)."""
    r = jnp.sqrt(ref @ ref)
    refc = _col(ref, x)
    y = refc + x
    rho = jnp.sqrt(_dot(y, y))
    rho_minus_r = (2.0 * _dot(refc, x) + _dot(x, x)) / (r + rho)
    return mu * rho_minus_r / (r * rho)


def debye_diameter(density, temperature_ev):
    """``r0 = 2 sqrt(eps0 T_e / (n e^2))`` (m): twice the electron Debye length."""
    return 2.0 * jnp.sqrt(VACUUM_PERMITTIVITY * temperature_ev / (density * ELEMENTARY_CHARGE))


def plasma_at(position, n_1au, t_e_1au, temperature_scaling):
    """Electron density (m^-3) and temperature (eV) at heliocentric ``position`` (3, ...) m.

    ``n ~ r^-2``; ``T_e ~ r^(-1/3)`` when ``temperature_scaling`` (0 or 1).
    """
    ratio = AU / jnp.sqrt(_dot(position, position))
    density = n_1au * ratio**2
    temperature = t_e_1au * ratio ** (temperature_scaling / 3.0)
    return density, temperature


def thrust_per_length(tangent, wind, density, temperature_ev, voltage, wire_radius, k):
    """Thrust per unit length (28) (3,) N/m on a charged wire.

    ``tangent`` (3, ...) unit wire direction, ``wind`` (3, ...) solar-wind velocity
    m/s, ``voltage`` V, ``wire_radius`` m, ``k`` the thrust coefficient. Uses
    ``|v| v / sqrt(expm1(a v^2)) = sqrt(x / expm1(x)) v / sqrt(a)`` with
    ``x = a v^2`` (:func:`_root_x_over_expm1`): one transcendental per wire,
    finite and smooth as ``v_perp -> 0``, and zero at zero voltage.
    """
    v_perp = wind - _dot(wind, tangent) * tangent
    v2 = _dot(v_perp, v_perp)
    r0 = debye_diameter(density, temperature_ev)
    safe_v = jnp.where(voltage > 0, voltage, 1e4)  # any benign value: masked below
    a = PROTON_MASS * jnp.log(r0 / wire_radius) / (ELEMENTARY_CHARGE * safe_v)
    f = k * PROTON_MASS * density * r0 / jnp.sqrt(a) * _root_x_over_expm1(a * v2) * v_perp
    return jnp.where(voltage > 0, f, 0.0 * f)


def _root_x_over_expm1(x):
    """``sqrt(x / expm1(x))`` for ``x >= 0``, gradient-safe: its series ``sqrt(1 - x/2)`` below 1e-12, and 0
    above 300, where it is below 1e-63 (a wire at a few volts)."""
    small, mid = x <= 1e-12, (x > 1e-12) & (x < 300.0)
    safe = jnp.where(mid, x, 1.0)
    series = jnp.sqrt(1.0 - 0.5 * jnp.where(small, x, 0.0))
    return jnp.where(mid, jnp.sqrt(safe / jnp.expm1(safe)), jnp.where(small, series, 0.0))
