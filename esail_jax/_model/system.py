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
from .._runtime import precision
from . import hub
from .faults import Faults, faults_in_effect, piece_lengths
from .mass import MassParts, first_moments, mass_action, mode_count
from .reel import deployed_parts

def _default(dotted):
    """The schema's default of a config key."""
    section, name = dotted.split(".")
    return config.SCHEMA[section][name].default


@dataclasses.dataclass(frozen=True)
class Structure:
    """Static model structure (hashable); the defaults are the default config's (``model.structure_from_config``)."""

    count: int = _default("main_tether.count")
    main_elements: int = _default("main_tether.elements")
    aux_elements: int = _default("aux_tether.elements")
    aux: bool = _default("aux_tether.enabled")
    main_lumped: bool = _default("main_tether.mass_matrix") == "lumped"
    aux_lumped: bool = _default("aux_tether.mass_matrix") == "lumped"
    smooth_tension: bool = _default("solver.tension_model") == "smooth"
    control_mode: str = _default("control.mode")
    smooth_saturation: bool = _default("control.saturation") == "smooth"
    deployment: bool = _default("deployment.enabled")
    nutation_damping: bool = _default("control.nutation_damping")
    wind_model: str = _default("environment.wind_model")
    voltage_law: object = _default("voltage_control.mode")  # a mode name, or a callable (esail_jax._model.voltage)
    faults: tuple = ()  # the kind of each [[fault]], in order (config.FAULT_KINDS)
    save_shape: bool = _default("output.save_shape")  # whether observe reports every node's position

    @property
    def aux_count(self):
        """Number of auxiliary tethers (0 when the ring is off)."""
        return self.count if self.aux else 0

    @property
    def cuts(self):
        """Number of cut faults (each adds two columns to ``Q``)."""
        return sum(kind == "cut" for kind in self.faults)

    @property
    def n_points(self):
        """Number of columns of ``Q``."""
        return 4 + self.count * self.main_elements + self.aux_count * (self.aux_elements - 1) + 2 * self.cuts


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
    # the faults (config.fault_values), one entry each: time s, tether, element, fraction, value N or V, given
    fault_time: jax.Array = _param("fault_time")
    fault_tether: jax.Array = _param("fault_tether")
    fault_element: jax.Array = _param("fault_element")
    fault_fraction: jax.Array = _param("fault_fraction")
    fault_value: jax.Array = _param("fault_value")
    fault_given: jax.Array = _param("fault_given")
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
    faults: Faults  # the faults in effect (zero-sized arrays without faults)
    l0_piece: jax.Array  # (c,) rest lengths (m) of the cuts' outer pieces (0 for none)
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
                         self.ru_mass, self.reel_mass, self.node_active, self.faults, self.l0_piece)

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
        return eqx.tree_at(lambda x: x.first_moments, snap, first_moments(snap.mass_parts()))

    @property
    def smooth_width(self):
        """Strain width of the smooth tension switch, or None for the hard one."""
        return self.params.smooth_strain_width if self.structure.smooth_tension else None


def anchor_coefficients(params, structure, d):
    """NCF coefficients (4, m) of the anchors ``a_i = [x_off, r cos th_i, r sin th_i]`` (42)."""
    th = 2.0 * jnp.pi * jnp.arange(structure.count) / structure.count
    r = params.hub_radius
    return hub.natural_coefficients(
        params.spin_plane_offset * jnp.ones_like(th), r * jnp.cos(th), r * jnp.sin(th), d
    )


def assemble(structure, params, segment=None, on=None, frozen=None):
    """Derive the :class:`System` (mass matrix factored once) from structure and parameters.

    ``on`` (F,) marks the faults in effect (default: none yet) and ``frozen``
    (F,) the forces (N) stuck thrusters were frozen at
    (:func:`esail_jax._model.faults.faults_in_effect`): a cut changes the
    element lengths and the mass matrix.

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
        parts, rate_parts, aux_rate_a = deployed_parts(s, p, coeffs, segment)
        t_ref = segment.t_ref
    else:
        if segment is None:
            faults = faults_in_effect(s, p, on, frozen)
            l0_main, l0_piece = piece_lengths(jnp.full((m, s.main_elements), p.main_length / s.main_elements), faults)
            l0_aux = jnp.full((s.aux_count, s.aux_elements), p.aux_length / s.aux_elements)
            zeros_m = jnp.zeros(m)
            parts = MassParts(s, p, d, coeffs, l0_main, l0_aux, zeros_m + p.remote_unit_mass, zeros_m,
                              jnp.ones(s.main_elements + 1), faults, l0_piece)
        else:
            parts = deployed_parts(s, p, coeffs, segment)[0]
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
        first_moments=first_moments(parts),
        inertia_b=hub.inertia_body(p.hub_mass, p.hub_radius, p.hub_height),
        ru_mass=parts.ru_mass,
        reel_mass=parts.reel_mass,
        node_active=parts.node_active,
        faults=faults_in_effect(s, p) if parts.faults is None else parts.faults,
        l0_piece=jnp.zeros(0) if parts.l0_piece is None else parts.l0_piece,
        t_ref=t_ref,
        tau=jnp.zeros(()),
        l0_main_rate=rate_parts.l0_main,
        l0_aux_rate=rate_parts.l0_aux,
        aux_rate_a=aux_rate_a,
        ru_mass_rate=rate_parts.ru_mass,
        reel_mass_rate=rate_parts.reel_mass,
        mass_rates=mass_rates,
    )
