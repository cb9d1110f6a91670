"""What a run reports at each saved time (docs/model.md section 9).

:func:`observe` maps one state to a dict of named arrays (SI units, body-frame
quantities in the hub frame ``ObXbYbZb``); :mod:`esail_jax._io.variables`
(``DIMS``, ``UNITS``, ``DESCRIPTIONS``) describes them for the result file.
"""

import jax
import jax.numpy as jnp

from . import environment, hub, tether
from .constants import MU_SUN
from .dynamics import evaluate, main_element_ends, main_stiffness, piece_stiffness, unit
from .mass import chain_mass_action, main_mass_action



def _angle(u, v):
    """Angle (rad) between unit vectors ``u`` and ``v`` (3,): ``atan2(|u x v|, u . v)``.

    Full precision near 0 and pi, where ``arccos(u . v)`` resolves only ~1e-8 rad
    (1e-2 of a nutation of 1e-6 rad); the gradient is finite (zero) where the
    vectors are parallel.
    """
    c = jnp.cross(u, v)
    s2 = c @ c
    return jnp.arctan2(jnp.where(s2 > 0, jnp.sqrt(jnp.where(s2 > 0, s2, 1.0)), 0.0), u @ v)


def _chain_potential(chain, l0, rho, tidal):
    """Tidal potential (J) of a chain, ``-1/2 sum_ab M_ab x_a . G x_b`` (consistent with the force)."""
    gx = jnp.einsum("ij,jte->ite", tidal, chain)
    return -0.5 * jnp.sum(chain * chain_mass_action(gx, l0, rho, False))


def _main_potential(ev, system, tidal):
    """Tidal potential (J) of the main chains, the cuts' ends and outer pieces included."""
    p = system.params
    if not system.structure.cuts:
        return _chain_potential(ev.main, system.l0_main, p.main_linear_density, tidal)
    gx = jnp.einsum("ij,jte->ite", tidal, ev.main)
    gc = jnp.einsum("ij,jce->ice", tidal, ev.cut)
    f_main, f_cut = main_mass_action(gx, gc, system.l0_main, system.l0_piece, system.faults,
                                     p.main_linear_density, False)
    return -0.5 * (jnp.sum(ev.main * f_main) + jnp.sum(ev.cut * f_cut))


def _relative_potential_many(ref, x):
    """``phi(ref + x) - phi(ref)`` for x (3, ...)."""
    r = jnp.sqrt(ref @ ref)
    y = ref.reshape((3,) + (1,) * (x.ndim - 1)) + x
    rho = jnp.sqrt(jnp.sum(y * y, axis=0))
    dot = jnp.tensordot(ref, x, axes=(0, 0))
    rho_minus_r = (2.0 * dot + jnp.sum(x * x, axis=0)) / (r + rho)
    return MU_SUN * rho_minus_r / (r * rho)


def energy(ev, state, system):
    """Total mechanical energy (J) less the reference orbit's constant part."""
    s, p = system.structure, system.params
    q, qd = state.q, state.qd
    kinetic = 0.5 * jnp.sum(qd * system.mass_action(qd))
    momentum = qd @ system.first_moments
    sw = system.smooth_width
    (xa, xb), (pa, pb) = main_element_ends(system, ev.main, ev.cut)
    strain = jnp.sum(tether.strain_energy(xa, xb, *main_stiffness(system), sw))
    if s.cuts:
        strain = strain + jnp.sum(tether.strain_energy(pa, pb, *piece_stiffness(system), sw))
    if s.aux:
        strain = strain + jnp.sum(
            tether.strain_energy(ev.aux[:, :, :-1], ev.aux[:, :, 1:], system.l0_aux, system.ea_aux, sw)
        )
    ref = ev.ref_pos
    tidal = environment.tidal_tensor(ref, MU_SUN)
    grav = _main_potential(ev, system, tidal)
    grav = grav + jnp.sum(system.ru_mass * _relative_potential_many(ref, ev.main[:, :, -1]))
    if s.aux:
        grav = grav + _chain_potential(ev.aux, system.l0_aux, p.aux_linear_density, tidal)
    grav = grav + p.hub_mass * environment.relative_potential(ref, q[:, 0], MU_SUN)
    a = hub.frame(ev.hub, system.d)
    grav = grav + hub.gravity_gradient_potential(ref + q[:, 0], a, system.inertia_b, MU_SUN)
    return kinetic + ev.ref_vel @ momentum + strain + p.gravity * grav


def total_mass(system):
    """Mass (kg) of the whole system: hub, tethers, remote units and reels."""
    return jnp.sum(system.first_moments * _point_mask(system))


def system_cm(q, system):
    """Centre of mass (3,) of the whole system from coordinates ``q`` (3, n) relative to the reference orbit.

    Positions give its position (m), rates ``q'`` its velocity (m/s).
    """
    return q @ system.first_moments / total_mass(system)


def sun_distance(ref, x, r0):
    """``(|ref + x|, |ref + x| - r0)`` (m) of a point ``x`` (3,) relative to the reference orbit ``ref`` (3,).

    The increment is computed without cancellation (``|ref + x|^2 - r0^2``
    expanded with ``|ref|^2 - r0^2 = (ref - ref0) . (ref + ref0)``,
    ``ref0 = [r0, 0, 0]`` the reference orbit's start), so a millimetre is
    resolved at 1 au.
    """
    ref0 = jnp.stack([r0, 0.0, 0.0])
    pos = ref + x
    dist = jnp.sqrt(pos @ pos)
    ref_sq = (ref - ref0) @ (ref + ref0)
    return dist, (ref_sq + 2.0 * (ref @ x) + x @ x) / (dist + r0)


def angular_momentum(state, system):
    """Angular momentum (3,) about the system CM: ``sum_ab M_ab q_a x q'_b - m x_cm x v_cm``."""
    q, qd = state.q, state.qd
    h = jnp.sum(jnp.cross(q, system.mass_action(qd), axis=0), axis=1)
    x_cm, v_cm = system_cm(q, system), system_cm(qd, system)
    return h - total_mass(system) * jnp.cross(x_cm, v_cm)


def sail_first_moment(ev, system):
    """The sail's mass (kg) and first moment (3,) kg m about the hub CM: every main and aux element's mass
    halved onto its two ends (the cuts' ends and outer pieces included), and the remote units; the hub is
    left out."""
    p = system.params
    cm = ev.hub[:, 0]
    (xa, xb), (pa, pb) = main_element_ends(system, ev.main - cm[:, None, None], ev.cut - cm[:, None, None])
    half = 0.5 * p.main_linear_density * system.l0_main
    first = jnp.sum(half * (xa + xb), axis=(1, 2))
    first = first + jnp.sum(0.5 * p.main_linear_density * system.l0_piece * (pa + pb), axis=1)
    first = first + (ev.main[:, :, -1] - cm[:, None]) @ system.ru_mass
    mass = 2.0 * jnp.sum(half) + p.main_linear_density * jnp.sum(system.l0_piece) + jnp.sum(system.ru_mass)
    if system.structure.aux:
        half_aux = 0.5 * p.aux_linear_density * system.l0_aux
        rel = ev.aux - cm[:, None, None]
        first = first + jnp.sum(half_aux * (rel[:, :, :-1] + rel[:, :, 1:]), axis=(1, 2))
        mass = mass + 2.0 * jnp.sum(half_aux)
    return mass, first


def _point_mask(system):
    """1 for position-like coordinates, 0 for the hub directions ``u``, ``v``."""
    return jnp.ones(system.structure.n_points).at[2:4].set(0.0)


def _in_both_frames(x, cm, a):
    """Points ``x`` (3, ...) relative to the hub CM ``cm`` (3,): hub-frame and inertial components (..., 3), m."""
    inertial = jnp.moveaxis(x - cm.reshape((3,) + (1,) * (x.ndim - 1)), 0, -1)
    return inertial @ a, inertial


def shape(ev, system, a, sun_dir):
    """The sail's shape: every node's position (m) relative to the hub CM, in the hub frame (``*_b``) and
    along the inertial axes; the hub frame ``a`` (3, 3) (columns: the body axes); the Sun's direction (3,).

    Main chains ``node_position*`` (m, Ne+1, 3), aux chains ``aux_node_position*`` (m, Na+1, 3) with the
    ring, the cut ends ``cut_end_position*`` (c, 2, 3) and ``cut_place`` (c, 3): the severed tether and
    element and whether an outer piece exists (``B`` in use), each -1, -1, 0 before the cut.
    """
    s, cm = system.structure, ev.hub[:, 0]
    out = {}
    out["node_position_b"], out["node_position"] = _in_both_frames(ev.main, cm, a)
    if s.aux:
        out["aux_node_position_b"], out["aux_node_position"] = _in_both_frames(ev.aux, cm, a)
    if s.cuts:
        out["cut_end_position_b"], out["cut_end_position"] = _in_both_frames(ev.cut, cm, a)
        hit = system.faults.hit  # (c, m, Ne): the severed element, 0 before the cut
        on = jnp.sum(hit, axis=(1, 2))
        tether = jnp.einsum("cte,t->c", hit, jnp.arange(s.count, dtype=jnp.float64))
        element = jnp.einsum("cte,e->c", hit, jnp.arange(s.main_elements, dtype=jnp.float64))
        out["cut_place"] = jnp.stack([jnp.where(on > 0, tether, -1.0), jnp.where(on > 0, element, -1.0),
                                      system.faults.inside * on], axis=1)
    out["hub_frame"] = a
    out["sun_direction"] = -sun_dir
    return out


@jax.jit
def observe(t, state, system):
    """All observables at time ``t`` (s) for ``state``: a dict of arrays (see :data:`esail_jax._io.variables.DIMS`)."""
    ev = evaluate(t, state, system)
    system = system.at(t)
    p = system.params
    q, qd = state.q, state.qd
    a = hub.frame(ev.hub, system.d)
    cm = ev.hub[:, 0]
    pos = ev.ref_pos + cm
    x_cm = system_cm(q, system)
    dist, increment = sun_distance(ev.ref_pos, x_cm, p.sun_distance)
    hub_dist, hub_increment = sun_distance(ev.ref_pos, cm, p.sun_distance)

    omega = hub.angular_velocity(ev.hub, ev.hub_rate, system.d)
    omega_dot = hub.angular_acceleration(ev.hub, ev.accel[:, :4], system.d)

    anchors = ev.main[:, :, 0] - cm[:, None]
    r_b = a.T @ anchors
    t_b = a.T @ ev.anchor_force
    cross = r_b[1] * t_b[2] - r_b[2] * t_b[1]
    dot = r_b[1] * t_b[1] + r_b[2] * t_b[2]
    libration = jnp.arctan(cross / jnp.where(dot == 0, 1.0, dot)) * (dot != 0)

    deployed = system.l0_main[0] > 0
    root = (jnp.cumsum(deployed) == 1) & deployed  # the element at the anchor
    rel_main = ev.main - cm[:, None, None]
    mass, first = sail_first_moment(ev, system)
    r_cm_b = a.T @ (first / mass)

    force = jnp.sum(ev.thrust_nodes, axis=(1, 2))
    moment = jnp.sum(jnp.cross(rel_main, ev.thrust_nodes, axis=0), axis=(1, 2))
    f2 = force @ force
    r_ct = jnp.where(f2 > 0, jnp.cross(force, moment) / jnp.where(f2 > 0, f2, 1.0), 0.0)
    force_b, r_ct_b = a.T @ force, a.T @ r_ct

    n = ev.spin_normal
    chord = ev.main[:, :, -1] - ev.main[:, :, 0]
    coning = jnp.arcsin(jnp.clip((n @ chord) / jnp.sqrt(jnp.sum(chord * chord, axis=0)), -1.0, 1.0))
    sun_dir = unit(pos)
    ph, phd = ev.hub, ev.hub_rate
    ru = ev.main[:, :, -1] - cm[:, None]
    spin_dir = unit(jnp.cross(n[:, None], ru, axis=0))
    shapes = shape(ev, system, a, sun_dir) if system.structure.save_shape else {}
    return {
        "sun_distance": dist,
        "sun_distance_increment": increment,
        "hub_sun_distance": hub_dist,
        "hub_sun_distance_increment": hub_increment,
        "hub_omega_b": a.T @ omega,
        "hub_omega_dot_b": a.T @ omega_dot,
        "hub_spin_rate": omega @ a[:, 0],
        "libration_angle": libration,
        "tension_main": jnp.sum(ev.tension_main * root, axis=1),
        "tension_main_max": jnp.max(ev.tension_main, axis=1),
        "tension_aux": jnp.max(ev.tension_aux, axis=1, initial=0.0),
        "anchor_force_b": t_b.T,
        "thrust_b": force_b,
        "r_cm_b": r_cm_b,
        "r_ct_b": r_ct_b,
        "torque_thrust_b": jnp.cross(r_ct_b - r_cm_b, force_b),
        "torque_tension_b": jnp.sum(jnp.cross(r_b, t_b, axis=0), axis=1),
        "spin_rate": ev.sail_spin_rate,
        "nutation_angle": _angle(a[:, 0], n),
        "coning_angle": coning,
        "coning_angle_mean": jnp.mean(coning),
        "sun_side": jnp.sign(n @ sun_dir),
        "sail_angle": _angle(n, sun_dir),
        "energy": energy(ev, state, system),
        "angular_momentum": angular_momentum(state, system),
        "linear_momentum": qd @ system.first_moments,
        "constraint_residual": jnp.stack(
            [
                jnp.max(jnp.abs(hub.constraints(ph, system.d))),
                jnp.max(jnp.abs(hub.constraint_rate(ph, phd))),
            ]
        ),
        "control_torque": ev.control_torque @ a[:, 0],
        "control_force": jnp.sum(ev.control_force * spin_dir, axis=0),
        "tether_length_main": jnp.sum(system.l0_main, axis=1) + system.l0_piece @ jnp.sum(system.faults.hit, axis=2),
        "tension_cut": ev.tension_piece,
        "remote_unit_distance": jnp.sqrt(jnp.sum(ru * ru, axis=0)),
        "tether_length_aux": jnp.sum(system.l0_aux, axis=1),
        "slack_elements": jnp.sum((ev.tension_main <= 0.0) & (system.l0_main > 0)).astype(jnp.float64),
        "nutation_torque": jnp.sqrt(ev.nutation_torque @ ev.nutation_torque),
        "voltage": ev.voltage,
        "solar_wind_speed": ev.plasma[0],
        "electron_density": ev.plasma[1],
        "electron_temperature": ev.plasma[2],
    } | shapes
