"""The tethers' linearised elastic forces and the condensed solve of a linearly implicit step.

A linearly implicit (Rosenbrock-W) step of ``q' = v``, ``M v' = F(q, v)``
solves, per stage, ``(s I - J) u = r`` with ``s = 1 / (h gamma)`` (1/s) and
``J`` the Jacobian of the tether forces alone:
``J = [[0, I], [M^-1 dF/dq, M^-1 dF/dv]]``. Eliminating ``u_q = (r_q + u_v) / s``
leaves one symmetric positive definite system in the velocities,

    (s^2 M + s C + K) u_v = s M r_v - K r_q,

with ``K = -dF/dq`` and ``C = -dF/dv`` the tethers' tangent stiffness and
damping (:func:`esail_jax.tether.tangent_stiffness`). Thrust, gravity,
control and the hub constraints stay explicit: the axial modes of the
tethers are what limits an explicit step (docs/performance.md).

The system is never formed densely (480 x 480 for the paper's sail, 8 ms
per Cholesky here). Each tether is a chain whose interior nodes couple only
to its neighbours and to the chain's two ends: the hub (through the anchor
coefficients) and a remote unit for a main tether, two remote units for an
auxiliary one. The interiors are factored chain by chain (batched), and
condensed onto the interface of the hub points and the remote units
(3 (4 + m) unknowns), which is factored densely (Schur complement).
"""

import equinox as eqx
import jax
import jax.numpy as jnp

from . import hub, tether
from .dynamics import State, ends, main_stiffness
from .system import chain_forces, nodes, scatter


class ChainSolve(eqx.Module):
    """One kind of tether chain condensed onto its two end nodes.

    ``chol`` (t, 3(e-1), 3(e-1)) lower Cholesky factors of the interiors,
    ``coupling`` (t, 3(e-1), 6) interior-to-ends blocks, ``fill``
    (t, 3(e-1), 6) = interior^-1 coupling, ``ends`` (t, 2, 4 + m) the weights of the
    interface points (hub points, then remote units) at the chain's two end nodes.
    """

    chol: jax.Array
    coupling: jax.Array
    fill: jax.Array
    ends: jax.Array


class Factors(eqx.Module):
    """The factored step matrix of one system: chains, interface, and what its right-hand side needs."""

    main: ChainSolve
    aux: ChainSolve | None
    interface: jax.Array  # (3 (4 + m), 3 (4 + m)) lower Cholesky factor
    stiff_main: jax.Array  # (3, 3, m, Ne) element tangent stiffness (N/m), damping folded in
    stiff_aux: jax.Array  # (3, 3, m_aux, Na)
    shift: jax.Array  # () s = 1 / (h gamma), 1/s


_PAIR = jnp.array([[1.0, -1.0], [-1.0, 1.0]])


def _chain_matrix(stiff, mass_e, tip_mass, shift):
    """Dense step matrix (t, e+1, 3, e+1, 3) of chains: ``s^2 M + s C + K`` on their nodes.

    ``stiff`` (3, 3, t, e) element stiffness, ``mass_e`` (t, e, 2, 2) scalar
    element mass matrices (kg), ``tip_mass`` (t,) point mass on the last node.
    """
    t, e = stiff.shape[2], stiff.shape[3]
    eye = jnp.eye(3)
    block = (jnp.einsum("pq,xyte->tepxqy", _PAIR, stiff)
             + shift**2 * jnp.einsum("tepq,xy->tepxqy", mass_e, eye))
    incidence = jax.nn.one_hot(jnp.arange(e)[:, None] + jnp.arange(2)[None, :], e + 1)  # (e, 2, e+1)
    out = jnp.einsum("epa,tepxqy,eqb->taxby", incidence, block, incidence)
    return out.at[:, -1, :, -1, :].add(shift**2 * tip_mass[:, None, None] * eye)


def _condense(matrix, end_map):
    """Factor a chain's interior and condense it onto its end nodes.

    ``matrix`` (t, e+1, 3, e+1, 3); ``end_map`` (t, 2, g) the interface
    unknowns' (g points) weights at the chain's first and last node.
    Returns the :class:`ChainSolve` and the condensed end matrix (t, 2, 3, 2, 3).
    """
    t, n1 = matrix.shape[0], matrix.shape[1]
    inner = n1 - 2
    at_ends = jnp.array([0, n1 - 1])
    end_block = matrix[:, at_ends][:, :, :, at_ends]  # (t, 2, 3, 2, 3)
    if inner == 0:
        empty = jnp.zeros((t, 0, 6))
        return ChainSolve(jnp.zeros((t, 0, 0)), empty, empty, end_map), end_block
    interior = matrix[:, 1:-1, :, 1:-1, :].reshape(t, 3 * inner, 3 * inner)
    coupling = matrix[:, 1:-1, :, at_ends].reshape(t, 3 * inner, 6)
    chol = jnp.linalg.cholesky(interior)
    fill = jax.scipy.linalg.cho_solve((chol, True), coupling)
    condensed = end_block - jnp.einsum("tia,tib->tab", coupling, fill).reshape(t, 2, 3, 2, 3)
    return ChainSolve(chol, coupling, fill, end_map), condensed


def _interface_rhs(chain, inner_rhs):
    """Interior solves ``y`` (t, 3(e-1)) and their pull on the interface (g, 3)."""
    if chain.chol.shape[1] == 0:
        return inner_rhs, 0.0
    y = jax.scipy.linalg.cho_solve((chain.chol, True), inner_rhs[..., None])[..., 0]
    pull = jnp.einsum("tia,ti->ta", chain.coupling, y).reshape(-1, 2, 3)
    return y, jnp.einsum("tag,tax->gx", chain.ends, pull)


def _back(chain, y, interface_u):
    """Interior unknowns (t, e-1, 3) from the interface solution (g, 3)."""
    t = y.shape[0]
    if chain.chol.shape[1] == 0:
        return y.reshape(t, 0, 3)
    at_ends = jnp.einsum("tag,gx->tax", chain.ends, interface_u).reshape(t, 6)
    return (y - jnp.einsum("tia,ta->ti", chain.fill, at_ends)).reshape(t, -1, 3)


def _element_stiffness(chain, chain_d, l0, ea, damping, shift, smooth_width):
    return tether.tangent_stiffness(*ends(chain), *ends(chain_d), l0, ea, damping, shift, smooth_width)


def _element_masses(l0, rho, lumped):
    return jax.vmap(jax.vmap(lambda l: tether.mass_matrix(rho, l, lumped)))(l0)


def factor(t, y, system, shift):
    """Factor the step matrix of ``system`` (not deploying) at state ``y`` and ``shift`` = 1/(h gamma) (1/s)."""
    s, p = system.structure, system.params
    m = s.count
    ph, main, aux = nodes(y.q, s, system.anchor_coeffs)
    _, main_d, aux_d = nodes(y.qd, s, system.anchor_coeffs)
    sw = system.smooth_width
    l0_main, ea_main = main_stiffness(system)
    stiff_main = _element_stiffness(main, main_d, l0_main, ea_main, p.main_damping, shift, sw)
    mass_main = _element_masses(system.l0_main, p.main_linear_density, s.main_lumped)
    g = 4 + m
    main_ends = jnp.zeros((m, 2, g)).at[:, 0, :4].set(system.anchor_coeffs.T)
    main_ends = main_ends.at[jnp.arange(m), 1, 4 + jnp.arange(m)].set(1.0)
    main_solve, condensed = _condense(_chain_matrix(stiff_main, mass_main, system.ru_mass, shift), main_ends)
    interface = jnp.einsum("iag,iaxby,ibh->gxhy", main_ends, condensed, main_ends)
    mass_hub = hub.mass_matrix(p.hub_mass, p.hub_radius, p.hub_height, system.d)
    interface = interface.at[:4, :, :4, :].add(shift**2 * jnp.einsum("pr,xy->pxry", mass_hub, jnp.eye(3)))
    aux_solve, stiff_aux = None, jnp.zeros((3, 3, 0, s.aux_elements))
    if s.aux:
        stiff_aux = _element_stiffness(aux, aux_d, system.l0_aux, system.ea_aux, p.aux_damping, shift, sw)
        mass_aux = _element_masses(system.l0_aux, p.aux_linear_density, s.aux_lumped)
        ring = 4 + jnp.arange(m)
        aux_ends = jnp.zeros((m, 2, g)).at[jnp.arange(m), 0, ring].set(1.0)
        aux_ends = aux_ends.at[jnp.arange(m), 1, jnp.roll(ring, -1)].add(1.0)
        aux_solve, condensed = _condense(_chain_matrix(stiff_aux, mass_aux, jnp.zeros(m), shift), aux_ends)
        interface = interface + jnp.einsum("iag,iaxby,ibh->gxhy", aux_ends, condensed, aux_ends)
    interface = jnp.linalg.cholesky(interface.reshape(3 * g, 3 * g))
    return Factors(main_solve, aux_solve, interface, stiff_main, stiff_aux, jnp.asarray(shift))


def stiffness_action(x, factors, system):
    """``K x`` (3, n) N: the tethers' tangent stiffness (damping folded in) on coordinates ``x`` (3, n) m."""
    s = system.structure

    def chain_action(chain, stiff):
        xa, xb = ends(chain)
        fb = jnp.einsum("xyte,yte->xte", stiff, xb - xa)
        return chain_forces(-fb, fb)

    _, main, aux = nodes(x, s, system.anchor_coeffs)
    f_main = chain_action(main, factors.stiff_main)
    f_aux = chain_action(aux, factors.stiff_aux) if s.aux else jnp.zeros_like(aux)
    return scatter(jnp.zeros((3, 4)), f_main, f_aux, s, system.anchor_coeffs)


def velocity_solve(factors, b, system):
    """``u`` (3, n) with ``(s^2 M + s C + K) u = b`` (3, n), by condensation onto the interface."""
    s = system.structure
    m, ne, na = s.count, s.main_elements, s.aux_elements
    free = b[:, 4 : 4 + m * ne].reshape(3, m, ne)
    inner_main = jnp.moveaxis(free[:, :, :-1], 0, -1).reshape(m, -1)
    y_main, pull = _interface_rhs(factors.main, inner_main)
    rhs = jnp.concatenate([b[:, :4], free[:, :, -1]], axis=1).T - pull  # (4 + m, 3)
    if s.aux:
        inner_aux = jnp.moveaxis(b[:, 4 + m * ne :].reshape(3, m, na - 1), 0, -1).reshape(m, -1)
        y_aux, pull = _interface_rhs(factors.aux, inner_aux)
        rhs = rhs - pull
    u_if = jax.scipy.linalg.cho_solve((factors.interface, True), rhs.reshape(-1)).reshape(-1, 3)
    main_inner = _back(factors.main, y_main, u_if)  # (m, Ne-1, 3)
    main_free = jnp.concatenate([main_inner, u_if[4:, None, :]], axis=1)  # (m, Ne, 3)
    parts = [u_if[:4].T, jnp.moveaxis(main_free, -1, 0).reshape(3, -1)]
    if s.aux:
        parts.append(jnp.moveaxis(_back(factors.aux, y_aux, u_if), -1, 0).reshape(3, -1))
    return jnp.concatenate(parts, axis=1)


def solve(factors, r, system):
    """``u`` with ``(s I - J) u = r`` for a :class:`State`-shaped ``r`` (the stage equation)."""
    shift = factors.shift
    b = shift * (r.qd @ system.mass) - stiffness_action(r.q, factors, system)
    u_v = velocity_solve(factors, b, system)
    return State((r.q + u_v) / shift, u_v)
