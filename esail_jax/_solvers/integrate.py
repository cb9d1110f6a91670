"""The integration core: the one place that calls ``diffrax.diffeqsolve``.

Single runs (:func:`esail_jax._drivers.simulate.solve`), deployment segments
(:mod:`esail_jax._model.deployment`), sweep blocks (:mod:`esail_jax._drivers.sweep`, both
modes), gradients and tuning all integrate through :func:`integrate`. What
is written once here: the solver table, the projected step (diffrax has no
DAE solver, so every step ends with a projection onto the hub constraints),
the step-size controller and its jump times, the save points, the
non-finite event, the adjoint, the time chunks and step segments of a long
run and the table of run outcomes (:data:`STATUS`).
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Callable

import diffrax
import equinox as eqx
import equinox.internal as eqxi
import jax
import jax.numpy as jnp
import numpy as np
from jax.experimental import io_callback

from .._runtime import precision, signals
from .._runtime.compat import input_checks_as_nan
from . import rk4, rosenbrock
from ..config import SCHEMA, SOLVER_CLASSES, default_config, solver_choice
from .._model.dynamics import State, project, taut, vector_field
from .._model.linear import frequency_bound
from .._model.observables import observe

SOLVERS = {name: next(getattr(m, cls) for m in (rk4, rosenbrock, diffrax) if hasattr(m, cls))
           for name, cls in SOLVER_CLASSES.items()}
"""``solver.method`` -> solver class: :mod:`esail_jax._solvers.rk4`'s, :mod:`esail_jax._solvers.rosenbrock`'s or diffrax's
(the names are ``config.SOLVER_CLASSES``)."""

ADJOINTS = {
    "checkpoint": diffrax.RecursiveCheckpointAdjoint,
    "forward": diffrax.ForwardMode,
    "direct": diffrax.DirectAdjoint,
}
"""Adjoint name -> diffrax adjoint: checkpointed reverse mode, forward mode (jvp/jacfwd), or both."""


_DEFAULT = solver_choice(default_config())  # the method and tolerances the default config integrates with


@dataclasses.dataclass(frozen=True)
class SolverOptions:
    """Static integrator choices (hashable: a new value compiles anew); the defaults are the default config's."""

    method: str = _DEFAULT.method
    adaptive: bool = SCHEMA["solver"]["adaptive"].default
    max_steps: int = SCHEMA["solver"]["max_steps"].default
    initial_state: str = SCHEMA["initial"]["state"].default
    adjoint: str = "checkpoint"  # a key of ADJOINTS
    interruptible: bool = False  # ask the host every WATCH_EVERY accepted steps whether to stop (esail_jax._runtime.signals)
    count_slack: bool = False  # count the elements' slack/taut transitions (Solution.crossings)


class Controls(eqx.Module):
    """Traced integrator numbers: the time span ``[start, duration]`` (s), first step (s) and tolerances."""

    duration: jax.Array = eqx.field(converter=precision.float64)
    dt0: jax.Array = eqx.field(converter=precision.float64)
    rtol: jax.Array = eqx.field(converter=precision.float64)
    atol: jax.Array = eqx.field(converter=precision.float64)
    start: jax.Array = eqx.field(default=0.0, converter=precision.float64)

    @classmethod
    def defaults(cls, duration) -> "Controls":
        """The default config's first step and tolerances over ``[0, duration]`` (s)."""
        return cls(duration=duration, dt0=SCHEMA["solver"]["dt0"].default, rtol=_DEFAULT.rtol, atol=_DEFAULT.atol)


class Solution(eqx.Module):
    """What one solve returns.

    ``observables``: dict name -> (time, ...) saved at the save times
    (entries past ``t_end`` are unspecified); ``final``: the state at
    ``t_end`` (s); ``result``: the ``diffrax.RESULTS`` of the solve;
    ``stats``: diffrax's step counts (``num_steps``, ``num_accepted_steps``,
    ``num_rejected_steps``); ``crossings``: how many times an element
    changed between slack and taut from one accepted step to the next, and
    ``first_crossing`` (s) the end of the first step where one did (``inf``
    if none); both are ``0``, ``inf`` unless the solve counted them
    (``SolverOptions.count_slack``); ``frozen`` (F,) the force (N) each
    stuck thruster of a run with faults is frozen at (0 for the others).
    """

    observables: dict
    final: State
    t_end: jax.Array
    result: diffrax.RESULTS
    stats: dict
    crossings: jax.Array = eqx.field(default_factory=lambda: jnp.zeros((), jnp.int64))
    first_crossing: jax.Array = eqx.field(default_factory=lambda: jnp.asarray(jnp.inf))
    frozen: jax.Array = eqx.field(default_factory=lambda: jnp.zeros(0))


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


STOPPED = diffrax.RESULTS.max_steps_rejected
"""The result an interruptible solve ends with on a stop request. diffrax has no result for a
stop from outside, and a step's ``event_occurred`` is overridden by the controller's
result, so the step reports ``max_steps_rejected``, which only diffrax's
``ClipStepSizeController`` produces otherwise (never used here)."""


def outcome(result):
    """:func:`status_code` of a solve, with a stop request (:data:`STOPPED`) ``interrupted``."""
    return jnp.where(result == STOPPED, STATUS.index("interrupted"), status_code(result))


def status_message(status: str, t_end: float, duration: float) -> str:
    """The message of a solver outcome (``ok``, ``max_steps``, ``nonfinite``, ``failed``, ``interrupted``)."""
    if status == "interrupted":
        return f"interrupted at t = {t_end:.6g} s"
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


SEGMENT_STEPS = 8000
"""A single run's solve takes at most this many steps per call (:func:`esail_jax._drivers.simulate.simulate`
calls it again from where it stopped): between two calls the host draws the progress bar and acts on
a stop request, with no callback from inside the compiled solve (which would keep it out of the
compilation cache). Each call restarts the step-size controller at ``solver.dt0`` and costs ~20 ms
more than its steps on a small sail, so a 4 x 8 sail's 64 000 fixed steps take 1.4x as long in
segments of 1 000; 8 000 are 0.7 s of the paper's sail and ~4 s of a deploying one between two
looks at the host."""


SAVE_WINDOW = 256
"""A single run's segment is handed at most this many of the saved times (:func:`save_window`), those
after its start, so its solve's save buffer and compiled shape do not grow with the run's length
(diffrax evaluates the observables at every save time it is given)."""


def save_window(ts: np.ndarray, t_now: float, t1: float, first: bool, size: int):
    """The saved times a segment from ``t_now`` towards ``t1`` (s) is handed: ``(window, count, t_stop)``.

    ``window`` (size,): the first ``size`` of ``ts`` after ``t_now`` (from
    ``t_now`` on if ``first``) up to ``t1``, padded with ``t_stop``; ``count``
    of them are real; the segment ends at ``t_stop``: ``t1``, or the last
    time of a full window with more saves before ``t1``.
    """
    tol = 1e-12
    after = ts >= t_now - tol if first else ts > t_now * (1 + tol) + tol
    ahead = ts[after & (ts <= t1 * (1 + tol) + tol)]
    t_stop = float(ahead[size - 1]) if len(ahead) > size else t1
    real = ahead[:size]
    return np.concatenate([real, np.full(size - len(real), t_stop)]), len(real), t_stop


def jump_times(structure, params):
    """Sorted times (s) where the control law switches (the step controller lands on them), or None.

    ``params`` may be stacked (a sweep block): every member's window edges.
    """
    if structure.control_mode == "none":
        return None
    stop = jnp.where(jnp.isfinite(params.control_stop), params.control_stop, 0.0)
    return jnp.sort(jnp.concatenate([jnp.ravel(params.control_start), jnp.ravel(stop)]))


REACH = {"rk4": (rk4.IMAGINARY_LIMIT, rk4.HALF_DISK_LIMIT, rk4.REAL_LIMIT), "dopri8": (3.7020, 3.7020, 5.1666)}
"""How far the stability region of each method ``auto`` picks reaches: up the imaginary axis, the
radius of the largest half-disk of the left half-plane inside it, and along the negative real axis.
Dopri8's (``|R| - 1 < 1e-6``, from diffrax's tableau) comes closest to the origin on the imaginary axis."""


def step_limit(method: str, system, q0, t0=0.0, t1=0.0):
    """The largest step (s) the adaptive controller may propose for ``method`` from ``t0`` to ``t1`` (s)
    and positions ``q0`` (3, n) m, or None.

    Where the axial modes are not excited (the spinning equilibrium, a
    deploying sail between node releases) RK4 and Dopri8 step at their
    stability limits; a controller free to propose a step past it has the
    step rejected (a face-on sail under RK4: one step in four; the 10 km
    hub-control sail under Dopri8: one in seven over 10 h; the paper's
    deployment under Dopri8: one in five while the reels pay out). The
    limit is 0.99 of the step that keeps every mode inside the method's
    :data:`REACH`, from the bound ``w`` (rad/s) of
    :func:`~esail_jax._model.linear.frequency_bound` on the fastest mode; for
    a deploying sail the larger of the bounds at ``t0`` and ``t1``, whose
    elements only lengthen and whose point masses change by a few percent
    in between. With Kelvin-Voigt damping ``tau`` (s) proportional to the
    stiffness a mode of frequency ``v`` has ``lambda^2 + tau v^2 lambda + v^2 = 0``:
    ``|lambda| = v`` while ``tau v <= 2`` (within the half-disk's reach; on
    the imaginary axis undamped), real beyond, the larger root up to that of
    ``w`` (within the real axis's reach). The bound lies 2-8 % above the
    Jacobian's fastest mode, so the limit is never past the true one. None
    for other methods and a sail with a cut tether (its pieces change during the run).
    """
    s = system.structure
    if method not in REACH or s.cuts:
        return None
    p = system.params
    w = frequency_bound(system.at(t0), q0)
    if s.deployment:
        w = jnp.maximum(w, frequency_bound(system.at(t1), q0))
    w, tau = jax.lax.stop_gradient((w, jnp.maximum(p.main_damping, p.aux_damping if s.aux else 0.0)))
    imaginary, disk, real = REACH[method]
    damped, overdamped = tau > 0, tau * w > 2.0
    oscillating = jnp.where(damped, disk / jnp.minimum(w, 2.0 / jnp.where(damped, tau, 1.0)), imaginary / w)
    root = 0.5 * (tau * w**2 + jnp.sqrt(jnp.maximum((tau * w**2) ** 2 - 4.0 * w**2, 0.0)))  # 1/s
    decaying = jnp.where(overdamped, real / jnp.where(overdamped, root, 1.0), jnp.inf)
    return 0.99 * jnp.minimum(oscillating, decaying)


# --------------------------------------------------------------------------
# The projected step


def project_step(t0, t1, y0, y1, y_error, args, solver_state):
    """After-step hook of a single run: project the new state onto the hub constraints at ``t1``."""
    return project(y1, args, t1), y_error, solver_state


WATCH_EVERY = 128
"""An interruptible solve calls the host once per this many accepted steps (a host callback costs
~0.2 ms on XLA:CPU, an RK4 step of the paper's sail ~0.09 ms, a Dopri8 step ~0.3 ms: 0.5-2 % of
the run)."""


def _ask_host(accepted):
    """Whether to stop, from the host (:func:`esail_jax._runtime.signals.on_step`), every :data:`WATCH_EVERY` accepted steps.

    ``accepted``: accepted steps so far. The operand carries no tangent, so
    reverse- and forward-mode solves can hold it.
    """
    accepted = jax.lax.stop_gradient(accepted)
    due = eqxi.nonbatchable(eqxi.unvmap_max(accepted) % WATCH_EVERY == 0)
    return jax.lax.cond(
        due,
        lambda n: io_callback(signals.on_step, jax.ShapeDtypeStruct((), jnp.bool_), n, ordered=False),
        lambda n: jnp.bool_(False),
        accepted,
    )


@functools.cache
def stepper(method: str, after: Callable, interruptible: bool = False, switches: Callable | None = None):
    """diffrax's ``method`` whose every step ends with ``after``.

    ``after(t0, t1, y0, y1, y_error, args, solver_state) -> (y1, y_error, solver_state)``

    ``after`` and ``switches`` are module-level functions (they are part of
    the class identity, so one class, and one compile, serves every call).

    ``interruptible``: the solver state also counts accepted steps (a rejected
    step's state is discarded, so the count holds), and every
    :data:`WATCH_EVERY` of them the step asks the host whether to stop
    (:func:`_ask_host`); a stop ends the solve after this step (once
    accepted) with :data:`STOPPED`, its saves and final state kept.

    ``switches(t, y, args) -> bool array``: the side of a switch each part
    of the model is on (e.g. each element taut or slack). The solver state
    then also carries the last accepted pattern, the number of parts that
    changed side between accepted steps and the first time one did
    (:attr:`Solution.crossings`).
    """
    base = SOLVERS[method]

    def init(self, terms, t0, t1, y0, args):
        state = base.init(self, terms, t0, t1, y0, args)
        extra = {}
        if interruptible:
            extra["accepted"] = jnp.zeros((), jnp.int64)
        if switches is not None:
            extra["pattern"] = switches(t0, y0, args)
            extra["crossings"] = jnp.zeros((), jnp.int64)
            extra["first_crossing"] = jnp.asarray(jnp.inf, jnp.float64)
        return (state, extra) if extra else state

    def step(self, terms, t0, t1, y0, args, solver_state, made_jump):
        extra = {}
        if interruptible or switches is not None:
            solver_state, extra = solver_state
        if interruptible:
            stop = _ask_host(extra["accepted"])
        y1, y_error, dense_info, solver_state, result = base.step(
            self, terms, t0, t1, y0, args, solver_state, made_jump
        )
        y1, y_error, solver_state = after(t0, t1, y0, y1, y_error, args, solver_state)
        if interruptible:
            result = diffrax.RESULTS.where(stop, STOPPED, result)
            extra = {**extra, "accepted": extra["accepted"] + 1}
        if switches is not None:
            pattern = jax.lax.stop_gradient(switches(t1, y1, args))
            changed = jnp.sum(pattern != extra["pattern"])
            first = jnp.where((changed > 0) & jnp.isinf(extra["first_crossing"]), t1, extra["first_crossing"])
            extra = {**extra, "pattern": pattern, "crossings": extra["crossings"] + changed,
                     "first_crossing": jax.lax.stop_gradient(first)}
        return y1, y_error, dense_info, (solver_state, extra) if extra else solver_state, result

    name = f"{'Watched' if interruptible else 'Stepped'}{'Switching' if switches else ''}{base.__name__}"
    return type(name, (base,), {"init": init, "step": step})


def _nonfinite(t, y, args, **kwargs):
    """Event condition: the state holds a NaN or an infinity."""
    return ~jnp.all(jnp.stack([jnp.all(jnp.isfinite(x)) for x in jax.tree.leaves(y)]))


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
    linearisation: rosenbrock.Linearisation | None = None,
    switches: Callable | None = None,
    dtmax=None,
) -> Solution:
    """One ``diffeqsolve`` from ``t0`` to ``t1`` (s), saving ``observe_fn(t, y, args)`` at ``ts`` (:func:`observe_saved`).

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
        linearisation: how a Rosenbrock-W method gets its ``W`` from ``(t, y, args)``
            (default :data:`esail_jax._solvers.rosenbrock.TETHERS`, for a single System; unused by explicit methods).
        switches: a module-level ``(t, y, args) -> bool array`` whose changes between
            accepted steps are counted (:func:`stepper`, :attr:`Solution.crossings`).
        dtmax: the largest step (s) the adaptive controller may propose (:func:`step_limit`; None: any;
            unused by fixed steps).

    With ``options.interruptible`` (sweeps and tuning, whose solves are not
    split in segments) the solve asks the host every :data:`WATCH_EVERY`
    accepted steps whether to stop (:mod:`esail_jax._runtime.signals`), and ends
    (:data:`STOPPED`, the state at the end of that step saved) at the first
    report after a stop is asked for (:func:`outcome`: ``interrupted``).

    Returns:
        A :class:`Solution`; ``throw=False``, so a failure is in ``result``.
    """
    if options.adaptive:
        kw = {} if norm is None else {"norm": norm}
        controller = diffrax.PIDController(rtol=controls.rtol, atol=controls.atol, jump_ts=jumps, dtmax=dtmax, **kw)
    else:
        controller = diffrax.ConstantStepSize()
    saveat = diffrax.SaveAt(subs=[diffrax.SubSaveAt(ts=ts), diffrax.SubSaveAt(t1=True)],
                            solver_state=switches is not None)
    solver = stepper(options.method, after, options.interruptible, switches)
    implicit = linearisation is not None and issubclass(solver, rosenbrock.RosenbrockW)
    with input_checks_as_nan():
        sol = diffrax.diffeqsolve(
            diffrax.ODETerm(field),
            solver(linearisation=linearisation) if implicit else solver(),
            t0=t0,
            t1=t1,
            dt0=controls.dt0,
            y0=y0,
            args=args,
            saveat=saveat,
            stepsize_controller=controller,
            max_steps=options.max_steps,
            event=diffrax.Event(_nonfinite) if stop_on_nonfinite else None,
            adjoint=ADJOINTS[options.adjoint](),
            throw=False,
        )
    states, final = sol.ys
    t_end = sol.ts[1][0]
    obs = observe_saved(observe_fn, ts, states, t_end, y0, args)
    out = Solution(obs, jax.tree.map(lambda x: x[0], final), t_end, sol.result, sol.stats)
    if switches is None:
        return out
    extra = sol.solver_state[1]
    return eqx.tree_at(lambda o: (o.crossings, o.first_crossing), out, (extra["crossings"], extra["first_crossing"]))


def observe_saved(observe_fn, ts, states, t_end, fill, args):
    """``observe_fn(t, y, args)`` of each saved state, in one ``lax.map`` over the saved times.

    The solve saves states and they are observed afterwards because diffrax
    places a save function twice in a solve's program (in its step loop, and
    for a span of no length), and the observables are the largest part of
    it: observed here they are compiled once (the paper's sail: the solve's
    XLA compile ~3 s shorter). ``states``: leaves (time, ...); those after
    ``t_end`` (s), never written, are ``fill`` (a finite state, e.g. the
    start) instead, so that their unspecified observables stay finite and
    carry no NaN into a derivative.
    """
    def one(point):
        t, y = point
        y = jax.tree.map(lambda a, b: jnp.where(t > t_end, b, a), y, fill)
        return observe_fn(t, y, args)

    return jax.lax.map(one, (ts, states))


def _observe_projected(t, y, system):
    """Observables of a state projected at ``t`` (dense output between projected steps drifts ~1e-8)."""
    return observe(t, project(y, system, t), system)


def integrate_system(system, y0, t0, t1, ts, *, options: SolverOptions, controls: Controls) -> Solution:
    """:func:`integrate` of one assembled :class:`~esail_jax._model.system.System` (the single-run case)."""
    jumps = jump_times(system.structure, system.params) if options.adaptive else None
    return integrate(vector_field, y0, system, t0, t1, ts, _observe_projected,
                     options=options, controls=controls, jumps=jumps,
                     switches=taut if options.count_slack else None, dtmax=step_limit(options.method, system, y0.q, t0, t1))


# --------------------------------------------------------------------------
# Runs solved piece by piece (a deployment's segments, the pieces between faults)


def integrate_piece(system, y0, t0, t1, model) -> Solution:
    """:func:`integrate_system` of one piece ``[t0, t1]`` (s) of ``model``'s run: every saved time clipped into it."""
    ts = model.ts
    return integrate_system(system, y0, t0, t1, jnp.clip(ts, t0, t1), options=model.options,
                            controls=model.controls)


def empty_saves(system, y0, model):
    """Zero observables and step counts shaped as a piece of ``model``'s run saves them (nothing is solved)."""
    probe = jax.eval_shape(lambda: integrate_piece(system, y0, 0.0, model.controls.duration, model))
    zeros = lambda tree: jax.tree.map(lambda x: jnp.zeros(x.shape, x.dtype), tree)  # noqa: E731
    return zeros(probe.observables), zeros(probe.stats)


def merge_piece(sol, t0, t1, ts, observables, stats):
    """The saves of piece ``sol`` (from ``t0`` to ``t1``, s) in place of those accumulated, its step counts added."""
    inside = (ts >= t0) & (ts <= t1)
    observables = jax.tree.map(lambda new, old: jnp.where(inside.reshape((-1,) + (1,) * (new.ndim - 1)), new, old),
                               sol.observables, observables)
    return observables, jax.tree.map(lambda a, b: a + b, stats, sol.stats)
