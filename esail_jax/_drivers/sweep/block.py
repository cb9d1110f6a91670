"""One block of sweep members on one device: their starts, and their solve in either mode."""

from __future__ import annotations

import functools

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ..._model.model import Model
from ..._solvers.integrate import STATUS, outcome
from ..._solvers.shared import solve_shared
from ..simulate import solve, start

__all__ = ["BlockResult", "block", "block_starts", "not_started", "solve_block"]


class BlockResult(eqx.Module):
    """What a block of B members returns (arrays, or numpy once on the host).

    ``observables``: dict name -> (B, time, ...); ``t_end`` (B,) s the time
    each member reached; ``code`` (B,) its solver outcome, an index into
    :data:`STATUS`; ``steps`` (B,) solver steps (the block's, in mode ``"shared"``).
    """

    observables: dict
    t_end: jax.Array
    code: jax.Array
    steps: jax.Array


def _block_independent(structure, options, params, controls, ts, state0):
    def member(p, c, y0):
        return solve(Model(structure=structure, options=options, params=p, controls=c, ts=ts), y0)

    sol = jax.vmap(member)(params, controls, state0)
    return BlockResult(sol.observables, sol.t_end, outcome(sol.result), sol.stats["num_steps"])


def block(structure, options, mode, params, controls, ts, state0):
    if mode == "shared":
        return BlockResult(*solve_shared(structure, options, params, controls, ts, state0))
    return _block_independent(structure, options, params, controls, ts, state0)


@functools.partial(jax.jit, static_argnums=(0, 1))
def block_starts(structure, options, params, controls):
    """Every member's initial :class:`~esail_jax._model.dynamics.State` (leaves ``(B, 3, n)``), as a single run's.

    Member by member (``lax.map``), in a program of its own outside
    ``shard_map``, so that one device and several start every block alike.
    """
    ts = jnp.zeros(1)
    return jax.lax.map(lambda pc: start(Model(structure=structure, options=options, params=pc[0],
                                              controls=pc[1], ts=ts)), (params, controls))


@functools.partial(jax.jit, static_argnums=(0, 1, 2))
def solve_block(structure, options, mode, params, controls, ts, state0):
    """Integrate one block of members on one device from ``state0`` (:func:`block_starts`).

    ``params`` and ``controls`` are stacked (every leaf ``(B,)``), ``ts`` the
    saved times. Returns a :class:`BlockResult`.
    One compile per (structure, options, mode, B).
    """
    return block(structure, options, mode, params, controls, ts, state0)


def not_started(like: BlockResult, count: int) -> BlockResult:
    """``count`` members a stop request kept from starting: ``interrupted`` at t = 0, nothing saved."""
    return BlockResult(
        {k: np.full((count,) + v.shape[1:], np.nan) for k, v in like.observables.items()},
        np.zeros(count), np.full(count, STATUS.index("interrupted")), np.zeros(count, np.int64),
    )
