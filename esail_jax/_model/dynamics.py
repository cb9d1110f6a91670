"""The E-sail equations of motion: forces, control, constraint solve, accelerations.

The vector field is a chain of small named stages (docs/model.md sections 2-5, 7):
hub kinematics -> tether forces -> environment and thrust -> control ->
constraint solve -> accelerations. :func:`evaluate` returns every stage's
result, so the observables reuse exactly what the integrator saw.
"""

import equinox as eqx
import jax
import jax.numpy as jnp

from . import environment, hub, solar_wind, tether, voltage
from .constants import MU_SUN
from .smallops import small_matmul
from .faults import dormant, element_ends, gather_forces
from .gather import chain_forces, cut_points, nodes, scatter
from .mass import chain_mass_action, finish_solve, hub_block, hub_rows, main_mass_action, split_solve


class State(eqx.Module):
    """Integrator state: coordinates and their rates, each (3, n), relative to the reference orbit."""

    q: jax.Array
    qd: jax.Array


def ends(chain):
    """Element end nodes ``(xa, xb)`` (k, t, e) of a chain of nodes (k, t, e+1)."""
    return chain[:, :, :-1], chain[:, :, 1:]


def unit(v, axis=0):
    """Unit vector along ``axis`` with a gradient-safe norm."""
    n2 = jnp.sum(v * v, axis=axis, keepdims=True)
    safe = jnp.where(n2 > 0, n2, 1.0)
    return jnp.where(n2 > 0, v / jnp.sqrt(safe), 0.0 * v)


def spin_normal(ru, x_b, in_sail=None):
    """Spin-plane normal ``n`` (3,): the spin sense of the sail, ``+Xb`` in the nominal state.

    ``ru`` (3, m) remote-unit positions relative to the hub CM, numbered
    counter-clockwise about ``Xb`` at the anchors; ``x_b`` (3,) the hub axis.
    ``n`` is the normalised ``sum b_i x b_(i+1)``, taken in that numbering
    order and never flipped, so the sail's spin rate, the hub's and both
    actuators share one sense at every sail angle in [-180, 180] deg.
    Fewer than three remote units span no plane: then ``n = Xb``.
    ``in_sail`` (m,) leaves out the pairs with a unit no longer in the sail
    (a cut tether's without an aux ring).
    """
    if ru.shape[1] < 3:
        return x_b
    pairs = jnp.cross(ru, jnp.roll(ru, -1, axis=1), axis=0)
    if in_sail is not None:
        pairs = pairs * (in_sail * jnp.roll(in_sail, -1))
    return unit(jnp.sum(pairs, axis=1))


def sail_spin_rate(b, bd, masses, n):
    """E-sail spin rate ``w_t`` (rad/s) of the remote units about ``n``.

    ``sum m_i (b_i x db_i/dt).n / sum m_i |b_i x n|^2`` for ``b`` (3, m) from the hub CM.
    """
    h = jnp.sum(masses * (n @ jnp.cross(b, bd, axis=0)))
    bn = jnp.cross(b, n[:, None], axis=0)
    return h / jnp.sum(masses * jnp.sum(bn * bn, axis=0))


def saturate(x, limit, smooth):
    """Clip ``x`` to ``[-limit, limit]``; smooth variant ``limit tanh(x / limit)``."""
    if smooth:
        return limit * jnp.tanh(x / limit)
    return jnp.clip(x, -limit, limit)


class Evaluation(eqx.Module):
    """Everything computed for one right-hand side (arrays, SI units)."""

    accel: jax.Array  # (3, n) coordinate accelerations
    hub: jax.Array  # (3, 4) hub points
    hub_rate: jax.Array  # (3, 4)
    main: jax.Array  # (3, m, Ne+1) main-tether node positions (rel. reference)
    main_rate: jax.Array
    aux: jax.Array  # (3, m_aux, Na+1)
    aux_rate: jax.Array
    ref_pos: jax.Array  # (3,) reference-orbit position (heliocentric)
    ref_vel: jax.Array
    tension_main: jax.Array  # (m, Ne) element tensions
    tension_aux: jax.Array  # (m_aux, Na)
    thrust_nodes: jax.Array  # (3, m, Ne+1) consistent nodal thrust
    anchor_force: jax.Array  # (3, m) force of each main tether on the hub
    spin_normal: jax.Array  # (3,)
    sail_spin_rate: jax.Array  # ()
    control_torque: jax.Array  # (3,) inertial hub control torque
    control_force: jax.Array  # (3, m) remote-unit control forces
    nutation_torque: jax.Array  # (3,) inertial hub nutation damping torque
    voltage: jax.Array  # (m,) main-tether voltages (V)
    cut: jax.Array  # (3, c, 2) the cut ends A, B (esail_jax._model.faults)
    tension_piece: jax.Array  # (c,) tension of each cut's outer piece (0 where there is none)
    plasma: jax.Array  # (3,) solar wind speed (m/s), electron density (m^-3), temperature (eV) at the hub
    multipliers: jax.Array  # (6,) hub constraint multipliers


def wind_at(t, sun_pos, p, model):
    """Solar wind velocity (3,) m/s and the plasma (3,) ``[speed, density, temperature]`` at ``sun_pos`` (3,) m.

    ``model`` is ``environment.wind_model`` (:mod:`esail_jax._model.solar_wind`); density
    and temperature are scaled from 1 au to ``|sun_pos|``.
    """
    speed, n_1au, t_1au = solar_wind.conditions(t, p, model)
    density, temp = environment.plasma_at(sun_pos, n_1au, t_1au, p.temperature_scaling)
    wind = speed * solar_wind.direction(unit(sun_pos), p)
    return wind, jnp.stack([speed, density, temp])


def _thrust_loads(xa, xb, wind, plasma, volts, p):
    """Consistent thrust on the charged main tethers (27)-(28), per element end (3, m, Ne), the same at both.

    ``xa``, ``xb`` (3, m, Ne) the elements' end nodes.
    ``wind`` (3,) and ``plasma`` (3,) (:func:`wind_at`) are taken at the hub
    CM: across a 10 km sail at 1 au they vary by ~1e-7 relative. ``volts``
    is a scalar or per tether (m, 1). The load is uniform along each element
    and acts over its current length; half goes to each node (exact
    consistent integration).
    """
    dx = xb - xa
    length = tether.length(dx)
    tangent = unit(dx)
    f = environment.thrust_per_length(
        tangent, wind[:, None, None], plasma[1], plasma[2], volts, p.main_radius, p.thrust_coefficient
    )
    return 0.5 * p.thrust * f * length


def main_stiffness(system):
    """Main element rest lengths (m, Ne) m and E A N; reeled elements (zero length) get no stiffness."""
    l0, ea = system.l0_main, system.ea_main
    if not system.structure.deployment:
        return l0, ea
    return jnp.where(l0 > 0, l0, 1.0), ea * (l0 > 0)


def main_element_ends(system, main, cut):
    """The main elements' end nodes ``(xa, xb)`` (3, m, Ne) with the cuts in effect, and the cuts' outer
    pieces' ``(pa, pb)`` (3, c): :func:`esail_jax._model.faults.element_ends`, or the chains' own without cuts."""
    if not system.structure.cuts:
        return ends(main), (cut[:, :, 0], cut[:, :, 1])
    return element_ends(main, cut, system.faults)


def piece_stiffness(system):
    """The cuts' outer pieces' rest lengths (c,) m and E A (c,) N (none where a piece does not exist)."""
    l0 = system.l0_piece
    return jnp.where(l0 > 0, l0, 1.0), system.ea_main * (l0 > 0)


def element_forces(system, main, main_d, aux, aux_d, cut, cut_d):
    """The tethers' internal forces (elastic and damping, tension only) on both ends of every element.

    ``main``, ``main_d``: main-tether node positions and velocities (3, m, Ne+1)
    m, m/s; ``aux``, ``aux_d``: the aux tethers' (3, m, Na+1); ``cut``,
    ``cut_d``: the cut ends (3, c, 2). Returns ``(main_a, main_b),
    tension_main, (aux_a, aux_b), tension_aux, (piece_a, piece_b),
    tension_piece``: forces (3, m, Ne) N on each element's first and second
    node, tensions (m, Ne) N, and the same of the cuts' outer pieces (3, c),
    (c,); without an aux ring the aux forces are ``None`` and its tensions
    (0, Na). The one kernel of the elastic force: the vector field, ``W``
    and the starts all use it.
    """
    s, p = system.structure, system.params
    sw = system.smooth_width
    l0_main, ea_main = main_stiffness(system)
    (xa, xb), (pa, pb) = main_element_ends(system, main, cut)
    (va, vb), (pva, pvb) = main_element_ends(system, main_d, cut_d)
    args = (xa, xb, va, vb, l0_main, ea_main, p.main_damping, sw)
    main_ends, tension_main = tether.internal_forces(*args), tether.tension(*args)
    args = (pa, pb, pva, pvb, *piece_stiffness(system), p.main_damping, sw)
    piece_ends, tension_piece = tether.internal_forces(*args), tether.tension(*args)
    if not s.aux:
        return main_ends, tension_main, (None, None), jnp.zeros((0, s.aux_elements)), piece_ends, tension_piece
    args = (*ends(aux), *ends(aux_d), system.l0_aux, system.ea_aux, p.aux_damping, sw)
    return main_ends, tension_main, tether.internal_forces(*args), tether.tension(*args), piece_ends, tension_piece


def main_nodal(system, fa, fb, ga, gb):
    """Nodal forces of the main chains (3, m, Ne+1) and the cut ends (3, c, 2) from element end forces
    (``fa``, ``fb`` (3, m, Ne); ``ga``, ``gb`` (3, c) on the outer pieces)."""
    if not system.structure.cuts:
        return chain_forces(fa, fb), None
    return gather_forces(fa, fb, ga, gb, system.faults)


def elastic_force(q, qd, system):
    """Generalized force (3, n) N of the tethers' internal forces alone (no environment, no control).

    ``q``, ``qd``: coordinates (3, n) m and their rates m/s; with ``qd = 0``
    the elastic force at rest.
    """
    s = system.structure
    ph, main, aux = nodes(q, s, system.anchor_coeffs, system.active)
    _, main_d, aux_d = nodes(qd, s, system.anchor_coeffs, system.active)
    main_ends, _, aux_ends, _, piece_ends, _ = element_forces(system, main, main_d, aux, aux_d,
                                                             cut_points(q, s), cut_points(qd, s))
    f_aux = chain_forces(*aux_ends) if s.aux else jnp.zeros_like(aux)
    f_main, f_cut = main_nodal(system, *main_ends, *piece_ends)
    return scatter(jnp.zeros_like(ph), f_main, f_aux, s, system.anchor_coeffs, system.active, f_cut)


def growth_flux(chain_d, rate_a, rate_b, rho, lumped):
    """Momentum brought by tether leaving a reel into growing elements, per element end ``(fa, fb)`` (3, t, e) N.

    An element's rest length grows by ``rate_a`` (m/s) of material joining at
    its first end with that end's velocity and ``rate_b`` at its second end:
    ``rho (rate_a N(0) v_a + rate_b N(1) v_b) - M_e' v``. With it, momentum and
    angular momentum pass from the reel to the tether exactly.
    """
    va, vb = ends(chain_d)
    k = tether.mass_matrix(1.0, 1.0, lumped)  # M_e per unit mass
    mdot = rho * (rate_a + rate_b)
    fa = rho * rate_a * va - mdot * (k[0, 0] * va + k[0, 1] * vb)
    fb = rho * rate_b * vb - mdot * (k[1, 0] * va + k[1, 1] * vb)
    return fa, fb


@jax.jit
def evaluate(t, state, system):
    """All forces, the constraint solve and the accelerations at time ``t`` (s)."""
    system = system.at(t)
    s, p = system.structure, system.params
    q, qd = state.q, state.qd
    deployed = system.active
    ref_pos, ref_vel = environment.reference_orbit(t, p.sun_distance, MU_SUN, p.gravity)

    with jax.named_scope("kinematics"):
        ph, main, aux = nodes(q, s, system.anchor_coeffs, deployed)
        phd, main_d, aux_d = nodes(qd, s, system.anchor_coeffs, deployed)
        cut, cut_d = cut_points(q, s), cut_points(qd, s)
        frame = hub.frame(ph, system.d)
        omega = hub.angular_velocity(ph, phd, system.d)
        ru, ru_d = main[:, :, -1] - ph[:, :1], main_d[:, :, -1] - phd[:, :1]
        in_sail = system.faults.in_sail if s.faults else None
        n = spin_normal(ru, frame[:, 0], in_sail)
        w_t = sail_spin_rate(ru, ru_d, system.ru_mass if in_sail is None else system.ru_mass * in_sail, n)

    with jax.named_scope("tether_forces"):
        (main_a, main_b), tension_main, (aux_a, aux_b), tension_aux, (piece_a, piece_b), tension_piece = \
            element_forces(system, main, main_d, aux, aux_d, cut, cut_d)

    with jax.named_scope("environment"):  # element loads are summed, then gathered to nodes once
        tidal = p.gravity * environment.tidal_tensor(ref_pos, MU_SUN)
        sun_pos = ref_pos + ph[:, 0]
        wind, plasma = wind_at(t, sun_pos, p, s.wind_model)
        if s.voltage_law == "constant":
            volts = p.voltage
            voltages = jnp.full(s.count, p.voltage)
        else:
            voltages = voltage.tether_voltages(s.voltage_law, t, ru, ru_d, system.ru_mass, n, w_t, unit(sun_pos),
                                               frame[:, 1], wind, plasma, p, s.smooth_saturation)
            volts = voltages[:, None]
        if s.faults:  # a lost voltage; no charge beyond a cut
            voltages = jnp.where(system.faults.volt_lost > 0, system.faults.volt_value, voltages)
            volts = voltages[:, None] * system.faults.powered
        thrust_half = _thrust_loads(*main_element_ends(system, main, cut)[0], wind, plasma, volts, p)
        thrust_nodes = chain_forces(thrust_half, thrust_half)
        main_a, main_b = main_a + thrust_half, main_b + thrust_half
        if s.deployment:
            grow_a, grow_b = growth_flux(main_d, system.l0_main_rate, 0.0, p.main_linear_density, s.main_lumped)
            main_a, main_b = main_a + grow_a, main_b + grow_b
            if s.aux:
                rate_a = system.aux_rate_a
                grow_a, grow_b = growth_flux(aux_d, rate_a, system.l0_aux_rate - rate_a, p.aux_linear_density,
                                             s.aux_lumped)
                aux_a, aux_b = aux_a + grow_a, aux_b + grow_b
        f_main, f_cut = main_nodal(system, main_a, main_b, piece_a, piece_b)
        f_aux = chain_forces(aux_a, aux_b) if s.aux else jnp.zeros_like(aux)

    with jax.named_scope("control"):
        f_hub = jnp.zeros_like(ph)  # gravity is G q below, so only control acts on the hub points
        active = jnp.where((t >= p.control_start) & (t < p.control_stop), 1.0, 0.0)
        x_b = frame[:, 0]
        tau_c = jnp.zeros(3)
        f_ru = jnp.zeros((3, s.count))
        if s.control_mode in ("hub", "hub+remote"):
            w_c = omega @ x_b
            torque = saturate(p.gain_hub * (p.desired_spin_rate - w_c), p.max_torque, s.smooth_saturation)
            tau_c = active * torque * x_b
            f_hub = f_hub + hub.torque_force(tau_c, ph)
        if s.control_mode == "hub+remote":
            force = saturate(p.gain_remote * (p.desired_spin_rate - w_t), p.max_force, s.smooth_saturation)
            f_ru = active * force * unit(jnp.cross(n[:, None], ru, axis=0))
        if s.faults:  # units out of the sail are not controlled; a stuck thruster pushes at its frozen force
            fl = system.faults
            stuck = fl.stuck * fl.stuck_force * unit(jnp.cross(n[:, None], ru, axis=0))
            f_ru = f_ru * fl.in_sail * (1.0 - fl.stuck) + stuck
        if s.control_mode == "hub+remote" or s.faults:
            f_main = f_main.at[:, :, -1].add(f_ru)
        tau_n = jnp.zeros(3)
        if s.nutation_damping:  # a torque against the hub's angular velocity across its axis
            w_perp = omega - (omega @ x_b) * x_b
            rate = tether.length(w_perp)
            size = saturate(p.gain_nutation * rate, p.max_nutation_torque, s.smooth_saturation)
            tau_n = -size * unit(w_perp)
            f_hub = f_hub + hub.torque_force(tau_n, ph)

    with jax.named_scope("constraint_solve"):
        force = scatter(f_hub, f_main, f_aux, s, system.anchor_coeffs, deployed, f_cut)
        part, a0_hub = split_solve(system, force)
        gravity = small_matmul(tidal, q)  # M^-1 (M G q) = G q
        a0_hub = a0_hub + gravity[:, :4]
        jac = hub.constraint_jacobian(ph)
        schur = hub.constraint_schur(jac, hub_block(system))
        beta = p.constraint_stabilization
        rhs = (
            hub.jacobian_action(jac, a0_hub)
            + hub.constraint_curvature(phd)
            + 2.0 * beta * hub.jacobian_action(jac, phd)
            + beta**2 * hub.constraints(ph, system.d)
        )
        lam = hub.schur_solve(schur, rhs)
        accel = finish_solve(system, part, hub.jacobian_transpose_action(jac, lam)) + gravity
        if s.deployment:  # reeled nodes stay put (their coordinates are unused)
            m, ne = s.count, s.main_elements
            keep = jnp.tile(system.node_active[1:], m)
            accel = accel.at[:, 4 : 4 + m * ne].multiply(keep)
        if s.cuts:  # cut ends not yet in use stay put
            accel = accel * (1.0 - dormant(s, system.faults))

    with jax.named_scope("reactions"):
        _, main_dd, _ = nodes(accel, s, system.anchor_coeffs, deployed)
        relative = main_dd - small_matmul(tidal, main)  # f_main holds no gravity: M a - M G x
        if s.cuts:
            cut_rel = cut_points(accel, s) - small_matmul(tidal, cut.reshape(3, -1)).reshape(cut.shape)
            inertia = main_mass_action(relative, cut_rel, system.l0_main, system.l0_piece, system.faults,
                                       p.main_linear_density, s.main_lumped)[0]
        else:
            inertia = chain_mass_action(relative, system.l0_main, p.main_linear_density, s.main_lumped)
        at_anchor = 1.0 - system.node_active.at[0].set(0.0)  # the anchor and the reeled nodes on it
        anchor_force = jnp.sum((f_main - inertia) * at_anchor, axis=2)

    return Evaluation(
        accel=accel, hub=ph, hub_rate=phd, main=main, main_rate=main_d, aux=aux, aux_rate=aux_d,
        ref_pos=ref_pos, ref_vel=ref_vel, tension_main=tension_main, tension_aux=tension_aux,
        thrust_nodes=thrust_nodes, anchor_force=anchor_force, spin_normal=n, sail_spin_rate=w_t,
        control_torque=tau_c, control_force=f_ru, nutation_torque=tau_n, voltage=voltages, plasma=plasma,
        multipliers=lam, cut=cut, tension_piece=tension_piece,
    )


def taut(t, state, system):
    """Which elements are stretched (strain > 0): bool (m Ne + m_aux Na,), main then aux.

    The hard tension switch ``max(eps, 0)`` has its kink where this changes;
    reeled elements count as slack.
    """
    system = system.at(t)
    s = system.structure
    _, main, aux = nodes(state.q, s, system.anchor_coeffs, system.active)
    l0_main, _ = main_stiffness(system)
    out = (tether.strain(*main_element_ends(system, main, cut_points(state.q, s))[0], l0_main) > 0.0) \
        & (system.l0_main > 0)
    if not s.aux:
        return out.ravel()
    return jnp.concatenate([out.ravel(), (tether.strain(*ends(aux), system.l0_aux) > 0.0).ravel()])


def vector_field(t, state, system):
    """diffrax vector field: ``d/dt (q, q') = (q', q'')``."""
    return State(state.qd, evaluate(t, state, system).accel)


@jax.jit
def project(state, system, t=0.0):
    """Project a state back onto the hub constraints (mass-weighted, one Newton step each).

    ``dq = -M^-1 J^T S^-1 Phi`` then ``dq' = -M^-1 J^T S^-1 J q'`` with the
    Schur complement ``S = J M^-1 J^T``: this removes the integrator's drift
    (quadratically: 1e-7 -> 1e-14), so the residual stays at round-off.
    ``t`` (s) matters only for a deploying sail, whose mass changes.
    """
    system = system.at(t)
    q, qd = state.q, state.qd
    minv_hh, rows = hub_block(system), hub_rows(system)

    def correction(p, residual):
        jac = hub.constraint_jacobian(p)
        lam = hub.schur_solve(hub.constraint_schur(jac, minv_hh), residual)
        return small_matmul(hub.jacobian_transpose_action(jac, lam), rows)

    q = q - correction(q[:, :4], hub.constraints(q[:, :4], system.d))
    qd = qd - correction(q[:, :4], hub.constraint_rate(q[:, :4], qd[:, :4]))
    return State(q, qd)
