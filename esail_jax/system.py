"""Model structure, continuous parameters and the assembled E-sail system.

* :class:`Structure` — everything that fixes array shapes or code paths
  (counts, element numbers, mass-matrix kind, tension model, solver). It is
  hashable and static: a new structure compiles anew.
* :class:`Params` — every continuous number, as a float64 array leaf. New
  values never recompile, and ``jax.grad`` / ``jax.vmap`` act on them.
* :class:`System` — what :func:`assemble` derives from both, once per solve:
  element lengths, anchor coefficients, the constant reduced mass matrix and
  its inverse.

Generalized coordinates ``Q`` (3, n), xyz first, columns in this order:
the hub's four NCF points ``[p_i, p_j, u, v]``; the free nodes ``1..Ne`` of
each main tether (tether-major; node ``Ne`` carries the remote unit); the
interior nodes ``1..Na-1`` of each auxiliary tether. Anchor nodes are
eliminated exactly, ``x_{i,0} = p @ c_i`` (MODEL.md section 4), and aux end
nodes are the remote-unit nodes, so ``M`` is constant and ``kron(M, I3)``.
Positions are relative to the reference orbit (`esail_jax.environment`).
"""

import dataclasses

import equinox as eqx
import jax
import jax.numpy as jnp

from . import hub, tether
from .constants import AU


@dataclasses.dataclass(frozen=True)
class Structure:
    """Static model structure (hashable)."""

    count: int = 12
    main_elements: int = 10
    aux_elements: int = 4
    aux: bool = True
    main_lumped: bool = False
    aux_lumped: bool = False
    smooth_tension: bool = False
    control_mode: str = "none"
    smooth_saturation: bool = False

    @property
    def aux_count(self):
        """Number of auxiliary tethers (0 when the ring is off)."""
        return self.count if self.aux else 0

    @property
    def n_points(self):
        """Number of columns of ``Q``."""
        return 4 + self.count * self.main_elements + self.aux_count * (self.aux_elements - 1)


def _array(x):
    return jnp.asarray(x, dtype=jnp.float64)


class Params(eqx.Module):
    """Continuous parameters (SI; angles in rad), every one a float64 array."""

    hub_mass: jax.Array = eqx.field(converter=_array, default=1000.0)
    hub_radius: jax.Array = eqx.field(converter=_array, default=1.0)
    hub_height: jax.Array = eqx.field(converter=_array, default=1.0)
    spin_rate: jax.Array = eqx.field(converter=_array, default=0.004)
    main_length: jax.Array = eqx.field(converter=_array, default=10_000.0)
    main_youngs_modulus: jax.Array = eqx.field(converter=_array, default=70e9)
    main_linear_density: jax.Array = eqx.field(converter=_array, default=1.155e-5)
    main_radius: jax.Array = eqx.field(converter=_array, default=3.69e-5)
    voltage: jax.Array = eqx.field(converter=_array, default=20e3)
    main_damping: jax.Array = eqx.field(converter=_array, default=0.0)
    aux_youngs_modulus: jax.Array = eqx.field(converter=_array, default=2.5e9)
    aux_linear_density: jax.Array = eqx.field(converter=_array, default=2.705e-4)
    aux_radius: jax.Array = eqx.field(converter=_array, default=2.462e-5)
    aux_length: jax.Array = eqx.field(converter=_array, default=5176.6)
    aux_damping: jax.Array = eqx.field(converter=_array, default=0.0)
    remote_unit_mass: jax.Array = eqx.field(converter=_array, default=1.5)
    sail_angle: jax.Array = eqx.field(converter=_array, default=0.0)
    spin_plane_offset: jax.Array = eqx.field(converter=_array, default=0.0)
    sun_distance: jax.Array = eqx.field(converter=_array, default=AU)
    solar_wind_speed: jax.Array = eqx.field(converter=_array, default=4e5)
    electron_density_1au: jax.Array = eqx.field(converter=_array, default=7.3e6)
    electron_temperature_ev: jax.Array = eqx.field(converter=_array, default=12.0)
    thrust_coefficient: jax.Array = eqx.field(converter=_array, default=11.74)
    gravity: jax.Array = eqx.field(converter=_array, default=1.0)
    thrust: jax.Array = eqx.field(converter=_array, default=1.0)
    temperature_scaling: jax.Array = eqx.field(converter=_array, default=0.0)
    desired_spin_rate: jax.Array = eqx.field(converter=_array, default=0.0045)
    gain_hub: jax.Array = eqx.field(converter=_array, default=0.0)
    gain_remote: jax.Array = eqx.field(converter=_array, default=0.0)
    max_torque: jax.Array = eqx.field(converter=_array, default=0.01)
    max_force: jax.Array = eqx.field(converter=_array, default=0.01)
    control_start: jax.Array = eqx.field(converter=_array, default=0.0)
    control_stop: jax.Array = eqx.field(converter=_array, default=jnp.inf)
    constraint_stabilization: jax.Array = eqx.field(converter=_array, default=1.0)
    smooth_strain_width: jax.Array = eqx.field(converter=_array, default=1e-7)


class System(eqx.Module):
    """Everything the vector field needs, derived once per solve by :func:`assemble`."""

    structure: Structure = eqx.field(static=True)
    params: Params
    d: jax.Array  # hub axis-point distance (m), = hub height
    anchor_coeffs: jax.Array  # (4, m) NCF coefficients of the anchors
    l0_main: jax.Array  # (m, Ne) unstretched element lengths (m)
    l0_aux: jax.Array  # (m_aux, Na)
    mass: jax.Array  # (n, n) constant reduced scalar mass matrix (kg)
    mass_inv: jax.Array  # (n, n)
    mass_inv_hub: jax.Array  # (4, n) rows of mass_inv for the hub points
    first_moments: jax.Array  # (n,) integral of each coordinate's shape function (kg)
    inertia_b: jax.Array  # (3, 3) hub inertia in body axes

    @property
    def ea_main(self):
        """Main-tether axial stiffness E A (N)."""
        p = self.params
        return p.main_youngs_modulus * jnp.pi * p.main_radius**2

    @property
    def ea_aux(self):
        """Auxiliary-tether axial stiffness E A (N)."""
        p = self.params
        return p.aux_youngs_modulus * jnp.pi * p.aux_radius**2

    @property
    def smooth_width(self):
        """Strain width of the smooth tension switch, or None for the hard one."""
        return self.params.smooth_strain_width if self.structure.smooth_tension else None


# --------------------------------------------------------------------------
# Gather (coordinates -> all nodes) and scatter (nodal forces -> coordinates)
# --------------------------------------------------------------------------


def nodes(q, structure, anchor_coeffs):
    """Split coordinates ``q`` (k, n) into hub (k, 4), main (k, m, Ne+1), aux (k, m_aux, Na+1).

    Works for positions, velocities and accelerations alike (the map is linear).
    """
    s = structure
    m, ne, na = s.count, s.main_elements, s.aux_elements
    k = q.shape[0]
    p = q[:, :4]
    anchors = p @ anchor_coeffs
    free = q[:, 4 : 4 + m * ne].reshape(k, m, ne)
    main = jnp.concatenate([anchors[:, :, None], free], axis=2)
    if not s.aux:
        return p, main, jnp.zeros((k, 0, na + 1), q.dtype)
    ru = main[:, :, -1]
    inner = q[:, 4 + m * ne :].reshape(k, m, na - 1)
    aux = jnp.concatenate([ru[:, :, None], inner, jnp.roll(ru, -1, axis=1)[:, :, None]], axis=2)
    return p, main, aux


def scatter(f_hub, f_main, f_aux, structure, anchor_coeffs):
    """Generalized force (k, n) from nodal forces on hub points, main and aux nodes.

    The transpose of :func:`nodes`: anchor forces reach the hub through the
    anchor coefficients, aux end forces reach the remote-unit nodes.
    """
    s = structure
    k = f_hub.shape[0]
    hub_part = f_hub + f_main[:, :, 0] @ anchor_coeffs.T
    main_free = f_main[:, :, 1:]
    if not s.aux:
        return jnp.concatenate([hub_part, main_free.reshape(k, -1)], axis=1)
    tips = f_aux[:, :, 0] + jnp.roll(f_aux[:, :, -1], 1, axis=1)
    main_free = main_free.at[:, :, -1].add(tips)
    return jnp.concatenate(
        [hub_part, main_free.reshape(k, -1), f_aux[:, :, 1:-1].reshape(k, -1)], axis=1
    )


def chain_forces(fa, fb):
    """Nodal forces (k, t, e+1) of a chain from element end forces ``fa``, ``fb`` (k, t, e)."""
    pad = jnp.zeros_like(fa[:, :, :1])
    return jnp.concatenate([fa, pad], axis=2) + jnp.concatenate([pad, fb], axis=2)


def _chain_mass_action(x, l0, rho, lumped):
    """``M_chain @ x`` for one tether kind: x (k, t, e+1), l0 (t, e)."""
    me = jax.vmap(jax.vmap(lambda l: tether.mass_matrix(rho, l, lumped)))(l0)  # (t, e, 2, 2)
    xa, xb = x[:, :, :-1], x[:, :, 1:]
    fa = me[None, :, :, 0, 0] * xa + me[None, :, :, 0, 1] * xb
    fb = me[None, :, :, 1, 0] * xa + me[None, :, :, 1, 1] * xb
    return chain_forces(fa, fb)


def mass_action(q, system_parts):
    """Kinetic-energy bilinear form: ``M @ q`` (k, n) assembled element by element."""
    s, p, d, anchor_coeffs, l0_main, l0_aux = system_parts
    ph, main, aux = nodes(q, s, anchor_coeffs)
    f_hub = ph @ hub.mass_matrix(p.hub_mass, p.hub_radius, p.hub_height, d)
    f_main = _chain_mass_action(main, l0_main, p.main_linear_density, s.main_lumped)
    f_main = f_main.at[:, :, -1].add(p.remote_unit_mass * main[:, :, -1])
    if s.aux:
        f_aux = _chain_mass_action(aux, l0_aux, p.aux_linear_density, s.aux_lumped)
    else:
        f_aux = jnp.zeros_like(aux)
    return scatter(f_hub, f_main, f_aux, s, anchor_coeffs)


def chain_node_masses(l0, rho):
    """Lumped node masses (t, e+1) of a chain (row sums of the consistent matrix too)."""
    half = 0.5 * rho * l0
    pad = jnp.zeros_like(half[:, :1])
    return jnp.concatenate([half, pad], axis=1) + jnp.concatenate([pad, half], axis=1)


def anchor_coefficients(params, structure, d):
    """NCF coefficients (4, m) of the anchors ``a_i = [x_off, r cos th_i, r sin th_i]`` (42)."""
    th = 2.0 * jnp.pi * jnp.arange(structure.count) / structure.count
    r = params.hub_radius
    return hub.natural_coefficients(
        params.spin_plane_offset * jnp.ones_like(th), r * jnp.cos(th), r * jnp.sin(th), d
    )


def assemble(structure, params):
    """Derive the :class:`System` (mass matrix factored once) from structure and parameters."""
    s, p = structure, params
    d = p.hub_height
    coeffs = anchor_coefficients(p, s, d)
    l0_main = jnp.full((s.count, s.main_elements), p.main_length / s.main_elements)
    l0_aux = jnp.full((s.aux_count, s.aux_elements), p.aux_length / s.aux_elements)
    parts = (s, p, d, coeffs, l0_main, l0_aux)
    eye = jnp.eye(s.n_points)
    mass = mass_action(eye, parts)
    mass = 0.5 * (mass + mass.T)
    chol = jax.scipy.linalg.cho_factor(mass)
    mass_inv = jax.scipy.linalg.cho_solve(chol, eye)
    mass_inv = 0.5 * (mass_inv + mass_inv.T)
    m_main = chain_node_masses(l0_main, p.main_linear_density)
    m_main = m_main.at[:, -1].add(p.remote_unit_mass)
    m_aux = chain_node_masses(l0_aux, p.aux_linear_density)
    moments = scatter(
        hub.first_moments(p.hub_mass)[None, :], m_main[None], m_aux[None], s, coeffs
    )[0]
    return System(
        structure=s,
        params=p,
        d=d,
        anchor_coeffs=coeffs,
        l0_main=l0_main,
        l0_aux=l0_aux,
        mass=mass,
        mass_inv=mass_inv,
        mass_inv_hub=mass_inv[:4],
        first_moments=moments,
        inertia_b=hub.inertia_body(p.hub_mass, p.hub_radius, p.hub_height),
    )
