"""Tether deployment: the reel-out schedule, node release and the segment-by-segment solve.

With constant reel-out speed every node insertion time is known in advance,
so a deploying run is a ``lax.scan`` over a fixed number of segments
(``Ne + 3``; those that do not occur have zero length), each one
:func:`esail_jax.integrate.integrate_system` of the system assembled for
that segment: one compile serves any lengths, speed and start
(docs/model.md section 8).
"""


import diffrax
import jax
import jax.numpy as jnp

from .dynamics import State
from .integrate import Solution, integrate_system
from .system import Segment, assemble, element_length


def deployment_length(params, t):
    """Deployed main-tether length (m) at time ``t`` (s)."""
    p = params
    span = (p.deployment_final_length - p.deployment_initial_length) / p.deployment_speed
    return p.deployment_initial_length + p.deployment_speed * jnp.clip(t - p.deployment_start, 0.0, span)


def deployment_segments(structure, params, duration):
    """Segment boundaries (K+1,) s and the :class:`Segment` s (stacked, K = Ne + 3) of a deployment.

    Boundaries: the start, each node insertion (when the root element
    reaches twice the nominal length) and the end of the reel-out; segments
    that do not occur have zero length.
    """
    p, ne = params, structure.main_elements
    le = element_length(structure, p)
    start = p.deployment_start
    stop = start + (p.deployment_final_length - p.deployment_initial_length) / p.deployment_speed
    first = jnp.clip(jnp.floor(p.deployment_initial_length / le), 1, ne)
    inserts = start + ((first + 1 + jnp.arange(ne)) * le - p.deployment_initial_length) / p.deployment_speed
    marks = jnp.concatenate([jnp.zeros(1), jnp.stack([start]), jnp.clip(inserts, start, stop),
                             jnp.stack([stop, duration])])
    bounds = jnp.sort(jnp.clip(marks, 0.0, duration))
    t_a, t_b = bounds[:-1], bounds[1:]
    mid = 0.5 * (t_a + t_b)
    rate = jnp.where((mid >= start) & (mid < stop), p.deployment_speed, 0.0)
    active = jnp.clip(jnp.floor(deployment_length(p, mid) / le + 1e-9), 1, ne).astype(jnp.int32)
    return bounds, Segment(t_ref=t_a, length=deployment_length(p, t_a), rate=rate, active=active)


def insert_node(state, system, length, new_active):
    """Release the next node from the reel: split the root element where its last ``l_e`` begins.

    The node takes the position interpolated along the root chord, and the
    velocity of the material there: the interpolated velocity plus
    ``(1 - frac) speed`` along the chord, where ``frac`` is its place along
    the chord. The root element's linear velocity field runs from the
    anchor's velocity to the outer node's, but all the paid-out tether
    moves outward at the reel speed; interpolated alone, the node would
    start ~speed / 2 slower than its neighbour and ring in its axial mode
    (undamped, ~7e-3 N of root tension on the paper's sail). Mass and the
    position field are unchanged; momentum and kinetic energy gain what the
    root element's linear field left out (docs/model.md section 8).
    """
    s, p = system.structure, system.params
    m, ne = s.count, s.main_elements
    le = element_length(s, p)
    old = new_active - 1
    frac = (length - old * le) / (length - (old - 1) * le)
    node = ne - new_active + 1  # 1-based free node index
    cols = 4 + ne * jnp.arange(m) + node - 1

    def anchor_and_chord(q):
        anchor = q[:, :4] @ system.anchor_coeffs
        return anchor, q[:, cols + 1] - anchor

    anchor, chord = anchor_and_chord(state.q)
    anchor_d, chord_d = anchor_and_chord(state.qd)
    outward = chord / jnp.maximum(jnp.linalg.norm(chord, axis=0), 1e-300)  # (no release: unused, kept finite)
    q = state.q.at[:, cols].set(anchor + frac * chord)
    qd = state.qd.at[:, cols].set(anchor_d + frac * chord_d + (1.0 - frac) * p.deployment_speed * outward)
    return State(q, qd)


def first_system(structure, params, segments):
    """The System of a deploying sail's first phase (``segments``: of :func:`deployment_segments`), where it starts."""
    return assemble(structure, params, jax.tree.map(lambda x: x[0], segments))


def solve_deploying(model, y0) -> Solution:
    """:func:`esail_jax.simulate.solve` for a deploying sail from ``y0``: one solve per segment in a ``lax.scan``."""
    structure, params, controls, ts, options = model.structure, model.params, model.controls, model.ts, model.options
    bounds, segments = deployment_segments(structure, params, controls.duration)
    system0 = first_system(structure, params, segments)

    def piece(system, state, t0, t1):
        return integrate_system(system, state, t0, t1, jnp.clip(ts, t0, t1), options=options, controls=controls)

    probe = jax.eval_shape(lambda: piece(system0, y0, 0.0, controls.duration))
    obs0 = jax.tree.map(lambda x: jnp.zeros(x.shape, x.dtype), probe.observables)
    stats0 = jax.tree.map(lambda x: jnp.zeros(x.shape, x.dtype), probe.stats)

    def segment_step(carry, k):
        state, t_now, result, obs_acc, stats = carry
        seg = jax.tree.map(lambda x: x[k], segments)
        system = assemble(structure, params, seg)
        ok = result == diffrax.RESULTS.successful
        t1 = jnp.where(ok, jnp.maximum(bounds[k + 1], t_now), t_now)
        sol = piece(system, state, t_now, t1)
        inside = (ts >= t_now) & (ts <= t1) & ok
        obs_acc = jax.tree.map(
            lambda new, old: jnp.where(inside.reshape((-1,) + (1,) * (new.ndim - 1)), new, old),
            sol.observables, obs_acc,
        )
        stats = jax.tree.map(lambda a, b: a + b, stats, sol.stats)
        nxt = jax.tree.map(lambda x: x[jnp.minimum(k + 1, bounds.shape[0] - 2)], segments)
        reached = (t_now < bounds[k + 1]) & (sol.t_end >= bounds[k + 1])  # not a segment an earlier chunk ended
        grow = ok & reached & (k + 1 < bounds.shape[0] - 1) & (nxt.active > seg.active)
        inserted = insert_node(sol.final, system, deployment_length(params, sol.t_end), nxt.active)
        final = jax.tree.map(lambda a, b: jnp.where(grow, a, b), inserted, sol.final)
        result = diffrax.RESULTS.where(ok, sol.result, result)
        return (final, jnp.where(ok, sol.t_end, t_now), result, obs_acc, stats), None

    init = (y0, controls.start, diffrax.RESULTS.successful, obs0, stats0)
    (final, t_end, result, obs, stats), _ = jax.lax.scan(segment_step, init, jnp.arange(bounds.shape[0] - 1))
    return Solution(obs, final, t_end, result, stats)
