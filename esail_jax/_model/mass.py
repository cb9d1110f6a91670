"""The mass operators: the kinetic-energy form element by element, and the solve with the factored inverse.

``M`` is assembled from element mass matrices (consistent or lumped), the
hub's NCF mass matrix and the point masses (remote units, reels);
:func:`mass_solve` applies the inverse that ``assemble`` factors once per
solve (per deployment segment, with the low-rank moving part of a
deploying sail).
"""

import equinox as eqx
import jax
import jax.numpy as jnp

from . import hub, tether
from .faults import dormant, element_ends, gather_forces
from .gather import chain_forces, cut_points, nodes, scatter
from .smallops import small_matmul

__all__ = ["MassParts", "block_diagonal", "chain_mass_action", "element_mass_action", "element_masses",
           "finish_solve", "first_moments", "hub_block", "hub_rows", "inverse", "main_mass_action", "mass_action", "mass_solve", "mode_count",
           "split_solve"]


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


def _end_mass_action(xa, xb, me):
    """``M_e @ [xa, xb]`` at both ends for element mass matrices ``me`` (..., 2, 2) and ends (k, ...)."""
    return (me[None, ..., 0, 0] * xa + me[None, ..., 0, 1] * xb, me[None, ..., 1, 0] * xa + me[None, ..., 1, 1] * xb)


def main_mass_action(main, points, l0, l0_piece, faults, rho, lumped):
    """``M @ x`` of the main chains with the cuts in effect: main nodes (k, m, Ne+1) and cut ends (k, c, 2).

    ``main`` (k, m, Ne+1), ``points`` (k, c, 2) the cut ends; ``l0`` (m, Ne)
    and ``l0_piece`` (c,) the rest lengths after the cuts (an outer piece
    that does not exist has length 0, so no mass).
    """
    (xa, xb), (pa, pb) = element_ends(main, points, faults)
    fa, fb = _end_mass_action(xa, xb, element_masses(l0, rho, lumped))
    me_piece = jax.vmap(lambda length: tether.mass_matrix(rho, length, lumped))(l0_piece)
    ga, gb = _end_mass_action(pa, pb, me_piece)
    return gather_forces(fa, fb, ga, gb, faults)


class MassParts(eqx.Module):
    """What the mass matrix is built from: hub, element rest lengths and point masses.

    Rest lengths (m), point masses (kg) or, for the time derivative of a
    deploying sail's mass matrix, their rates (m/s, kg/s).
    """

    structure: object = eqx.field(static=True)  # a system.Structure
    params: object  # a system.Params
    d: jax.Array  # hub axis-point distance (m)
    anchor_coeffs: jax.Array  # (4, m)
    l0_main: jax.Array  # (m, Ne)
    l0_aux: jax.Array  # (m_aux, Na)
    ru_mass: jax.Array  # (m,)
    reel_mass: jax.Array  # (m,)
    node_active: jax.Array  # (Ne+1,)
    faults: object = None  # the faults in effect (esail_jax._model.faults.Faults); None: none
    l0_piece: jax.Array = None  # (c,) the cuts' outer pieces (m)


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
    if s.cuts:
        f_main, f_cut = main_mass_action(main, cut_points(q, s), parts.l0_main, parts.l0_piece, parts.faults,
                                         p.main_linear_density, s.main_lumped)
    else:
        f_main, f_cut = chain_mass_action(main, parts.l0_main, p.main_linear_density, s.main_lumped), None
    f_main = f_main.at[:, :, -1].add(parts.ru_mass * main[:, :, -1])
    if s.aux:
        f_aux = chain_mass_action(aux, parts.l0_aux, p.aux_linear_density, s.aux_lumped)
    else:
        f_aux = jnp.zeros_like(aux)
    if active is None:
        out = scatter(f_hub, f_main, f_aux, s, anchor_coeffs, f_cut=f_cut)
        if s.cuts and dummy:  # cut ends not yet in use
            out = out + q * dormant(s, parts.faults)
        return out
    f_main = f_main.at[:, :, 0].add(parts.reel_mass * main[:, :, 0])
    out = scatter(f_hub, f_main, f_aux, s, anchor_coeffs, active)
    k, m, ne = q.shape[0], s.count, s.main_elements
    if not dummy:
        return out
    reeled = q[:, 4 : 4 + m * ne].reshape(k, m, ne) * (1.0 - active[1:])
    return out.at[:, 4 : 4 + m * ne].add(reeled.reshape(k, -1))


def first_moments(parts):
    """First moments (n,) kg: ``M`` applied to a unit translation of every position coordinate."""
    n = parts.structure.n_points
    return mass_action(jnp.ones((1, n)).at[0, 2:4].set(0.0), parts, dummy=False)[0]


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


def block_diagonal(structure):
    """Whether ``M`` is the hub's 4 x 4 block beside a diagonal: every tether of a standing sail without
    cuts lumped (the anchors' lumped masses fall in the hub block, every other node's on the diagonal)."""
    s = structure
    return s.main_lumped and (s.aux_lumped or not s.aux) and not s.deployment and not s.cuts


def split_solve(system, f):
    """``M^-1 f`` (k, n) and its hub columns (k, 4), from which a hub force ``g`` is found (:func:`finish_solve`).

    A dense product with the inverse; where every tether is lumped
    (:func:`block_diagonal`), the hub block's product and a division
    (O(n) against O(n^2): 12 x 20 lumped elements, 244 coordinates). A
    deploying sail's ``M(t)^-1 = M0^-1 + V_r diag(w) V_r^T``: the inverse at
    the segment's start and the ``r`` modes of ``M1`` (few: only the root,
    the remote-unit and the aux end elements change mass), so two thin
    products more.
    """
    if block_diagonal(system.structure):
        inv = system.mass_inv
        part = jnp.concatenate([small_matmul(f[:, :4], inv[:4, :4]), f[:, 4:] * jnp.diagonal(inv)[4:]], axis=1)
    else:
        part = f @ system.mass_inv
    if system.mass_modes.shape[1]:  # a standing sail has none
        part = part + _moving_part(system, f @ system.mass_modes)
    return part, part[:, :4]


def finish_solve(system, part, g=None):
    """``M^-1 (f - [g, 0])`` (k, n) from ``part = M^-1 f`` of :func:`split_solve`; ``g`` (k, 4) a hub force, or none."""
    return part if g is None else part - small_matmul(g, hub_rows(system))


def inverse(system):
    """``M^-1`` (n, n) 1/kg as a dense matrix (at ``system.tau`` for a deploying sail: with its moving part)."""
    inv = system.mass_inv
    if system.mass_modes.shape[1]:
        inv = inv + _moving_part(system, system.mass_modes)
    return inv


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
