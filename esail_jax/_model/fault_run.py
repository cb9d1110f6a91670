"""The piece-by-piece solve of a run with faults (:mod:`esail_jax._model.faults`): split at each fault's time."""

import diffrax
import jax
import jax.numpy as jnp

from .dynamics import State, ends, evaluate, unit
from .faults import cut_columns, faults_in_effect, of_kind, one_hot
from .gather import nodes
from .system import assemble
from .._solvers.integrate import Solution, empty_saves, integrate_piece, merge_piece

__all__ = ["solve_faulted", "split"]


def split(state, system, newly):
    """The state at a cut's time with the cuts in ``newly`` (F,) made: each cut's ends ``A`` and ``B`` at the
    material point of the severed element, with its velocity (``B`` at rest for a cut at a node)."""
    s, p = system.structure, system.params
    cuts = of_kind(s, "cut")
    if not cuts.shape[0]:
        return state
    where = faults_in_effect(s, p, jnp.ones(len(s.faults)))  # every cut's element, as if it had happened
    frac = p.fault_fraction[cuts]
    cols = cut_columns(s)
    made = newly[cuts]

    def place(q):
        _, main, _ = nodes(q, s, system.anchor_coeffs)
        xa, xb = ends(main)
        return (jnp.einsum("cte,kte->kc", where.hit, xa) * (1.0 - frac)
                + jnp.einsum("cte,kte->kc", where.hit, xb) * frac)

    def update(q, point, rest_b):
        a = jnp.where(made > 0, point, q[:, cols[:, 0]])
        b = jnp.where(made > 0, jnp.where(rest_b, point, jnp.zeros_like(point)), q[:, cols[:, 1]])
        return q.at[:, cols[:, 0]].set(a).at[:, cols[:, 1]].set(b)

    q = update(state.q, place(state.q), jnp.ones_like(frac, bool))
    qd = update(state.qd, place(state.qd), frac < 1.0)
    return State(q, qd)


def control_forces(t, state, system):
    """Each remote unit's control force (m,) N along its spin direction at ``t`` (s), as the vector field has it."""
    ev = evaluate(t, state, system)
    ru = ev.main[:, :, -1] - ev.hub[:, :1]
    return jnp.sum(ev.control_force * unit(jnp.cross(ev.spin_normal[:, None], ru, axis=0)), axis=0)


def solve_faulted(model, y0) -> Solution:
    """:func:`esail_jax._drivers.simulate.solve` of a run with faults, from ``y0``.

    One solve per piece between the faults' times in a ``lax.scan`` (pieces
    outside ``[controls.start, controls.duration]`` are of no length and
    skipped); at the end of a piece that reaches a fault's time the state is
    split (:func:`split`) and a stuck thruster's force read. Faults at or
    before ``controls.start`` are in effect from the start (a run continued
    from a segment's end has made them already). The solution's ``frozen`` (F,)
    holds the force each stuck thruster was frozen at, for the next segment.
    """
    structure, params, controls, ts = model.structure, model.params, model.controls, model.ts
    times = params.fault_time
    count = times.shape[0]
    bounds = jnp.concatenate([jnp.sort(times), controls.duration[None]])
    frozen0 = params.fault_value * params.fault_given
    reads = jnp.asarray([kind == "stuck_thruster" for kind in structure.faults]) & (params.fault_given == 0)

    def on_at(t):
        return (times <= t).astype(jnp.float64)

    def system_at(t, frozen):
        return assemble(structure, params, on=on_at(t), frozen=frozen)

    obs0, stats0 = empty_saves(system_at(controls.start, frozen0), y0, model)

    def step(carry, k):
        state, t_now, result, obs_acc, stats, frozen = carry
        ok = result == diffrax.RESULTS.successful
        t1 = jnp.where(ok, jnp.clip(bounds[k], t_now, controls.duration), t_now)

        def advance(carry):
            state, t_now, result, obs_acc, stats, frozen = carry
            system = system_at(t_now, frozen)
            sol = integrate_piece(system, state, t_now, t1, model)
            obs_acc, stats = merge_piece(sol, t_now, t1, ts, obs_acc, stats)
            newly = ((times > t_now) & (times <= sol.t_end)).astype(jnp.float64)
            read = one_hot(params.fault_tether, structure.count) @ control_forces(sol.t_end, sol.final, system)
            frozen = jnp.where(reads & (newly > 0), read, frozen)  # the law's force at its time
            final = split(sol.final, system, newly)
            return final, sol.t_end, sol.result, obs_acc, stats, frozen

        return jax.lax.cond(t1 > t_now, advance, lambda c: c, carry), None

    init = (y0, controls.start, diffrax.RESULTS.successful, obs0, stats0, frozen0)
    carry, _ = jax.lax.scan(step, init, jnp.arange(count + 1))
    state, t_end, result, obs, stats, frozen = carry
    return Solution(obs, state, t_end, result, stats, frozen=frozen)
