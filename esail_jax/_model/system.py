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
eliminated exactly, ``x_{i,0} = p @ c_i`` (docs/model.md section 4), and aux end
nodes are the remote-unit nodes, so ``M`` is constant and ``kron(M, I3)``.
Positions are relative to the reference orbit (`esail_jax._model.environment`).
"""

import dataclasses

import equinox as eqx
import jax
import jax.numpy as jnp

from .. import config
from . import hub, tether
from .._runtime import precision
from .smallops import small_matmul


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
    deployment: bool = False
    nutation_damping: bool = False
    wind_model: str = "constant"
    voltage_law: object = "constant"  # "constant", "sail_angle" or a callable (esail_jax._model.voltage)

    @property
    def aux_count(self):
        """Number of auxiliary tethers (0 when the ring is off)."""
        return self.count if self.aux else 0

    @property
    def n_points(self):
        """Number of columns of ``Q``."""
        return 4 + self.count * self.main_elements + self.aux_count * (self.aux_elements - 1)


_DEFAULTS = config.param_values(config.default_config())


def _param(field):
    """A Params field: a float64 array leaf whose default is the default config's value."""
    return eqx.field(converter=precision.float64, default=_DEFAULTS[field])


class Params(eqx.Module):
    """Continuous parameters (SI; angles in rad), every one a float64 array.

    Each field is set by one config key (``config.PARAM_KEYS``) or derived
    (``config.Derivation``); the defaults are those of the default config.
    """

    hub_mass: jax.Array = _param("hub_mass")
    hub_radius: jax.Array = _param("hub_radius")
    hub_height: jax.Array = _param("hub_height")
    spin_rate: jax.Array = _param("spin_rate")
    main_length: jax.Array = _param("main_length")
    main_youngs_modulus: jax.Array = _param("main_youngs_modulus")
    main_linear_density: jax.Array = _param("main_linear_density")
    main_radius: jax.Array = _param("main_radius")
    voltage: jax.Array = _param("voltage")
    main_damping: jax.Array = _param("main_damping")
    aux_youngs_modulus: jax.Array = _param("aux_youngs_modulus")
    aux_linear_density: jax.Array = _param("aux_linear_density")
    aux_radius: jax.Array = _param("aux_radius")
    aux_length: jax.Array = _param("aux_length")
    aux_damping: jax.Array = _param("aux_damping")
    remote_unit_mass: jax.Array = _param("remote_unit_mass")
    sail_angle: jax.Array = _param("sail_angle")
    spin_plane_offset: jax.Array = _param("spin_plane_offset")
    sun_distance: jax.Array = _param("sun_distance")
    solar_wind_speed: jax.Array = _param("solar_wind_speed")
    electron_density_1au: jax.Array = _param("electron_density_1au")
    electron_temperature_ev: jax.Array = _param("electron_temperature_ev")
    thrust_coefficient: jax.Array = _param("thrust_coefficient")
    gravity: jax.Array = _param("gravity")
    thrust: jax.Array = _param("thrust")
    temperature_scaling: jax.Array = _param("temperature_scaling")
    desired_spin_rate: jax.Array = _param("desired_spin_rate")
    gain_hub: jax.Array = _param("gain_hub")
    gain_remote: jax.Array = _param("gain_remote")
    max_torque: jax.Array = _param("max_torque")
    max_force: jax.Array = _param("max_force")
    control_start: jax.Array = _param("control_start")
    control_stop: jax.Array = _param("control_stop")
    deployment_initial_length: jax.Array = _param("deployment_initial_length")
    deployment_final_length: jax.Array = _param("deployment_final_length")
    deployment_speed: jax.Array = _param("deployment_speed")
    deployment_start: jax.Array = _param("deployment_start")
    constraint_stabilization: jax.Array = _param("constraint_stabilization")
    smooth_strain_width: jax.Array = _param("smooth_strain_width")
    gain_nutation: jax.Array = _param("gain_nutation")
    max_nutation_torque: jax.Array = _param("max_nutation_torque")
    commanded_sail_angle: jax.Array = _param("commanded_sail_angle")
    voltage_gain: jax.Array = _param("voltage_gain")
    thrust_margin: jax.Array = _param("thrust_margin")
    max_voltage: jax.Array = _param("max_voltage")
    wind_speed_sigma: jax.Array = _param("wind_speed_sigma")
    wind_density_sigma: jax.Array = _param("wind_density_sigma")
    wind_temperature_sigma: jax.Array = _param("wind_temperature_sigma")
    wind_angle: jax.Array = _param("wind_angle")
    # the wind table (esail_jax._model.solar_wind.table): times (k,) s and values (k, 3)
    wind_times: jax.Array = eqx.field(converter=precision.float64, default=(0.0, 1.0))
    wind_values: jax.Array = eqx.field(converter=precision.float64, default=((0.0, 0.0, 0.0), (0.0, 0.0, 0.0)))


class System(eqx.Module):
    """Everything the vector field needs, derived once per solve by :func:`assemble`."""

    structure: Structure = eqx.field(static=True)
    params: Params
    d: jax.Array  # hub axis-point distance (m), = hub height
    anchor_coeffs: jax.Array  # (4, m) NCF coefficients of the anchors
    l0_main: jax.Array  # (m, Ne) unstretched element lengths (m)
    l0_aux: jax.Array  # (m_aux, Na)
    mass: jax.Array  # (n, n) the reduced mass matrix (kg); deployment: at t_ref
    mass_inv: jax.Array  # (n, n) inverse of the reduced mass matrix (1/kg); deployment: at t_ref
    first_moments: jax.Array  # (n,) integral of each coordinate's shape function (kg)
    inertia_b: jax.Array  # (3, 3) hub inertia in body axes
    ru_mass: jax.Array  # (m,) remote-unit masses (kg), with any stowed aux tether
    reel_mass: jax.Array  # (m,) undeployed main tether on the reel at each anchor (kg)
    node_active: jax.Array  # (Ne+1,) 1 for deployed main nodes (the anchor included), 0 on the reel
    # deployment only (zeros, or no modes, otherwise): everything above is linear in time within a
    # segment, M(t) = M0 + tau M1 with V^T M0 V = I, V^T M1 V = diag(lambda), so that
    # M(t)^-1 = M0^-1 + V_r diag(1 / (1 + tau lambda) - 1) V_r^T over the r modes with lambda != 0
    t_ref: jax.Array  # () s
    tau: jax.Array  # () s, time since t_ref of this snapshot
    l0_main_rate: jax.Array  # (m, Ne) m/s
    l0_aux_rate: jax.Array  # (m_aux, Na) m/s
    aux_rate_a: jax.Array  # (m_aux, Na) m/s of l0_aux_rate entering at the element's first end
    ru_mass_rate: jax.Array  # (m,) kg/s
    reel_mass_rate: jax.Array  # (m,) kg/s
    mass_modes: jax.Array  # (n, r) V_r, the modes of M1 (r = mode_count(structure), 0 standing)
    mass_rates: jax.Array  # (r,) 1/s, their generalized eigenvalues lambda of (M1, M0)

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

    def mass_action(self, q):
        """``M @ q`` (k, n), element by element (O(n))."""
        return mass_action(q, self.mass_parts())

    def mass_parts(self):
        """What :func:`mass_action` needs, as a :class:`MassParts`."""
        return MassParts(self.structure, self.params, self.d, self.anchor_coeffs, self.l0_main, self.l0_aux,
                         self.ru_mass, self.reel_mass, self.node_active)

    @property
    def active(self):
        """Node mask (Ne+1,) for :func:`nodes` and :func:`scatter`, or None without deployment."""
        return self.node_active if self.structure.deployment else None

    def at(self, t):
        """The system at time ``t`` (s): lengths, masses and mass solve of a deploying sail.

        Without deployment nothing depends on time and ``self`` is returned.
        """
        if not self.structure.deployment:
            return self
        tau = t - self.t_ref
        snap = eqx.tree_at(
            lambda x: (x.tau, x.l0_main, x.l0_aux, x.ru_mass, x.reel_mass),
            self,
            (
                tau,
                self.l0_main + tau * self.l0_main_rate,
                self.l0_aux + tau * self.l0_aux_rate,
                self.ru_mass + tau * self.ru_mass_rate,
                self.reel_mass + tau * self.reel_mass_rate,
            ),
        )
        return eqx.tree_at(lambda x: x.first_moments, snap, _first_moments(snap.mass_parts()))

    @property
    def smooth_width(self):
        """Strain width of the smooth tension switch, or None for the hard one."""
        return self.params.smooth_strain_width if self.structure.smooth_tension else None


# --------------------------------------------------------------------------
# Gather (coordinates -> all nodes) and scatter (nodal forces -> coordinates)
# --------------------------------------------------------------------------


def nodes(q, structure, anchor_coeffs, active=None):
    """Split coordinates ``q`` (k, n) into hub (k, 4), main (k, m, Ne+1), aux (k, m_aux, Na+1).

    Works for positions, velocities and accelerations alike (the map is linear).
    ``active`` (Ne+1,) marks deployed main nodes; the others are on the reel,
    at the anchor (their coordinates are unused).
    """
    s = structure
    m, ne, na = s.count, s.main_elements, s.aux_elements
    k = q.shape[0]
    p = q[:, :4]
    anchors = small_matmul(p, anchor_coeffs)
    free = q[:, 4 : 4 + m * ne].reshape(k, m, ne)
    if active is not None:
        free = jnp.where(active[1:] > 0, free, anchors[:, :, None])
    main = jnp.concatenate([anchors[:, :, None], free], axis=2)
    if not s.aux:
        return p, main, jnp.zeros((k, 0, na + 1), q.dtype)
    ru = main[:, :, -1]
    inner = q[:, 4 + m * ne :].reshape(k, m, na - 1)
    aux = jnp.concatenate([ru[:, :, None], inner, jnp.roll(ru, -1, axis=1)[:, :, None]], axis=2)
    return p, main, aux


def scatter(f_hub, f_main, f_aux, structure, anchor_coeffs, active=None):
    """Generalized force (k, n) from nodal forces on hub points, main and aux nodes.

    The transpose of :func:`nodes`: anchor forces reach the hub through the
    anchor coefficients (with those on reeled nodes), aux end forces reach
    the remote-unit nodes.
    """
    s = structure
    k = f_hub.shape[0]
    if active is None:
        at_anchor = f_main[:, :, 0]
        main_free = f_main[:, :, 1:]
    else:
        at_anchor = f_main[:, :, 0] + jnp.sum(f_main[:, :, 1:] * (1.0 - active[1:]), axis=2)
        main_free = f_main[:, :, 1:] * active[1:]
    hub_part = f_hub + small_matmul(at_anchor, anchor_coeffs.T)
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


def element_masses(l0, rho, lumped):
    """Element mass matrices (t, e, 2, 2) kg of one tether kind from rest lengths ``l0`` (t, e) m."""
    return jax.vmap(jax.vmap(lambda l: tether.mass_matrix(rho, l, lumped)))(l0)


def element_mass_action(x, l0, rho, lumped):
    """Each element's ``M_e @ x`` at its two ends, ``(fa, fb)`` (k, t, e), for a chain x (k, t, e+1), l0 (t, e)."""
    me = element_masses(l0, rho, lumped)
    xa, xb = x[:, :, :-1], x[:, :, 1:]
    fa = me[None, :, :, 0, 0] * xa + me[None, :, :, 0, 1] * xb
    fb = me[None, :, :, 1, 0] * xa + me[None, :, :, 1, 1] * xb
    return fa, fb


def chain_mass_action(x, l0, rho, lumped):
    """``M_chain @ x`` (k, t, e+1) for one tether kind: x (k, t, e+1), l0 (t, e)."""
    return chain_forces(*element_mass_action(x, l0, rho, lumped))


class MassParts(eqx.Module):
    """What the mass matrix is built from: hub, element rest lengths and point masses.

    Rest lengths (m), point masses (kg) or, for the time derivative of a
    deploying sail's mass matrix, their rates (m/s, kg/s).
    """

    structure: Structure = eqx.field(static=True)
    params: Params
    d: jax.Array  # hub axis-point distance (m)
    anchor_coeffs: jax.Array  # (4, m)
    l0_main: jax.Array  # (m, Ne)
    l0_aux: jax.Array  # (m_aux, Na)
    ru_mass: jax.Array  # (m,)
    reel_mass: jax.Array  # (m,)
    node_active: jax.Array  # (Ne+1,)


def mass_action(q, parts, hub_mass=None, dummy=True):
    """Kinetic-energy bilinear form: ``M @ q`` (k, n) assembled element by element.

    ``parts`` a :class:`MassParts`; the reel is a point mass at each
    anchor, and reeled nodes get a unit dummy mass (zero force keeps them still).
    ``hub_mass`` overrides the hub's (0 with rates for lengths and masses
    gives the time derivative of ``M``); ``dummy=False`` leaves reeled nodes massless.
    """
    s, p, d, anchor_coeffs = parts.structure, parts.params, parts.d, parts.anchor_coeffs
    active = parts.node_active if s.deployment else None
    ph, main, aux = nodes(q, s, anchor_coeffs, active)
    f_hub = ph @ hub.mass_matrix(p.hub_mass if hub_mass is None else hub_mass, p.hub_radius, p.hub_height, d)
    f_main = chain_mass_action(main, parts.l0_main, p.main_linear_density, s.main_lumped)
    f_main = f_main.at[:, :, -1].add(parts.ru_mass * main[:, :, -1])
    if s.aux:
        f_aux = chain_mass_action(aux, parts.l0_aux, p.aux_linear_density, s.aux_lumped)
    else:
        f_aux = jnp.zeros_like(aux)
    if active is None:
        return scatter(f_hub, f_main, f_aux, s, anchor_coeffs)
    f_main = f_main.at[:, :, 0].add(parts.reel_mass * main[:, :, 0])
    out = scatter(f_hub, f_main, f_aux, s, anchor_coeffs, active)
    k, m, ne = q.shape[0], s.count, s.main_elements
    if not dummy:
        return out
    reeled = q[:, 4 : 4 + m * ne].reshape(k, m, ne) * (1.0 - active[1:])
    return out.at[:, 4 : 4 + m * ne].add(reeled.reshape(k, -1))


def _first_moments(parts):
    """First moments (n,) kg: ``M`` applied to a unit translation of every position coordinate."""
    n = parts.structure.n_points
    return mass_action(jnp.ones((1, n)).at[0, 2:4].set(0.0), parts, dummy=False)[0]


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


def mass_solve(system, f):
    """``M^-1 f`` (k, n): a dense product with the inverse factored once per solve (per segment when
    deploying); docs/performance.md's alternatives table says why not a condensation."""
    return finish_solve(system, split_solve(system, f)[0])


def _mode_weights(system):
    """``1 / (1 + tau lambda) - 1`` (r,): how far ``M(t)^-1`` departs from ``M0^-1`` along each mode of ``M1``."""
    lam = system.mass_rates
    return -system.tau * lam / (1.0 + system.tau * lam)


def _moving_part(system, projected):
    """``projected diag(w) V_r^T`` (k, n) for ``projected = x V_r`` (k, r): what ``x M(t)^-1`` adds to ``x M0^-1``."""
    return (projected * _mode_weights(system)) @ system.mass_modes.T


def split_solve(system, f):
    """``M^-1 f`` (k, n) and its hub columns (k, 4), from which a hub force ``g`` is found (:func:`finish_solve`).

    A deploying sail's ``M(t)^-1 = M0^-1 + V_r diag(w) V_r^T``: the dense
    inverse at the segment's start and the ``r`` modes of ``M1`` (few: only
    the root, the remote-unit and the aux end elements change mass), so one
    dense product and two thin ones.
    """
    part = f @ system.mass_inv
    if system.mass_modes.shape[1]:  # a standing sail has none
        part = part + _moving_part(system, f @ system.mass_modes)
    return part, part[:, :4]


def finish_solve(system, part, g=None):
    """``M^-1 (f - [g, 0])`` (k, n) from ``part = M^-1 f`` of :func:`split_solve`; ``g`` (k, 4) a hub force, or none."""
    return part if g is None else part - small_matmul(g, hub_rows(system))


def hub_rows(system):
    """The hub rows (4, n) 1/kg of ``M^-1`` (at ``system.tau`` for a deploying sail)."""
    rows = system.mass_inv[:4]
    if system.mass_modes.shape[1]:
        rows = rows + _moving_part(system, system.mass_modes[:4])
    return rows


def hub_block(system):
    """The hub block (4, 4) 1/kg of ``M^-1`` (at ``system.tau`` for a deploying sail)."""
    return hub_rows(system)[:, :4]


def mode_count(structure):
    """How many modes ``r`` of a deploying sail's ``M1`` can be nonzero: the coordinates a changing mass touches.

    The hub (4: the reels and the root elements' anchor ends), each main
    tether's root-element outer node and remote-unit node (2 m), and the aux
    tethers' interior nodes next to the remote units (up to 2 m).
    """
    if not structure.deployment:
        return 0
    aux = structure.aux_count * min(structure.aux_elements - 1, 2)
    return min(structure.n_points, 4 + 2 * structure.count + aux)


class Segment(eqx.Module):
    """A stretch of a deployment with a fixed number of deployed elements.

    ``t_ref`` (s) its start, ``length`` (m) the main-tether length then,
    ``rate`` (m/s) its growth, ``active`` the deployed elements per tether.
    """

    t_ref: jax.Array
    length: jax.Array
    rate: jax.Array
    active: jax.Array


def element_length(structure, params):
    """Nominal element length (m) of a deploying tether: final length / capacity."""
    return params.deployment_final_length / structure.main_elements


def deployed_chain(structure, params, length, active):
    """Element rest lengths (m, Ne) and node mask (Ne+1,) of ``active`` deployed elements.

    The deployed elements are the outer ``active`` ones; the root element (next
    to the anchor) takes the rest, ``length - (active - 1) l_e``, in
    ``[l_e, 2 l_e)`` so that it is never stiffer than a full one.
    """
    ne = structure.main_elements
    le = element_length(structure, params)
    e = jnp.arange(ne)
    root = ne - active
    l0 = jnp.where(e > root, le, jnp.where(e == root, length - (active - 1) * le, 0.0))
    node_active = jnp.concatenate([jnp.ones(1), (jnp.arange(1, ne + 1) > root).astype(l0.dtype)])
    return jnp.broadcast_to(l0, (structure.count, ne)), node_active


def chord(structure, params, length):
    """RU-to-RU chord (m) of main tethers of ``length``: ``2 (r + L) sin(pi / m)``."""
    return config.aux_chord(params.hub_radius, length, structure.count)


def _deployed_parts(structure, params, coeffs, segment):
    """Lengths and masses of a deploying sail in ``segment``, and their rates: ``(parts, rate_parts, aux_rate_a)``.

    The main tethers' root elements grow at the reel speed; the aux tethers
    leave reels in the remote units, so their two end elements grow by half
    the chord's growth each (``aux_rate_a`` (m_aux, Na) m/s of it at each
    element's first end), and the remote units lose the aux tether they pay
    out; the main reels at the anchors lose what they pay out.
    """
    s, p = structure, params
    m, na = s.count, s.aux_elements
    zeros_m = jnp.zeros(m)
    l0_main, node_active = deployed_chain(s, p, segment.length, segment.active)
    root = (jnp.arange(s.main_elements) == s.main_elements - segment.active)
    l0_main_rate = jnp.broadcast_to(root * segment.rate, l0_main.shape)
    sin = jnp.sin(jnp.pi / m)
    at_a, at_b = 0.5 * (jnp.arange(na) == 0), 0.5 * (jnp.arange(na) == na - 1)
    grown = chord(s, p, segment.length) - chord(s, p, p.deployment_initial_length)
    shape = (s.aux_count, na)
    l0_aux = jnp.broadcast_to(chord(s, p, p.deployment_initial_length) / na + grown * (at_a + at_b), shape)
    aux_rate_a = jnp.broadcast_to(2.0 * sin * segment.rate * at_a, shape)
    l0_aux_rate = jnp.broadcast_to(2.0 * sin * segment.rate * (at_a + at_b), shape)
    stowed = p.aux_linear_density * (chord(s, p, p.deployment_final_length) - chord(s, p, segment.length))
    ru_mass = zeros_m + p.remote_unit_mass + (stowed if s.aux else 0.0)
    ru_mass_rate = zeros_m - (p.aux_linear_density * 2.0 * sin * segment.rate if s.aux else 0.0)
    reel_mass = zeros_m + p.main_linear_density * (p.deployment_final_length - segment.length)
    reel_mass_rate = zeros_m - p.main_linear_density * segment.rate
    d = p.hub_height
    parts = MassParts(s, p, d, coeffs, l0_main, l0_aux, ru_mass, reel_mass, node_active)
    rate_parts = MassParts(s, p, d, coeffs, l0_main_rate, l0_aux_rate, ru_mass_rate, reel_mass_rate, node_active)
    return parts, rate_parts, aux_rate_a


def assemble(structure, params, segment=None):
    """Derive the :class:`System` (mass matrix factored once) from structure and parameters.

    A deploying structure takes the :class:`Segment` it is assembled for: its
    mass matrix is linear in time, ``M0 + tau M1``, and is diagonalised once
    by the generalized eigenproblem ``M1 v = lambda M0 v`` (``V^T M0 V = I``),
    so that ``M(tau)^-1 = M0^-1 + V_r diag(1 / (1 + tau lambda) - 1) V_r^T``
    at any time, over the ``r`` (:func:`mode_count`) modes whose mass changes.
    A standing structure given a ``segment`` is the sail a deployment left
    there, its reels stopped and every node out (``segment.active`` the
    capacity): that segment's lengths and masses, held constant.
    """
    s, p = structure, params
    d = p.hub_height
    m, n = s.count, s.n_points
    coeffs = anchor_coefficients(p, s, d)
    if s.deployment:
        parts, rate_parts, aux_rate_a = _deployed_parts(s, p, coeffs, segment)
        t_ref = segment.t_ref
    else:
        if segment is None:
            l0_main = jnp.full((m, s.main_elements), p.main_length / s.main_elements)
            l0_aux = jnp.full((s.aux_count, s.aux_elements), p.aux_length / s.aux_elements)
            zeros_m = jnp.zeros(m)
            parts = MassParts(s, p, d, coeffs, l0_main, l0_aux, zeros_m + p.remote_unit_mass, zeros_m,
                              jnp.ones(s.main_elements + 1))
        else:
            parts = _deployed_parts(s, p, coeffs, segment)[0]
        rate_parts = eqx.tree_at(lambda x: (x.l0_main, x.l0_aux, x.ru_mass, x.reel_mass), parts,
                                 replace_fn=jnp.zeros_like)  # nothing moves
        aux_rate_a, t_ref = rate_parts.l0_aux, jnp.zeros(())
    eye = jnp.eye(n)
    mass = mass_action(eye, parts)
    mass = 0.5 * (mass + mass.T)
    chol = jnp.linalg.cholesky(mass)
    mass_inv = jax.scipy.linalg.cho_solve((chol, True), eye)
    mass_inv = 0.5 * (mass_inv + mass_inv.T)
    if s.deployment:
        rate = mass_action(eye, rate_parts, hub_mass=0.0, dummy=False)
        rate = 0.5 * (rate + rate.T)
        half = jax.scipy.linalg.solve_triangular(chol, rate, lower=True)
        reduced = jax.scipy.linalg.solve_triangular(chol, half.T, lower=True)
        rates, vecs = jnp.linalg.eigh(0.5 * (reduced + reduced.T))
        basis = jax.scipy.linalg.solve_triangular(chol.T, vecs, lower=False)  # V, V^T M0 V = I
        keep = jnp.argsort(-jnp.abs(rates))[: mode_count(s)]  # the others are zero to round-off
        modes, mass_rates = basis[:, keep], rates[keep]
    else:
        modes, mass_rates = jnp.zeros((n, 0)), jnp.zeros(0)
    return System(
        structure=s,
        params=p,
        d=d,
        anchor_coeffs=coeffs,
        l0_main=parts.l0_main,
        l0_aux=parts.l0_aux,
        mass=mass,
        mass_inv=mass_inv,
        mass_modes=modes,
        first_moments=_first_moments(parts),
        inertia_b=hub.inertia_body(p.hub_mass, p.hub_radius, p.hub_height),
        ru_mass=parts.ru_mass,
        reel_mass=parts.reel_mass,
        node_active=parts.node_active,
        t_ref=t_ref,
        tau=jnp.zeros(()),
        l0_main_rate=rate_parts.l0_main,
        l0_aux_rate=rate_parts.l0_aux,
        aux_rate_a=aux_rate_a,
        ru_mass_rate=rate_parts.ru_mass,
        reel_mass_rate=rate_parts.reel_mass,
        mass_rates=mass_rates,
    )
