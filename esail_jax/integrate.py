"""The integration core: the one place that calls ``diffrax.diffeqsolve``.

Single runs (:func:`esail_jax.simulate.solve`), deployment segments
(:mod:`esail_jax.deployment`), sweep blocks (:mod:`esail_jax.sweep`, both
modes), gradients and tuning all integrate through :func:`integrate`. What
is written once here: the solver table, the projected step (diffrax has no
DAE solver, so every step ends with a projection onto the hub constraints),
the step-size controller and its jump times, the save points, the
non-finite event, the adjoint, the time chunks of a long run and the table
of run outcomes (:data:`STATUS`).
"""

from __future__ import annotations

import dataclasses
import functools
import math
import os
import threading
from collections.abc import Callable

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax.experimental import io_callback

from .config import SOLVER_CLASSES
from .dynamics import State, project, vector_field
from .observables import observe

SOLVERS = {name: getattr(diffrax, cls) for name, cls in SOLVER_CLASSES.items()}
"""``solver.method`` -> diffrax solver class (the names are ``config.SOLVER_CLASSES``)."""

ADJOINTS = {
    "checkpoint": diffrax.RecursiveCheckpointAdjoint,
    "forward": diffrax.ForwardMode,
    "direct": diffrax.DirectAdjoint,
}
"""Adjoint name -> diffrax adjoint: checkpointed reverse mode, forward mode (jvp/jacfwd), or both."""


@dataclasses.dataclass(frozen=True)
class SolverOptions:
    """Static integrator choices (hashable: a new value compiles anew)."""

    method: str = "dopri8"
    adaptive: bool = True
    max_steps: int = 10_000_000
    initial_state: str = "unstretched"
    progress: bool = False
    adjoint: str = "checkpoint"  # a key of ADJOINTS
    interruptible: bool = False  # end the solve at the next step on a stop request (a host callback per step)


def _float64(x):
    return jnp.asarray(x, jnp.float64)


class Controls(eqx.Module):
    """Traced integrator numbers: the time span ``[start, duration]`` (s), first step (s) and tolerances."""

    duration: jax.Array = eqx.field(converter=_float64)
    dt0: jax.Array = eqx.field(converter=_float64)
    rtol: jax.Array = eqx.field(converter=_float64)
    atol: jax.Array = eqx.field(converter=_float64)
    start: jax.Array = eqx.field(default=0.0, converter=_float64)


class Solution(eqx.Module):
    """What one solve returns.

    ``observables``: dict name -> (time, ...) saved at the save times
    (entries past ``t_end`` are unspecified); ``final``: the state at
    ``t_end`` (s); ``result``: the ``diffrax.RESULTS`` of the solve;
    ``stats``: diffrax's step counts (``num_steps``, ``num_accepted_steps``,
    ``num_rejected_steps``).
    """

    observables: dict
    final: State
    t_end: jax.Array
    result: diffrax.RESULTS
    stats: dict


# --------------------------------------------------------------------------
# Outcomes

STATUS = ("ok", "max_steps", "nonfinite", "failed", "slack", "constraint", "interrupted")
"""Every outcome of a run or sweep member; ``status_code`` indexes it."""


def status_code(result):
    """The index into :data:`STATUS` of a ``diffrax.RESULTS`` (traced or concrete)."""
    return jnp.where(
        result == diffrax.RESULTS.successful, 0,
        jnp.where(result == diffrax.RESULTS.max_steps_reached, 1,
                  jnp.where(result == diffrax.RESULTS.event_occurred, 2, 3)),
    )


def status_message(status: str, t_end: float, duration: float) -> str:
    """The message of a solver outcome (``ok``, ``max_steps``, ``nonfinite``, ``failed``)."""
    if status == "max_steps":
        return f"the solver reached solver.max_steps before t = {duration:g} s (stopped at t = {t_end:.6g} s)"
    if status == "nonfinite":
        return f"the state became non-finite at t = {t_end:.6g} s"
    if status == "failed":
        return f"the solver failed at t = {t_end:.6g} s"
    return "the run completed"


# --------------------------------------------------------------------------
# Time grids


def save_times(duration: float, interval: float) -> np.ndarray:
    """Saved times (s): ``0, interval, 2 interval, ...`` and the end of the run."""
    n = int(math.floor(duration / interval + 1e-9))
    ts = np.arange(n + 1) * interval
    if duration - ts[-1] > 1e-9 * max(duration, 1.0):
        ts = np.append(ts, duration)
    return ts


def chunk_ends(start: float, duration: float, interval: float | None) -> list[float]:
    """Chunk end times (s) after ``start``: the multiples of ``interval`` (None: one chunk), and ``duration``.

    The grid is anchored at t = 0, so a run resumed from any time ends its
    chunks where an uninterrupted run does.
    """
    if interval is None:
        return [duration]
    k = int(math.floor(start / interval * (1 + 1e-12))) + 1
    ends = []
    while k * interval < duration * (1 - 1e-12):
        ends.append(k * interval)
        k += 1
    return ends + [duration]


def jump_times(structure, params):
    """Sorted times (s) where the control law switches (the step controller lands on them), or None.

    ``params`` may be stacked (a sweep block): every member's window edges.
    """
    if structure.control_mode == "none":
        return None
    stop = jnp.where(jnp.isfinite(params.control_stop), params.control_stop, 0.0)
    return jnp.sort(jnp.concatenate([jnp.ravel(params.control_start), jnp.ravel(stop)]))


# --------------------------------------------------------------------------
# The projected step


def project_step(t0, t1, y0, y1, y_error, args, solver_state):
    """After-step hook of a single run: project the new state onto the hub constraints at ``t1``."""
    return project(y1, args, t1), y_error, solver_state


@functools.cache
def stepper(method: str, after: Callable):
    """diffrax's ``method`` whose every step ends with ``after``.

    ``after(t0, t1, y0, y1, y_error, args, solver_state) -> (y1, y_error, solver_state)``

    ``after`` is a module-level function (it is part of the class identity,
    so one class, and one compile, serves every call).
    """
    base = SOLVERS[method]

    def step(self, terms, t0, t1, y0, args, solver_state, made_jump):
        y1, y_error, dense_info, solver_state, result = base.step(
            self, terms, t0, t1, y0, args, solver_state, made_jump
        )
        y1, y_error, solver_state = after(t0, t1, y0, y1, y_error, args, solver_state)
        return y1, y_error, dense_info, solver_state, result

    return type(f"Stepped{base.__name__}", (base,), {"step": step})


def _nonfinite(t, y, args, **kwargs):
    """Event condition: the state holds a NaN or an infinity."""
    return ~jnp.all(jnp.stack([jnp.all(jnp.isfinite(x)) for x in jax.tree.leaves(y)]))


class Watch:
    """The host side of interruptible solves (class attributes: one per process).

    ``stop``: once set, every interruptible solve ends at its next step.
    ``wakeup_fd``: the read end of a ``signal.set_wakeup_fd`` pipe. A compiled
    solve holds the main thread, so Python signal handlers run only after it
    returns; the C-level handler still writes the signal number to this pipe
    at once, and the per-step callback reads it. ``on_start``: called once
    from the first step's callback (the solve is compiled and integrating).
    """

    stop = threading.Event()
    wakeup_fd: int | None = None
    on_start: Callable[[], None] | None = None


def _stop_now(t):
    """Host callback of every step of an interruptible solve (at time ``t``): whether to stop."""
    if Watch.on_start is not None:
        notify, Watch.on_start = Watch.on_start, None
        notify()
    if not Watch.stop.is_set() and Watch.wakeup_fd is not None:
        try:
            if os.read(Watch.wakeup_fd, 512):
                Watch.stop.set()
        except BlockingIOError:
            pass
    return np.bool_(Watch.stop.is_set())


def _stop_requested(t, y, args, **kwargs):
    """Event condition: a stop was asked for (read on the host once per step).

    An ``io_callback`` of ``t``: a side effect XLA must not hoist out of the step loop.
    """
    return io_callback(_stop_now, jax.ShapeDtypeStruct((), jnp.bool_), t, ordered=False)


def integrate(
    field,
    y0,
    args,
    t0,
    t1,
    ts,
    observe_fn,
    *,
    options: SolverOptions,
    controls: Controls,
    jumps=None,
    after: Callable = project_step,
    norm=None,
    stop_on_nonfinite: bool = True,
) -> Solution:
    """One ``diffeqsolve`` from ``t0`` to ``t1`` (s), saving ``observe_fn(t, y, args)`` at ``ts``.

    Arguments:
        field: the vector field ``(t, y, args) -> dy/dt``.
        y0: the initial state (any PyTree; a :class:`State` or a sweep block).
        args: what ``field``, ``after`` and ``observe_fn`` receive (a System, or a block of them).
        ts: saved times (s), inside ``[t0, t1]``.
        options: static choices (method, adaptive, max_steps, progress, adjoint).
        controls: traced ``dt0``, ``rtol``, ``atol`` (its time span is not read here).
        jumps: sorted times the adaptive controller must step to exactly.
        after: the after-step hook of :func:`stepper` (default: the constraint projection).
        norm: the controller's error norm (default: diffrax's RMS norm).
        stop_on_nonfinite: end the solve with ``RESULTS.event_occurred`` when the state goes non-finite.

    With ``options.interruptible`` the solve also ends (``RESULTS.event_occurred``,
    the state at the end of that step saved) at the first step after a stop
    is asked for (:class:`Watch`); the caller tells the two events apart by
    ``Watch.stop``.

    Returns:
        A :class:`Solution`; ``throw=False``, so a failure is in ``result``.
    """
    if options.adaptive:
        kw = {} if norm is None else {"norm": norm}
        controller = diffrax.PIDController(rtol=controls.rtol, atol=controls.atol, jump_ts=jumps, **kw)
    else:
        controller = diffrax.ConstantStepSize()
    meter = diffrax.TqdmProgressMeter(refresh_steps=1000) if options.progress else diffrax.NoProgressMeter()
    saveat = diffrax.SaveAt(subs=[diffrax.SubSaveAt(ts=ts, fn=observe_fn), diffrax.SubSaveAt(t1=True)])
    conditions = ([_nonfinite] if stop_on_nonfinite else []) + ([_stop_requested] if options.interruptible else [])
    sol = diffrax.diffeqsolve(
        diffrax.ODETerm(field),
        stepper(options.method, after)(),
        t0=t0,
        t1=t1,
        dt0=controls.dt0,
        y0=y0,
        args=args,
        saveat=saveat,
        stepsize_controller=controller,
        max_steps=options.max_steps,
        event=diffrax.Event(conditions[0] if len(conditions) == 1 else conditions) if conditions else None,
        progress_meter=meter,
        adjoint=ADJOINTS[options.adjoint](),
        throw=False,
    )
    obs, final = sol.ys
    return Solution(obs, jax.tree.map(lambda x: x[0], final), sol.ts[1][0], sol.result, sol.stats)


def _observe_projected(t, y, system):
    """Observables of a state projected at ``t`` (dense output between projected steps drifts ~1e-8)."""
    return observe(t, project(y, system, t), system)


def integrate_system(system, y0, t0, t1, ts, *, options: SolverOptions, controls: Controls) -> Solution:
    """:func:`integrate` of one assembled :class:`~esail_jax.system.System` (the single-run case)."""
    jumps = jump_times(system.structure, system.params) if options.adaptive else None
    return integrate(vector_field, y0, system, t0, t1, ts, _observe_projected,
                     options=options, controls=controls, jumps=jumps)
