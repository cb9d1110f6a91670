"""The shared-step block: B members of one structure integrated as one state, with one step size.

The block's state is ``((B,) State, t_dead (B,))``. The vector field, the
constraint projection and the Rosenbrock-W step matrix are ``vmap``-ed over
members inside one step, the observables over members at each saved time;
the error norm is the maximum over members of each member's RMS error, so
every member meets the tolerances; there is no batched ``while_loop``: the solver's control flow
(accept/reject, saving, interpolation) runs once per step for the whole
block. A member whose state becomes non-finite is frozen (rates zero, error
ignored) at ``t_dead``; the others go on.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp

from .._model import stiffness
from .._model.dynamics import project, vector_field
from .._model.observables import observe
from .._model.system import assemble
from . import rosenbrock
from .integrate import STATUS, integrate, jump_times, outcome, step_limit

__all__ = ["KILL_FLOOR", "freeze_or_project", "solve_shared"]

_NONFINITE = STATUS.index("nonfinite")

KILL_FLOOR = 1e-10
"""A member still failing at steps of at most this fraction of the duration is frozen."""


def _bcast(mask, x):
    return mask.reshape(mask.shape + (1,) * (x.ndim - mask.ndim))


def _member_finite(tree):
    """(B,) whether every entry of each member's slice of ``tree`` is finite."""
    ok = None
    for x in jax.tree.leaves(tree):
        f = jnp.all(jnp.isfinite(x.reshape(x.shape[0], -1)), axis=1)
        ok = f if ok is None else ok & f
    return ok


def _where_member(mask, a, b):
    return jax.tree.map(lambda x, y: jnp.where(_bcast(mask, x), x, y), a, b)


def _shared_field(t, y, args):
    """Rates of every member; a frozen member (``t_dead`` finite) has zero rates."""
    systems, _ = args
    state, t_dead = y
    rates = jax.vmap(vector_field, in_axes=(None, 0, 0))(t, state, systems)
    alive = ~jnp.isfinite(t_dead)
    rates = jax.tree.map(lambda r: jnp.where(_bcast(alive, r), r, 0.0), rates)
    return rates, jnp.zeros_like(t_dead)


def _shared_norm(scaled_error):
    """Max over members of each member's RMS scaled error (NaN counts as infinite)."""
    state, _ = scaled_error
    leaves = jax.tree.leaves(state)
    sq = sum(jnp.sum(x.reshape(x.shape[0], -1) ** 2, axis=1) for x in leaves)
    rms = jnp.sqrt(sq / sum(x[0].size for x in leaves))
    return jnp.max(jnp.where(jnp.isnan(rms), jnp.inf, rms))


def _zero_nonfinite(x):
    if eqx.is_inexact_array(x):
        return jnp.where(jnp.isfinite(x), x, jnp.zeros_like(x))
    return x


def freeze_or_project(t0, t1, y0, y1, y_error, args, solver_state):
    """After-step hook of a ``"shared"`` block ``((B,) State, t_dead (B,))``: project, or freeze a failing member.

    Every member is projected onto its hub constraints. A live member whose
    new state or error is non-finite makes the step fail (infinite error:
    the step is retried smaller) unless the step is already below ``floor``
    (``args[1]``), in which case that member is frozen at its last state and
    its ``t_dead`` set; a frozen member's error is zero, so it never holds
    the others back.
    """
    systems, floor = args
    state0, dead0 = y0
    state1 = jax.vmap(project, in_axes=(0, 0, None))(y1[0], systems, t1)
    alive = ~jnp.isfinite(dead0)
    ok = _member_finite(state1) & _member_finite(y_error[0])
    keep = alive & ok
    retry = alive & ~ok & ((t1 - t0) > floor)
    kill = alive & ~ok & ~retry
    state1 = _where_member(keep, state1, state0)
    error = jax.tree.map(
        lambda e: jnp.where(_bcast(keep, e), e, jnp.where(_bcast(retry, e), jnp.inf, 0.0)), y_error[0]
    )
    dead1 = jnp.where(kill, t0, dead0)
    solver_state = jax.tree.map(_zero_nonfinite, solver_state)
    return (state1, dead1), (error, jnp.zeros_like(dead0)), solver_state


def _shared_factor(t, y, args, shift):
    """The Rosenbrock-W step matrix of every member of a ``"shared"`` block."""
    return jax.vmap(stiffness.factor, in_axes=(None, 0, 0, None))(t, y[0], args[0], shift)


def _shared_solve(factors, r, args):
    """Every member's stage solve; ``t_dead`` has no rate (``u = r / shift``)."""
    return jax.vmap(stiffness.solve)(factors, r[0], args[0]), r[1] / factors.shift[0]


_SHARED_W = rosenbrock.Linearisation(_shared_factor, _shared_solve)


def _observe_block(t, y, args):
    """Every member's observables of its dense-output state projected at ``t`` (as a single run's)."""
    return jax.vmap(lambda state, system: observe(t, project(state, system, t), system))(y[0], args[0])


def solve_shared(structure, options, params, controls, ts, state0):
    """Integrate B members (``params``, ``controls`` stacked, leaves ``(B,)``; ``state0`` leaves ``(B, 3, n)``).

    The members share ``controls[0]``'s duration, first step and
    tolerances. Returns ``(observables, t_end, code, steps)``: dict name ->
    ``(B, time, ...)``, the time (s) each member reached, its outcome (an
    index into ``STATUS``) and the block's step count, each ``(B,)``.
    """
    # Assembly runs member by member (lax.map): vmapped, the mass-matrix
    # factorisation becomes XLA's batched triangular solve, ~10x slower per
    # member on a CPU than the unbatched one.
    systems = jax.lax.map(lambda p: assemble(structure, p), params)
    size = jax.tree.leaves(params)[0].shape[0]
    shared = jax.tree.map(lambda x: x[0], controls)  # the members share duration, dt0 and tolerances
    duration = shared.duration
    limits = jax.vmap(lambda system, q: step_limit(options.method, system, q))(systems, state0.q)  # None, or (B,) s
    sol = integrate(
        _shared_field, (state0, jnp.full((size,), jnp.inf)), (systems, KILL_FLOOR * duration),
        0.0, duration, ts, _observe_block, options=options, controls=shared,
        jumps=jump_times(structure, params) if options.adaptive else None,
        after=freeze_or_project, norm=_shared_norm, stop_on_nonfinite=False, linearisation=_SHARED_W,
        dtmax=None if limits is None else jnp.min(limits),
    )
    obs = {k: jnp.moveaxis(v, 0, 1) for k, v in sol.observables.items()}
    t_dead = sol.final[1]
    killed = jnp.isfinite(t_dead)
    t_end = jnp.where(killed, t_dead, sol.t_end)
    code = jnp.where(killed, _NONFINITE, outcome(sol.result))
    steps = jnp.broadcast_to(sol.stats["num_steps"], (size,))
    return obs, t_end, code, steps
