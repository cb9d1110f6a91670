"""Initial states (docs/model.md section 6): unstretched rigid spin, or spinning equilibrium.

Body frame at t = 0: ``Xb = [cos a, sin a, 0]`` (the sun line turned by the
sail angle ``a`` about ``Zs``), ``Yb = Zs x Xb``, ``Zb = Zs``. Main tether
``i`` leaves its anchor radially at angle ``2 pi i / m`` from ``Yb`` towards
``Zb``. Everything rotates rigidly with ``w = Omega0 + w_spin Xb``.
"""

import equinox as eqx
import jax
import jax.numpy as jnp

from .constants import MU_SUN
from .dynamics import State, elastic_force
from .faults import dormant
from .gather import nodes


def body_axes(sail_angle):
    """Initial body axes ``(Xb, Yb, Zb)`` (3,) each, inertial."""
    c, s = jnp.cos(sail_angle), jnp.sin(sail_angle)
    z = jnp.zeros_like(c)
    return jnp.stack([c, s, z]), jnp.stack([-s, c, z]), jnp.stack([z, z, z + 1.0])


def initial_omega(system):
    """Initial inertial angular velocity (3,): orbital rate plus spin about ``Xb``."""
    p = system.params
    x_b, _, _ = body_axes(p.sail_angle)
    orbital = p.gravity * jnp.sqrt(MU_SUN / p.sun_distance**3)
    return jnp.array([0.0, 0.0, 1.0]) * orbital + p.spin_rate * x_b


def _radial_directions(system):
    """Unit vectors (3, m) from the spin axis along each main tether at t = 0."""
    _, y_b, z_b = body_axes(system.params.sail_angle)
    th = 2.0 * jnp.pi * jnp.arange(system.structure.count) / system.structure.count
    return jnp.cos(th)[None, :] * y_b[:, None] + jnp.sin(th)[None, :] * z_b[:, None]


def _radial_positions(system, stretch_main):
    """Coordinates q (3, n) with straight radial main tethers and straight aux chords.

    ``stretch_main(s)`` maps the unstretched arc length s (m, from the anchor)
    to the radial distance beyond the anchor (identity: unstretched).
    """
    s, p = system.structure, system.params
    x_b, y_b, z_b = body_axes(p.sail_angle)
    hub_pts = jnp.stack([jnp.zeros(3), system.d * x_b, y_b, z_b], axis=1)
    radial = _radial_directions(system)
    arc = jnp.cumsum(system.l0_main, axis=1)  # (m, Ne) arc length of nodes 1..Ne
    dist = p.hub_radius + stretch_main(arc)
    main = p.spin_plane_offset * x_b[:, None, None] + dist[None] * radial[:, :, None]
    cols = [hub_pts, main.reshape(3, -1)]
    if s.aux:
        ru = main[:, :, -1]
        nxt = jnp.roll(ru, -1, axis=1)
        frac = jnp.arange(1, s.aux_elements) / s.aux_elements
        inner = ru[:, :, None] + (nxt - ru)[:, :, None] * frac[None, None, :]
        cols.append(inner.reshape(3, -1))
    cols.append(jnp.zeros((3, 2 * s.cuts)))  # cut ends, dormant until their cut
    return jnp.concatenate(cols, axis=1)


def rigid_velocity(q, omega):
    """Velocities (3, n) of rigid rotation ``omega x r`` about the hub CM.

    Hub points ``p_i`` and ``p_j`` are positions; ``u``, ``v`` are directions.
    """
    r = q.at[:, 1:].add(-q[:, :1])
    r = r.at[:, 2:4].set(q[:, 2:4])
    r = r.at[:, 0].set(0.0)
    return jnp.cross(omega[:, None], r, axis=0)


def unstretched(system):
    """The paper's start: straight tethers at nominal length, zero tension, rigid spin.

    Nodes still on a deployment reel sit at their anchor with zero velocity
    (their coordinates are unused until they are released).
    """
    q = _radial_positions(system, lambda arc: arc)
    return State(q, rigid_velocity(q, initial_omega(system)) * _deployed(system))


def _deployed(system):
    """Coordinate mask (n,): 0 for main-tether nodes still on a deployment reel and cut ends not yet in use,
    1 elsewhere."""
    s = system.structure
    mask = jnp.ones(s.n_points)
    if s.deployment:
        mask = mask.at[4 : 4 + s.count * s.main_elements].set(jnp.tile(system.node_active[1:], s.count))
    return mask * (1.0 - dormant(s, system.faults))


def equilibrium(system, *, rtol=1e-10, atol=1e-10, max_steps=100):
    """The spinning static equilibrium: pre-stretched tethers, bowed aux chords.

    Solves, for the tether nodes with the hub held, ``F_el(q) + M (w^2 P q) = 0``
    in the frame spinning at ``w_spin`` about ``Xb`` (``P`` projects onto the
    spin plane through the hub CM), by Newton's method (:func:`_root`) from the analytic
    tension of a spinning tether with tip mass and a slightly bowed aux guess
    (:func:`_equilibrium_guess`; a straight unstretched aux chord has no transverse stiffness).
    Then adds the rigid-rotation velocities. A deploying sail: the part
    deployed in ``system``'s segment, the nodes on the reels held at their
    anchors, moving with the reel while it pays out (:func:`_paying_out`).
    """
    q0, args = _equilibrium_guess(system)
    free, _ = _root(_spinning_residual, jax.lax.stop_gradient(q0[:, 4:]), args, rtol, atol, max_steps)
    q = jnp.concatenate([q0[:, :4], free], axis=1)
    qd = rigid_velocity(q, initial_omega(system))
    if system.structure.deployment:
        qd = qd + _paying_out(system)
    return State(q, qd * _deployed(system))


def _equilibrium_guess(system):
    """The analytic guess ``q0`` (3, n) m of :func:`equilibrium` and the ``args`` of :func:`_spinning_residual`."""
    s, p = system.structure, system.params
    w = p.spin_rate
    ea = system.ea_main
    # a deploying sail: its deployed length, and remote units carrying the stowed aux tether
    length = jnp.sum(system.l0_main[0]) if s.deployment else p.main_length
    ru_mass = system.ru_mass[0]
    r_tip = p.hub_radius + length
    rho = p.main_linear_density

    def stretch(arc):
        # tension T(r) = w^2 [m_ru r_tip + rho (r_tip^2 - r^2)/2]; d(ext)/ds = T/EA
        r = p.hub_radius + arc
        tens = w**2 * (ru_mass * r_tip + 0.5 * rho * (r_tip**2 - r**2))
        dens = tens / ea
        # cumulative elongation by the trapezoid rule on the element grid
        seg = jnp.diff(jnp.concatenate([jnp.zeros_like(arc[:, :1]), arc], axis=1), axis=1)
        mid = jnp.concatenate([w**2 * (ru_mass * r_tip + 0.5 * rho * (r_tip**2 - p.hub_radius**2)) / ea
                               * jnp.ones_like(arc[:, :1]), dens], axis=1)
        ext = jnp.cumsum(0.5 * (mid[:, 1:] + mid[:, :-1]) * seg, axis=1)
        return arc + ext

    q0 = _radial_positions(system, stretch)
    force_scale = w**2 * (ru_mass + rho * length) * r_tip
    x_b, _, _ = body_axes(p.sail_angle)
    if s.aux:
        # bow the aux interior nodes outwards by the sag of an elastic string
        # under its own centrifugal load q: s^3 = 3 q c^4 / (64 EA)
        ph, main, aux = nodes(q0, s, system.anchor_coeffs)
        mid = 0.5 * (aux[:, :, :1] + aux[:, :, -1:])
        out = _unit_cols(mid - p.spin_plane_offset * x_b[:, None, None])
        frac = jnp.arange(1, s.aux_elements) / s.aux_elements
        load = p.aux_linear_density * w**2 * r_tip
        aux_length = jnp.sum(system.l0_aux[0]) if s.deployment else p.aux_length
        sag = (3.0 * load * aux_length**4 / (64.0 * system.ea_aux)) ** (1.0 / 3.0)
        bow = sag * 4.0 * frac * (1.0 - frac)
        inner = aux[:, :, 1:-1] + out * bow[None, None, :]
        first = 4 + s.count * s.main_elements
        q0 = q0.at[:, first : first + inner.shape[1] * inner.shape[2]].set(inner.reshape(3, -1))

    args = (system, q0[:, :4], x_b, w, force_scale, q0[:, 4:], r_tip)
    return q0, args


def _spinning_residual(free, args):
    """The equilibrium's scaled force residual (3, n - 4) at tether coordinates ``free`` (3, n - 4) m."""
    # hub CM at the origin on the spin axis: the spin-plane projection of
    # every coordinate (u, v included) gives the centripetal geometry;
    # nodes still on a reel stay where they are (at their anchor)
    system, hub_pts, x_b, w, force_scale, pinned, r_tip = args
    q = jnp.concatenate([hub_pts, free], axis=1)
    perp = q - x_b[:, None] * (x_b @ q)[None, :]
    centrifugal = w**2 * system.mass_action(perp)
    r = (elastic_force(q, jnp.zeros_like(q), system) + centrifugal)[:, 4:] / force_scale
    deployed = _deployed(system)[4:]
    return deployed * r + (1.0 - deployed) * (free - pinned) / r_tip


def _paying_out(system):
    """Velocities (3, n) of a steady reel-out: the deployed tether moving out at the reel speed.

    The reel pays out at the root element, so every deployed main-tether
    node moves radially at the reel speed (0 outside the reel-out), and the
    auxiliary chords' interior nodes with the mean of their two remote units.
    """
    s = system.structure
    speed = jnp.max(system.l0_main_rate)  # the root elements' growth (m/s)
    radial = speed * _radial_directions(system)
    cols = [jnp.zeros((3, 4)), jnp.repeat(radial, s.main_elements, axis=1)]
    if s.aux:
        chord = 0.5 * (radial + jnp.roll(radial, -1, axis=1))
        cols.append(jnp.repeat(chord, s.aux_elements - 1, axis=1))
    return jnp.concatenate(cols, axis=1)


def _root(residual, x0, args, rtol, atol, max_steps):
    """Root ``x`` (3, k) of ``residual(x, args)``, differentiable in ``args`` by the implicit function theorem,
    and the number of Newton steps taken.

    Newton's method with the dense Jacobian ``J`` (``jacfwd``, LU) and
    ``args`` held constant, each step halved until the residual's norm falls
    (at most 30 halvings, so round-off near the root cannot stall it), until
    the largest coordinate of the Newton step is within ``atol + rtol
    max|x|`` (m) or ``max_steps`` steps were taken: from the analytic guess
    4-5 steps, converging quadratically. The test is on the sail's scale,
    not coordinate by coordinate: the tethers' rotation about the spin axis
    against the hub is soft (``J``'s condition number ~6e7 for a spinning
    sail), so round-off leaves Newton steps of 1e-9 m on a 10 km sail, and
    a test at 1e-10 m on a coordinate near zero would never pass. Then one
    more Newton step, with ``args`` traced and the last ``J``, gives the
    derivative ``dx = -J^-1 dr/dargs`` at the root (a least-squares adjoint
    would solve with ``J^T J``, whose condition number squares ``J``'s).
    """
    frozen = jax.lax.stop_gradient(args)
    shape = x0.shape
    flat = lambda x, a: residual(x.reshape(shape), a).ravel()  # noqa: E731

    def newton(carry):
        x, _, k, _ = carry
        r, jac = flat(x, frozen), jax.jacfwd(flat)(x, frozen)
        dx = -jnp.linalg.solve(jac, r)
        norm = jnp.sum(r * r)

        def worse(c):
            alpha, tried = c
            trial = flat(x + alpha * dx, frozen)
            return (jnp.sum(trial * trial) >= norm) & (tried < 30)

        alpha, _ = jax.lax.while_loop(worse, lambda c: (c[0] / 2, c[1] + 1), (jnp.asarray(1.0), 0))
        done = jnp.max(jnp.abs(dx)) <= atol + rtol * jnp.max(jnp.abs(x))
        return x + alpha * dx, jac, k + 1, done

    x, jac, steps, _ = jax.lax.while_loop(lambda c: (~c[3]) & (c[2] < max_steps), newton,
                                          (x0.ravel(), jnp.eye(x0.size), 0, jnp.asarray(False)))
    step = jnp.linalg.solve(jac, flat(x, args))
    return (x - step).reshape(shape), steps


def _unit_cols(v):
    return v / jnp.sqrt(jnp.sum(v * v, axis=0, keepdims=True))


@eqx.filter_jit
def start(system, kind):
    """Initial :class:`State` of the named kind ("unstretched" or "equilibrium").

    Jitted, so that a call outside a solve (a test, a notebook) compiles once
    instead of dispatching the root find's operations one by one; inside a
    solve it is inlined.
    """
    if kind == "equilibrium":
        return equilibrium(system)
    return unstretched(system)

