"""Tether deployment: the reel-out schedule, node release and the segment-by-segment solve.

With constant reel-out speed every node insertion time is known in advance,
so a deploying run is a ``lax.scan`` over a fixed number of segments
(``Ne + 3``; those that do not occur have zero length and are skipped), each
one :func:`esail_jax._solvers.integrate.integrate_system` of the system assembled for
that segment, then one solve of the standing sail the reels leave when they
stop (:func:`settled_system`): one compile serves any lengths, speed and
start (docs/model.md section 8).
"""


import dataclasses

import diffrax
import jax
import jax.numpy as jnp

from .dynamics import State
from .._solvers.integrate import Solution, empty_saves, integrate_piece, merge_piece
from .reel import Segment, element_length
from .system import assemble


def _payout_time(params):
    """How long (s) the reels pay out: the length to pay out over the speed (0 at speed 0, nothing to pay out)."""
    p = params
    moving = p.deployment_speed > 0
    return jnp.where(moving, (p.deployment_final_length - p.deployment_initial_length)
                     / jnp.where(moving, p.deployment_speed, 1.0), 0.0)


def deployment_length(params, t):
    """Deployed main-tether length (m) at time ``t`` (s)."""
    p = params
    return p.deployment_initial_length + p.deployment_speed * jnp.clip(t - p.deployment_start, 0.0, _payout_time(p))


def reel_stop(params):
    """The time (s) the reels stop: the deployment's start plus its pay-out time."""
    return params.deployment_start + _payout_time(params)


def settled_system(structure, params):
    """The System of a deploying sail once its reels have stopped: a standing sail at the final length.

    Every node is out and nothing moves on the reels, so the mass matrix is
    constant: the standing structure, with the lengths and masses the
    reel-out left (the aux tethers' end elements longer than their middle
    ones) and a constant ``M^-1``, without a deploying segment's moving
    lengths, modes of ``M1``, node masks and growth flux: a right-hand side
    of the paper's sail costs about half (14 us against 30 us).
    """
    ne = structure.main_elements
    final = Segment(t_ref=reel_stop(params), length=params.deployment_final_length, rate=jnp.zeros(()),
                    active=jnp.asarray(ne, jnp.int32))
    return assemble(dataclasses.replace(structure, deployment=False), params, final)


def deployment_segments(structure, params, duration):
    """Segment boundaries (K+1,) s and the :class:`Segment` s (stacked, K = Ne + 3) of a deployment.

    Boundaries: the start, each node insertion (when the root element
    reaches twice the nominal length) and the end of the reel-out; segments
    that do not occur have zero length.
    """
    p, ne = params, structure.main_elements
    le = element_length(structure, p)
    start = p.deployment_start
    stop = reel_stop(p)
    first = jnp.clip(jnp.floor(p.deployment_initial_length / le), 1, ne)
    inserts = start + ((first + 1 + jnp.arange(ne)) * le - p.deployment_initial_length) / jnp.where(
        p.deployment_speed > 0, p.deployment_speed, 1.0)  # at speed 0 clipped to the stop, = start, below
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
    """:func:`esail_jax._drivers.simulate.solve` for a deploying sail from ``y0``.

    One solve per segment of the reel-out in a ``lax.scan``, then one solve
    of the sail it left (:func:`settled_system`) from the reels' stop on.
    """
    structure, params, controls, ts = model.structure, model.params, model.controls, model.ts
    bounds, segments = deployment_segments(structure, params, controls.duration)
    stop = reel_stop(params)
    system0 = first_system(structure, params, segments)

    obs0, stats0 = empty_saves(system0, y0, model)

    def segment_step(carry, k):
        state, t_now, result, obs_acc, stats = carry
        ok = result == diffrax.RESULTS.successful
        t1 = jnp.where(ok, jnp.maximum(jnp.minimum(bounds[k + 1], stop), t_now), t_now)

        def advance(carry):
            state, t_now, result, obs_acc, stats = carry
            seg = jax.tree.map(lambda x: x[k], segments)
            system = assemble(structure, params, seg)
            sol = integrate_piece(system, state, t_now, t1, model)
            obs_acc, stats = merge_piece(sol, t_now, t1, ts, obs_acc, stats)
            nxt = jax.tree.map(lambda x: x[jnp.minimum(k + 1, bounds.shape[0] - 2)], segments)
            reached = (t_now < bounds[k + 1]) & (sol.t_end >= bounds[k + 1])
            grow = reached & (k + 1 < bounds.shape[0] - 1) & (nxt.active > seg.active)
            inserted = insert_node(sol.final, system, deployment_length(params, sol.t_end), nxt.active)
            final = jax.tree.map(lambda a, b: jnp.where(grow, a, b), inserted, sol.final)
            return final, sol.t_end, sol.result, obs_acc, stats

        # a segment over, not begun or after a failure is not assembled or integrated (vmapped, it is of no length)
        return jax.lax.cond(t1 > t_now, advance, lambda c: c, carry), None

    init = (y0, controls.start, diffrax.RESULTS.successful, obs0, stats0)
    carry, _ = jax.lax.scan(segment_step, init, jnp.arange(bounds.shape[0] - 1))
    t_now, result = carry[1], carry[2]

    settled = (result == diffrax.RESULTS.successful) & (t_now >= stop) & (t_now < controls.duration)
    t1 = jnp.where(settled, controls.duration, t_now)  # vmapped, both branches run: then of no length

    def settle(carry):
        state, t_now, result, obs_acc, stats = carry
        sol = integrate_piece(settled_system(structure, params), state, t_now, t1, model)
        obs_acc, stats = merge_piece(sol, t_now, t1, ts, obs_acc, stats)
        return sol.final, sol.t_end, sol.result, obs_acc, stats

    state, t_end, result, obs, stats = jax.lax.cond(settled, settle, lambda c: c, carry)
    return Solution(obs, state, t_end, result, stats)
