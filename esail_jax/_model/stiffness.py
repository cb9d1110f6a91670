"""The tethers' linearised elastic forces and the condensed solve of a linearly implicit step.

A linearly implicit (Rosenbrock-W) step of ``q' = v``, ``M v' = F(q, v)``
solves, per stage, ``(s I - J) u = r`` with ``s = 1 / (h gamma)`` (1/s) and
``J`` the Jacobian of the tether forces, ``J = [[0, I], [M^-1 dF/dq, M^-1 dF/dv]]``,
on the motions the hub's constraints allow. Eliminating ``u_q = (r_q + u_v) / s``
leaves one symmetric positive definite system in the velocities,

    (s^2 M + s C + K) u_v = s M r_v - K r_q,

with ``K = -dF/dq`` and ``C = -dF/dv`` the tethers' tangent stiffness and
damping (:func:`esail_jax._model.tether.tangent_stiffness`), held to the
hub's six constraints as the right-hand side holds the hub (:func:`solve`).
Thrust, gravity and control stay explicit: the axial modes of the tethers
are what limits an explicit step (docs/performance.md). Without the
constraints in ``J`` the hub's Baumgarte rates (``2 beta``, ``beta^2``) are
left explicit, and a step of 1 s on the paper's sail grows its step map's
spectral radius to 1.5 (2 s: 50); without the hub's turning in them, the
hub's spin rate loses 30x its accuracy at small steps.

The system is never formed densely (480 x 480 for the paper's sail, 8 ms
per Cholesky here). Each tether is a chain whose interior nodes couple only
to its neighbours and to the chain's two ends: the hub (through the anchor
coefficients) and a remote unit for a main tether, two remote units for an
auxiliary one. The interiors are eliminated as block-tridiagonal matrices
(3 x 3 blocks, a ``lax.scan`` over the nodes for all chains at once: ~5x
cheaper than XLA:CPU's batched Cholesky), and condensed onto the interface
of the hub points and the remote units (3 (4 + m) unknowns), which is
factored densely (Schur complement).

A deploying sail (docs/model.md section 8) has the same chains: its reeled
nodes keep their unit dummy mass and no coupling, the reel's mass sits on
the anchor, and the root element joins the anchor to the first deployed
node, wherever that is along the chain (a coupling of the chain's first
end to one interior node, or straight to the remote unit while only the
root element is out). Lengths and masses are those at the step's start.
"""

import equinox as eqx
import jax
import jax.numpy as jnp

from . import hub, tether
from .dynamics import State, elastic_force, ends, main_stiffness
from .gather import chain_forces, nodes, scatter
from .mass import element_masses, mass_solve


class ChainSolve(eqx.Module):
    """One kind of tether chain condensed onto its two end nodes (node-major arrays).

    ``pivots`` (e-1, t, 3, 3) the inverted pivot blocks of the block-tridiagonal
    elimination of the interiors, ``off`` (e-2, t, 3, 3) their couplings,
    ``first`` (k, t, 3, 3) the couplings of the chain's first end to its first k
    interior nodes (k = 1, or e-1 on a deploying sail), ``last`` (t, 3, 3) that
    of the last interior node to the chain's second end, ``fill`` (e-1, t, 3, 6) =
    interior^-1 coupling, ``ends`` (t, 2, 4 + m) the weights of the interface
    points (hub points, then remote units) at the chain's two end nodes.
    """

    pivots: jax.Array
    off: jax.Array
    first: jax.Array
    last: jax.Array
    fill: jax.Array
    ends: jax.Array


class Factors(eqx.Module):
    """The factored step matrix of one system: chains, interface, and what its right-hand side needs."""

    main: ChainSolve
    aux: ChainSolve | None
    interface: jax.Array  # (3 (4 + m), 3 (4 + m)) lower Cholesky factor
    constraint: jax.Array  # (6, 4, 3) the hub constraints' Jacobian Phi_q (hub.constraint_jacobian)
    constraint_rate: jax.Array  # (6, 4, 3) 1/s: Phi_q at the hub's velocities, d(Phi_q q')/dq
    row: jax.Array  # (6, 4, 3) the constraint rows of a stage's velocities (:func:`solve`)
    coupling: jax.Array  # (3 (4 + m), 6) interface^-1 Phi_q^T, Phi_q padded to the interface
    schur_inv: jax.Array  # (6, 6) (row interface^-1 Phi_q^T)^-1
    stiff_main: jax.Array  # (3, 3, m, Ne) element tangent stiffness (N/m), damping folded in
    stiff_aux: jax.Array  # (3, 3, m_aux, Na)
    shift: jax.Array  # () s = 1 / (h gamma), 1/s
    time: jax.Array  # () s, where a deploying sail's lengths and masses were taken


def _chain_blocks(stiff, mass_e, tip_mass, shift, from_anchor=None):
    """Block-tridiagonal step matrix ``s^2 M + s C + K`` of chains, node-major.

    ``stiff`` (3, 3, t, e) element stiffness, ``mass_e`` (t, e, 2, 2) scalar
    element mass matrices (kg), ``tip_mass`` (t,) point mass on the last node.
    Returns the diagonal blocks (e+1, t, 3, 3), the blocks (e, t, 3, 3)
    coupling node j (rows) to node j+1 (columns), and the blocks coupling
    node 0 to node j+1: (1, t, 3, 3), node 1 alone, or, with ``from_anchor``,
    (e, t, 3, 3). Element j joins nodes j and j+1, or, where ``from_anchor``
    (e,) is 1 (a deploying sail's root element), nodes 0 and j+1.
    """
    k = jnp.moveaxis(stiff, (2, 3), (1, 0))  # (e, t, 3, 3)
    m = jnp.moveaxis(mass_e, 1, 0)[..., None, None] * jnp.eye(3)  # (e, t, 2, 2, 3, 3)
    pad = jnp.zeros_like(k[:1])
    first_end, second_end = k + shift**2 * m[:, :, 0, 0], k + shift**2 * m[:, :, 1, 1]
    off = shift**2 * m[:, :, 0, 1] - k
    if from_anchor is None:
        diag = jnp.concatenate([first_end, pad]) + jnp.concatenate([pad, second_end])
        anchor = off[:1]
    else:
        w = from_anchor[:, None, None, None]
        diag = jnp.concatenate([first_end * (1.0 - w), pad]) + jnp.concatenate([pad, second_end])
        diag = diag.at[0].add(jnp.sum(w * first_end, axis=0))
        anchor = (off * w).at[0].set(off[0])
        off = off * (1.0 - w)
    diag = diag.at[-1].add(shift**2 * tip_mass[:, None, None] * jnp.eye(3))
    return diag, off, anchor


def _mm(a, b):
    """Batched 3 x 3 (or 3 x k) products, as broadcast sums (they fuse on XLA:CPU)."""
    return jnp.sum(a[..., :, :, None] * b[..., None, :, :], axis=-2)


def _inv3(a):
    """Inverse (..., 3, 3) by cofactors."""
    c = [[a[..., (i + 1) % 3, (j + 1) % 3] * a[..., (i + 2) % 3, (j + 2) % 3]
          - a[..., (i + 1) % 3, (j + 2) % 3] * a[..., (i + 2) % 3, (j + 1) % 3] for j in range(3)] for i in range(3)]
    det = a[..., 0, 0] * c[0][0] + a[..., 0, 1] * c[0][1] + a[..., 0, 2] * c[0][2]
    adj = jnp.stack([jnp.stack([c[j][i] for j in range(3)], -1) for i in range(3)], -2)
    return adj / det[..., None, None]


def _eliminate(diag, off):
    """Inverted pivots (n, t, 3, 3) of the block LDL^T of a block-tridiagonal SPD matrix."""
    def pivot(prev, blocks):
        d, o = blocks
        inv = _inv3(d - _mm(jnp.swapaxes(o, -1, -2), _mm(prev, o)))
        return inv, inv

    first = _inv3(diag[0])
    _, rest = jax.lax.scan(pivot, first, (diag[1:], off))
    return jnp.concatenate([first[None], rest])


def _tridiagonal_solve(pivots, off, b):
    """``x`` with ``A x = b`` for the eliminated matrix; ``b`` (n, t, 3, k)."""
    def forward(prev, xs):
        inv, o, bj = xs
        y = bj - _mm(jnp.swapaxes(o, -1, -2), _mm(inv, prev))
        return y, y

    _, ys = jax.lax.scan(forward, b[0], (pivots[:-1], off, b[1:]))
    y = jnp.concatenate([b[:1], ys])
    last = _mm(pivots[-1], y[-1])

    def backward(nxt, xs):
        inv, o, yj = xs
        x = _mm(inv, yj - _mm(o, nxt))
        return x, x

    _, xs = jax.lax.scan(backward, last, (pivots[:-1], off, y[:-1]), reverse=True)
    return jnp.concatenate([xs, last[None]])


def _condense(diag, off, anchor, end_map):
    """Eliminate a chain's interior and condense it onto its end nodes.

    ``diag``, ``off``, ``anchor`` (the couplings of node 0 to node 1, or to
    nodes 1..e) from :func:`_chain_blocks`; ``end_map`` (t, 2, g) the
    interface points' weights at the chain's ends. Returns the
    :class:`ChainSolve` and the condensed end matrix (t, 2, 3, 2, 3).
    """
    inner = diag.shape[0] - 2
    t = diag.shape[1]
    zero = jnp.zeros((t, 3, 3))
    # node 0 to the last node: the only element, or a deploying root element
    direct = anchor[-1] if inner == 0 or anchor.shape[0] > 1 else zero
    if inner == 0:
        end_block = jnp.stack([jnp.stack([diag[0], direct], 1), jnp.stack([jnp.swapaxes(direct, -1, -2), diag[1]], 1)], 1)
        empty = jnp.zeros((0, t, 3, 6))
        return ChainSolve(jnp.zeros((0, t, 3, 3)), jnp.zeros((0, t, 3, 3)), jnp.zeros((0, t, 3, 3)), zero, empty,
                          end_map), jnp.swapaxes(end_block, 2, 3)
    first, last = anchor[:inner], off[-1]
    k = first.shape[0]
    pivots = _eliminate(diag[1:-1], off[1:-1])
    coupling = jnp.zeros((inner, t, 3, 6)).at[:k, :, :, :3].set(jnp.swapaxes(first, -1, -2))
    coupling = coupling.at[-1, :, :, 3:].set(last)
    fill = _tridiagonal_solve(pivots, off[1:-1], coupling)
    pull_a = jnp.sum(_mm(first, fill[:k]), axis=0)  # (t, 3, 6)
    pull_b = _mm(jnp.swapaxes(last, -1, -2), fill[-1])
    condensed = jnp.stack([jnp.stack([diag[0], direct], 1), jnp.stack([jnp.swapaxes(direct, -1, -2), diag[-1]], 1)], 1)
    condensed = jnp.swapaxes(condensed, 2, 3) - jnp.stack([pull_a, pull_b], 1).reshape(t, 2, 3, 2, 3)
    return ChainSolve(pivots, off[1:-1], first, last, fill, end_map), condensed


def _interface_rhs(chain, inner_rhs):
    """Interior solves ``y`` (e-1, t, 3) of ``inner_rhs`` (t, e-1, 3) and their pull on the interface (g, 3)."""
    if chain.pivots.shape[0] == 0:
        return jnp.moveaxis(inner_rhs, 1, 0), 0.0
    y = _tridiagonal_solve(chain.pivots, chain.off, jnp.moveaxis(inner_rhs, 1, 0)[..., None])[..., 0]
    k = chain.first.shape[0]
    pull = jnp.stack([jnp.sum(chain.first * y[:k, :, None, :], axis=(0, -1)),
                      jnp.sum(jnp.swapaxes(chain.last, -1, -2) * y[-1][:, None, :], -1)], 1)  # (t, 2, 3)
    return y, jnp.einsum("tag,tax->gx", chain.ends, pull)


def _back(chain, y, interface_u):
    """Interior unknowns (t, e-1, 3) from the interface solution (g, 3)."""
    if chain.pivots.shape[0] == 0:
        return jnp.moveaxis(y, 0, 1)
    at_ends = jnp.einsum("tag,gx->tax", chain.ends, interface_u).reshape(-1, 6)  # (t, 6)
    return jnp.moveaxis(y - jnp.sum(chain.fill * at_ends[None, :, None, :], -1), 0, 1)


def _element_stiffness(chain, chain_d, l0, ea, damping, shift, smooth_width):
    return tether.tangent_stiffness(*ends(chain), *ends(chain_d), l0, ea, damping, shift, smooth_width)


def _deploying_main_blocks(stiff, mass_e, system, shift):
    """:func:`_chain_blocks` of a deploying sail's main tethers: the root element starts at the anchor,
    reeled nodes keep their unit dummy mass, the reel's mass sits on the anchor."""
    reeled = 1.0 - system.node_active  # (Ne+1,), 0 at the anchor
    root = jnp.sum(reeled)  # index of the root element (the number of reeled nodes)
    e = jnp.arange(system.structure.main_elements)
    from_anchor = ((e == root) & (e > 0)).astype(stiff.dtype)
    diag, off, anchor = _chain_blocks(stiff, mass_e, system.ru_mass, shift, from_anchor)
    point = jnp.broadcast_to(reeled[:, None], (reeled.shape[0], system.structure.count))  # (Ne+1, m) kg
    point = point.at[0].set(system.reel_mass)
    return diag + shift**2 * point[..., None, None] * jnp.eye(3), off, anchor


def factor(t, y, system, shift):
    """Factor the step matrix of ``system`` at time ``t`` (s), state ``y`` and ``shift`` = 1/(h gamma) (1/s)."""
    system = system.at(t)
    s, p = system.structure, system.params
    m = s.count
    active = system.active
    ph, main, aux = nodes(y.q, s, system.anchor_coeffs, active)
    ph_d, main_d, aux_d = nodes(y.qd, s, system.anchor_coeffs, active)
    sw = system.smooth_width
    l0_main, ea_main = main_stiffness(system)
    stiff_main = _element_stiffness(main, main_d, l0_main, ea_main, p.main_damping, shift, sw)
    mass_main = element_masses(system.l0_main, p.main_linear_density, s.main_lumped)
    g = 4 + m
    main_ends = jnp.zeros((m, 2, g)).at[:, 0, :4].set(system.anchor_coeffs.T)
    main_ends = main_ends.at[jnp.arange(m), 1, 4 + jnp.arange(m)].set(1.0)
    if s.deployment:
        blocks = _deploying_main_blocks(stiff_main, mass_main, system, shift)
    else:
        blocks = _chain_blocks(stiff_main, mass_main, system.ru_mass, shift)
    main_solve, condensed = _condense(*blocks, main_ends)
    interface = jnp.einsum("iag,iaxby,ibh->gxhy", main_ends, condensed, main_ends)
    mass_hub = hub.mass_matrix(p.hub_mass, p.hub_radius, p.hub_height, system.d)
    interface = interface.at[:4, :, :4, :].add(shift**2 * jnp.einsum("pr,xy->pxry", mass_hub, jnp.eye(3)))
    aux_solve, stiff_aux = None, jnp.zeros((3, 3, 0, s.aux_elements))
    if s.aux:
        stiff_aux = _element_stiffness(aux, aux_d, system.l0_aux, system.ea_aux, p.aux_damping, shift, sw)
        mass_aux = element_masses(system.l0_aux, p.aux_linear_density, s.aux_lumped)
        ring = 4 + jnp.arange(m)
        aux_ends = jnp.zeros((m, 2, g)).at[jnp.arange(m), 0, ring].set(1.0)
        aux_ends = aux_ends.at[jnp.arange(m), 1, jnp.roll(ring, -1)].add(1.0)
        aux_solve, condensed = _condense(*_chain_blocks(stiff_aux, mass_aux, jnp.zeros(m), shift), aux_ends)
        interface = interface + jnp.einsum("iag,iaxby,ibh->gxhy", aux_ends, condensed, aux_ends)
    interface = jnp.linalg.cholesky(interface.reshape(3 * g, 3 * g))
    jac, jac_rate = hub.constraint_jacobian(ph), hub.constraint_jacobian(ph_d)  # linear in its argument
    beta = p.constraint_stabilization
    row = jac + jac_rate * (2.0 + 2.0 * beta / shift) / _across(shift, beta)

    def border(j):  # (6, 3 g): the interface unknowns are point-major
        return jnp.zeros((6, 3 * g)).at[:, :12].set(j.reshape(6, 12))

    coupling = jax.scipy.linalg.cho_solve((interface, True), border(jac).T)
    schur_inv = jnp.linalg.inv(border(row) @ coupling)
    return Factors(main_solve, aux_solve, interface, jac, jac_rate, row, coupling, schur_inv, stiff_main,
                   stiff_aux, jnp.asarray(shift), jnp.asarray(t))


def stiffness_action(x, factors, system):
    """``K x`` (3, n) N: the tethers' tangent stiffness (damping folded in) on coordinates ``x`` (3, n) m."""
    s = system.structure

    def chain_action(chain, stiff):
        xa, xb = ends(chain)
        fb = jnp.einsum("xyte,yte->xte", stiff, xb - xa)
        return chain_forces(-fb, fb)

    _, main, aux = nodes(x, s, system.anchor_coeffs, system.active)
    f_main = chain_action(main, factors.stiff_main)
    f_aux = chain_action(aux, factors.stiff_aux) if s.aux else jnp.zeros_like(aux)
    return scatter(jnp.zeros((3, 4)), f_main, f_aux, s, system.anchor_coeffs, system.active)


def velocity_solve(factors, b, system, rate=None):
    """``u`` (3, n) with ``(s^2 M + s C + K) u = b`` (3, n), by condensation onto the interface.

    With ``rate`` (6,) 1/s the solve is held to the hub's constraints,
    ``row u_hub = rate`` (``Factors.row``), by six multipliers on the
    interface, forces along ``Phi_q^T`` (the 6 x 6 Schur complement of the
    factored interface); None: unconstrained.
    """
    s = system.structure
    m, ne, na = s.count, s.main_elements, s.aux_elements
    free = b[:, 4 : 4 + m * ne].reshape(3, m, ne)
    inner_main = jnp.moveaxis(free[:, :, :-1], 0, -1)  # (m, Ne-1, 3)
    y_main, pull = _interface_rhs(factors.main, inner_main)
    rhs = jnp.concatenate([b[:, :4], free[:, :, -1]], axis=1).T - pull  # (4 + m, 3)
    if s.aux:
        inner_aux = jnp.moveaxis(b[:, 4 + m * ne :].reshape(3, m, na - 1), 0, -1)  # (m, Na-1, 3)
        y_aux, pull = _interface_rhs(factors.aux, inner_aux)
        rhs = rhs - pull
    u_if = jax.scipy.linalg.cho_solve((factors.interface, True), rhs.reshape(-1))
    if rate is not None:
        residual = hub.jacobian_action(factors.row, u_if[:12].reshape(4, 3).T) - rate
        u_if = u_if - factors.coupling @ (factors.schur_inv @ residual)
    u_if = u_if.reshape(-1, 3)
    main_inner = _back(factors.main, y_main, u_if)  # (m, Ne-1, 3)
    main_free = jnp.concatenate([main_inner, u_if[4:, None, :]], axis=1)  # (m, Ne, 3)
    parts = [u_if[:4].T, jnp.moveaxis(main_free, -1, 0).reshape(3, -1)]
    if s.aux:
        parts.append(jnp.moveaxis(_back(factors.aux, y_aux, u_if), -1, 0).reshape(3, -1))
    return jnp.concatenate(parts, axis=1)


def time_derivative(t, y, system):
    """``df/dt`` of the tethers' forces at a fixed state (a :class:`State`: zero, m/s^3), or None.

    Only a deploying sail's tether forces depend on time: its root elements
    (and the auxiliary end elements) grow, which moves the equilibrium of the
    stiff axial modes at ~ the reel speed. ``M(t)^-1 dF/dt`` by forward mode
    through the rest lengths.
    """
    if not system.structure.deployment:
        return None
    force_t = jax.jvp(lambda tt: elastic_force(y.q, y.qd, system.at(tt)), (t,), (jnp.ones_like(t),))[1]
    return State(jnp.zeros_like(y.q), mass_solve(system.at(t), force_t))


def _across(shift, beta):
    """``D = s + 2 beta + beta^2 / s`` (1/s): the stage matrix across the constraints (:func:`solve`)."""
    return shift + 2.0 * beta + beta**2 / shift


def solve(factors, r, system):
    """``u`` with ``(s I - J) u = r`` for a :class:`State`-shaped ``r`` (the stage equation).

    ``J`` moves the hub as the right-hand side does: along the constraints
    the tethers' stiffness acts through the multipliers, and across them
    the Baumgarte law ``phi'' = -2 beta phi' - beta^2 phi`` holds. At the
    step's start, with ``Phi = Phi_q(q)`` and ``Phi' = Phi_q(q')`` (the
    constraints are quadratic, so ``Phi_q`` is linear), ``J`` then has
    ``Phi (J x)_q = Phi x_v`` and
    ``Phi (J x)_v = -2 beta Phi x_v - beta^2 Phi x_q - 2 Phi' x_v - 2 beta Phi' x_q``
    (less ``Phi_q(q'') x_q``, of the order of the hub's spin squared, left out),
    and with ``u_q = (r_q + u_v) / s`` the stage's velocities satisfy
    ``D Phi u_v + (2 + 2 beta / s) Phi' u_v = Phi r_v - (beta^2 Phi + 2 beta Phi') r_q / s``,
    ``D = s + 2 beta + beta^2 / s``.
    """
    shift = factors.shift
    if system.structure.deployment:
        system = system.at(factors.time)
        momentum = system.mass_action(r.qd)
    else:
        momentum = r.qd @ system.mass
    b = shift * momentum - stiffness_action(r.q, factors, system)
    beta = system.params.constraint_stabilization
    phi_v, phi_q = (hub.jacobian_action(factors.constraint, x[:, :4]) for x in (r.qd, r.q))
    turn_q = hub.jacobian_action(factors.constraint_rate, r.q[:, :4])
    rate = (phi_v - (beta**2 * phi_q + 2.0 * beta * turn_q) / shift) / _across(shift, beta)
    u_v = velocity_solve(factors, b, system, rate)
    return State((r.q + u_v) / shift, u_v)
