"""The sail's dynamics linearised in the co-rotating frame, on the hub's constraint manifold.

A state ``x = (q, q')`` (each (3, n), :mod:`esail_jax._model.system`) is
seen from a frame turning rigidly at the start's angular velocity ``w``
(rad/s, :func:`~esail_jax._model.initial.initial_omega`) about the hub CM at
the origin: ``q_r = R(t)^T q``, ``q_r' = R(t)^T (q' - w x q)`` column by
column (every column, hub points, directions and nodes, is a vector turned
by the same rotation). The spinning equilibrium is then at rest.

The hub's twelve coordinates obey six constraints, so states on the
constraint manifold have ``2 (3n - 6)`` degrees of freedom. A chart of it
(:func:`chart`) moves the hub rigidly (a translation and a rotation vector,
6) and every tether node freely; the chart's Jacobian at a state is the
basis :func:`tangent_basis` (6n, 2r), ``r = 3n - 6``, and the linearised
field restricted to it has no constraint modes (the Baumgarte terms of the
vector field vanish on the manifold to first order).

Vectors are flattened column-major, ``q.T.ravel()``: point ``c``'s three
components are entries ``3c .. 3c+2``, the hub's twelve first.
"""

import jax
import jax.numpy as jnp

from . import tether
from .dynamics import State, ends, vector_field
from .gather import chain_forces, nodes, scatter
from .initial import initial_omega
from .mass import inverse


def rotation(omega, t):
    """Rotation matrix (3, 3) of angle ``|omega| t`` about ``omega`` (rad/s), t in s (Rodrigues); the
    identity for ``omega = 0``."""
    rate = jnp.sqrt(omega @ omega)
    axis = omega / jnp.where(rate > 0, rate, 1.0)
    k = jnp.cross(jnp.eye(3), axis)  # k @ x = axis x x
    angle = rate * t
    return jnp.eye(3) + jnp.sin(angle) * k + (1.0 - jnp.cos(angle)) * (k @ k)


def flat(state):
    """A state's coordinates and rates as one vector (6n,): ``q.T.ravel()`` then ``q'.T.ravel()``."""
    return jnp.concatenate([state.q.T.ravel(), state.qd.T.ravel()])


def unflat(x):
    """The :class:`State` of a vector from :func:`flat`."""
    n = x.shape[0] // 6
    return State(x[: 3 * n].reshape(n, 3).T, x[3 * n :].reshape(n, 3).T)


def to_rotating(t, state, omega):
    """The state (inertial, at time ``t`` s) seen from the frame turning at ``omega`` (3,) rad/s."""
    rt = rotation(omega, t).T
    return State(rt @ state.q, rt @ (state.qd - jnp.cross(omega[:, None], state.q, axis=0)))


def to_inertial(t, state, omega):
    """The inverse of :func:`to_rotating`."""
    r = rotation(omega, t)
    return State(r @ state.q, r @ (state.qd + jnp.cross(omega[:, None], state.q, axis=0)))


def rotating_field(t, x, system, omega):
    """``dx/dt`` (6n,) in the rotating frame of a flattened rotating-frame state ``x`` (6n,).

    The inertial vector field carried through the frame change by the chain
    rule: ``d/dt to_rotating(t, y(t))`` with ``y' = f(t, y)``.
    """
    y = to_inertial(t, unflat(x), omega)
    dy = vector_field(t, y, system)
    _, dx = jax.jvp(lambda tt, yy: flat(to_rotating(tt, yy, omega)), (t, y), (jnp.ones_like(t), dy))
    return dx


def rigid_hub_fields(q):
    """The six rigid motions of the hub in its coordinates, as columns (12, 6).

    Translation (x, y, z) moves ``p_i`` and ``p_j`` and not the directions
    ``u``, ``v``; rotation (about x, y, z through the CM ``p_i``) turns
    ``p_j - p_i``, ``u`` and ``v``. They span the null space of the
    constraint Jacobian exactly.
    """
    ph = q[:, :4]
    arms = jnp.stack([jnp.zeros(3), ph[:, 1] - ph[:, 0], ph[:, 2], ph[:, 3]], axis=1)  # (3, 4)
    moves = jnp.array([1.0, 1.0, 0.0, 0.0])
    trans = [(jnp.eye(3)[:, k : k + 1] * moves[None, :]).T.ravel() for k in range(3)]
    turns = [jnp.cross(jnp.eye(3)[:, k][:, None], arms, axis=0).T.ravel() for k in range(3)]
    return jnp.stack(trans + turns, axis=1)


def _rigid_turn(ph, theta):
    """Hub points (3, 4) turned by the rotation vector ``theta`` (3,) rad about the CM."""
    r = jax.scipy.linalg.expm(jnp.cross(jnp.eye(3), theta))  # expm of the skew matrix theta x
    arms = jnp.stack([ph[:, 1] - ph[:, 0], ph[:, 2], ph[:, 3]], axis=1)
    turned = r @ arms
    return jnp.stack([ph[:, 0], ph[:, 0] + turned[:, 0], turned[:, 1], turned[:, 2]], axis=1)


def chart(x0):
    """The chart ``y -> x`` (2r,) -> (6n,) of the constraint manifold about the flattened state ``x0``.

    Position part ``a`` (r,): the hub's translation (3) and rotation vector
    (3, rad), then every tether coordinate's offset; rate part ``b`` (r,):
    the same six hub rates (m/s, rad/s about the CM) and the tether rates,
    added to those of ``x0``. ``x0`` must satisfy the constraints.
    """
    s0 = unflat(x0)
    n = s0.q.shape[1]
    fields0 = rigid_hub_fields(s0.q)
    z0 = left_inverse(fields0) @ s0.qd[:, :4].T.ravel()  # the hub's twist (6,)

    def to_state(y):
        r = 3 * n - 6
        a, b = y[:r], y[r:]
        ph = _rigid_turn(s0.q[:, :4], a[3:6]) + a[:3, None] * jnp.array([1.0, 1.0, 0.0, 0.0])[None, :]
        q = jnp.concatenate([ph, s0.q[:, 4:] + a[6:].reshape(n - 4, 3).T], axis=1)
        twist = rigid_hub_fields(q) @ (z0 + b[:6])
        qd = jnp.concatenate([twist.reshape(4, 3).T, s0.qd[:, 4:] + b[6:].reshape(n - 4, 3).T], axis=1)
        return flat(State(q, qd))

    return to_state


def tangent_basis(x0):
    """The chart's Jacobian at ``x0`` (6n,): a basis (6n, 2r) of the manifold's tangent space there."""
    r2 = x0.shape[0] - 12
    return jax.jacfwd(chart(x0))(jnp.zeros(r2))


def left_inverse(basis):
    """``(B^T B)^-1 B^T`` (2r, 6n) of a basis (6n, 2r) of full column rank."""
    return jnp.linalg.solve(basis.T @ basis, basis.T)


def frame_rate(system):
    """The co-rotating frame's angular velocity (3,) rad/s: the start's, orbital rate included."""
    return initial_omega(system)


def reduced_jacobian(t, x0, basis, system, omega):
    """The rotating-frame field's Jacobian at ``x0`` (6n,) and time ``t`` (s), on the manifold: (2r, 2r).

    ``B^+ (df/dx) B`` with ``B = basis`` the :func:`tangent_basis` at ``x0``, exact where the
    field maps the tangent space into itself (at a state at rest in the
    frame); also returns the relative size of the part it leaves out,
    ``|(I - B B^+) (df/dx) B| / |(df/dx) B|``.
    """
    applied = jax.vmap(lambda v: jax.jvp(lambda x: rotating_field(t, x, system, omega), (x0,), (v,))[1],
                       in_axes=1, out_axes=1)(basis)
    reduced = left_inverse(basis) @ applied
    leak = applied - basis @ reduced
    return reduced, jnp.linalg.norm(leak) / jnp.linalg.norm(applied)


def _chain_weights(x, w, l0, ea):
    """``|K_e| (w_a + w_b)`` at both ends of a chain's elements, ``(fa, fb)`` (1, t, e).

    ``x`` (3, t, e+1) node positions m, ``w`` (1, t, e+1) node weights, ``l0``
    (t, e) m (0: an element still on a deploying sail's reel, which has no
    stiffness), ``ea`` N. ``|K_e|`` (N/m) is the spectral norm of the element's
    3 x 3 tangent stiffness (:func:`~esail_jax._model.tether.tangent_stiffness`,
    ``N / l0 I + EA / l0^3 d d^T``), ``EA (1 + 3 eps) / l0`` taut, in closed form and
    taken taut whatever its strain: ``(1 + 3 max(eps, 0)) EA / l0``.
    """
    xa, xb = ends(x)
    out = l0 > 0
    length = jnp.where(out, l0, 1.0)
    k = jnp.where(out, (1.0 + 3.0 * jnp.maximum(tether.strain(xa, xb, length), 0.0)) * ea / length, 0.0)
    wa, wb = ends(w)
    f = k[None] * (wa + wb)
    return f, f


def frequency_bound(system, q):
    """An upper bound (rad/s) on the fastest natural frequency of the sail's tethers at positions ``q`` (3, n) m.

    The modes solve ``K x = w^2 M x`` (``K`` the tethers' tangent stiffness,
    ``M`` the mass matrix with the hub, the point masses and every element's
    own mass). With ``r_i = sum_j |M^-1_ij|`` (1/kg), ``D = diag(1 / r) <= M``
    (``diag(r) - M^-1`` is diagonally dominant), so ``w^2 <= lambda_max(D^-1/2 K D^-1/2)``,
    which block Gershgorin bounds by ``max_i sqrt(r_i) sum_j |K_ij| sqrt(r_j)`` with
    ``|K_ij|`` the norm of the 3 x 3 block: summed element by element, each
    element's ``|K_e|`` (:func:`_chain_weights`) and the anchors' coefficients in
    absolute value. The hub's constraints only lower the frequencies.

    It is as tight as the elements' own bound (Irons') inside a uniform
    chain, ``sqrt(c EA / (rho l0^2))`` (``c = 12`` consistent, ``4`` lumped),
    and follows the point masses where they are what bounds the mode (a
    short element carrying a remote unit). Tension stiffens an element by ~3
    strains; a tension that grows later in a run is not in it. A deploying
    sail's is the bound at ``system.tau`` (:meth:`~esail_jax._model.system.System.at`):
    its lengths and ``M(t)``, the nodes on the reels left out. Not for cut
    tethers, whose pieces change.
    """
    s = system.structure
    weights = jnp.sqrt(jnp.sum(jnp.abs(inverse(system)), axis=1))[None]  # (1, n) sqrt(1/kg)
    coeffs = jnp.abs(system.anchor_coeffs)
    active = system.active
    _, x_main, x_aux = nodes(q, s, system.anchor_coeffs, active)
    _, w_main, w_aux = nodes(weights, s, coeffs, active)
    f_main = chain_forces(*_chain_weights(x_main, w_main, system.l0_main, system.ea_main))
    f_aux = (chain_forces(*_chain_weights(x_aux, w_aux, system.l0_aux, system.ea_aux)) if s.aux
             else jnp.zeros_like(w_aux))
    rows = weights * scatter(jnp.zeros((1, 4)), f_main, f_aux, s, coeffs, active)
    return jnp.sqrt(jnp.max(rows))
