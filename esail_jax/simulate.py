"""One run: config -> model -> one jitted solve per chunk -> Dataset.

Three layers: host-side validation and conversion
(:func:`esail_jax.model.model_from_config`), one jitted solve whose
continuous inputs are all traced (:func:`solve`, through the integration
core :mod:`esail_jax.integrate`), and the host driver :func:`simulate`,
which integrates in chunks, checks for numerical failures
(:mod:`esail_jax.failures`), writes checkpoints, acts on signals and
packages the saved observables into an ``xarray.Dataset``.
"""

import dataclasses
import logging
import os
import time

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from . import config as config_mod
from . import initial, precision
from .deployment import solve_deploying
from .dynamics import State
from .failures import FailureMonitor, settle
from .integrate import STATUS, Solution, chunk_ends, integrate_system, outcome
from .model import Model, model_from_config
from .progress import StepBar
from .system import assemble
from .watch import Watch, signals_caught
from ._callable import make_callable

__all__ = ["resume", "simulate", "solve"]

log = logging.getLogger(__name__)


@eqx.filter_jit
def solve(model: Model, y0=None) -> Solution:
    """Integrate one run from ``model.controls.start`` to ``model.controls.duration`` (s).

    ``model.structure`` and ``model.options`` are static; the parameters,
    controls, saved times and ``y0`` (default: the start the options name)
    are traced, so a new value never recompiles.
    """
    precision.require()
    if model.structure.deployment:
        return solve_deploying(model, y0)
    system = assemble(model.structure, model.params)
    if y0 is None:
        y0 = initial.start(system, model.options.initial_state)
    c = model.controls
    ts = jnp.clip(model.ts, c.start, c.duration)
    return integrate_system(system, y0, c.start, c.duration, ts, options=model.options, controls=c)


_STEP_COUNTS = ("num_steps", "num_accepted_steps", "num_rejected_steps")


class _Run:
    """What a run has computed so far, on the host: saved pieces, state, time, step counts, failures."""

    def __init__(self, cfg, model, y0, resume_from):
        self.cfg, self.model, self.y0 = cfg, model, y0
        self.ts = np.asarray(model.ts)
        self.duration = float(model.controls.duration)
        self.pieces, self.t_now, self.stats, self.wall0 = [], 0.0, np.zeros(3, np.int64), 0.0
        self.status, self.message = "ok", "the run completed"
        self.monitor = FailureMonitor(cfg)
        self.first_chunk, self.compile_time = True, None  # measured by watched runs
        if resume_from is not None:
            self.t_now = float(resume_from.attrs["checkpoint_time"])
            self.y0 = State(jnp.asarray(resume_from["state_q"].values), jnp.asarray(resume_from["state_qd"].values))
            old = resume_from.drop_vars(["state_q", "state_qd"])
            self.pieces.append((old.time.values, {k: old[k].values for k in old.data_vars}))
            self.stats += [int(resume_from.attrs[k]) for k in _STEP_COUNTS]
            self.wall0 = float(resume_from.attrs.get("wall_time", 0.0))
            self.compile_time = resume_from.attrs.get("compile_time")
            self.monitor.check(*self.pieces[0], stop=False)  # rebuild the slack clocks (and flags)
        self.started = time.perf_counter()

    def started_integrating(self, t0, t1):
        """The first report of the first chunk: record the compile time and say so (from the solve's callback)."""
        self.compile_time = (self.compile_time or 0.0) + time.perf_counter() - t0
        hint = " (Ctrl-C stops and keeps the result)" if self.model.options.interruptible else ""
        log.info("esail: compiled in %.1f s; integrating t = %g .. %g s%s", self.compile_time, self.t_now, t1, hint)

    @property
    def done(self):
        return self.status != "ok" or self.t_now >= self.duration * (1 - 1e-12)

    def advance(self, t1):
        """Integrate the chunk ``[t_now, t1]`` (one call of the compiled :func:`solve`) and check it."""
        chunk = eqx.tree_at(lambda m: (m.controls.start, m.controls.duration), self.model,
                            (jnp.asarray(self.t_now, jnp.float64), jnp.asarray(t1, jnp.float64)))
        t0 = time.perf_counter()
        if self.first_chunk and self.model.options.watched:
            Watch.on_start = lambda: self.started_integrating(t0, t1)
        sol = solve(chunk, self.y0)  # compiles on first use
        Watch.on_start = None
        self.first_chunk = False
        obs = jax.tree.map(np.asarray, sol.observables)
        self.stats += [int(sol.stats[k]) for k in _STEP_COUNTS]
        t_end, ts = float(sol.t_end), self.ts
        lo = ts > self.t_now * (1 + 1e-12) + 1e-12 if self.pieces else ts >= self.t_now - 1e-12
        keep = lo & (ts <= t_end * (1 + 1e-12) + 1e-12)
        times, piece = ts[keep], {k: v[keep] for k, v in obs.items()}
        status = STATUS[int(outcome(sol.result))]
        if status == "interrupted":
            status = "ok"  # interrupt_if_asked names the signal
        kept, self.status, self.message = settle(times, piece, status, t_end, self.duration, self.monitor)
        times, piece = times[:kept], {k: v[:kept] for k, v in piece.items()}
        if self.status in ("slack", "constraint"):  # the run ends at the save that failed
            t_end = float(times[-1])
        self.pieces.append((times, piece))
        self.y0, self.t_now = sol.final, t_end

    def interrupt_if_asked(self, stop_at):
        """Stop (status ``interrupted``) on a caught signal or at ``stop_at`` (s), unless already done."""
        asked = Watch.signal or (stop_at is not None and self.t_now >= stop_at - 1e-9)
        if self.status == "ok" and asked and self.t_now < self.duration * (1 - 1e-12):
            why = f"interrupted by {Watch.signal}" if Watch.signal else "stopped as asked"
            self.status, self.message = "interrupted", f"{why} at t = {self.t_now:.6g} s"

    def dataset(self):
        """The run so far as an ``xarray.Dataset`` (see :mod:`esail_jax.results`)."""
        from .results import to_dataset

        times = np.concatenate([p[0] for p in self.pieces])
        obs = {k: np.concatenate([p[1][k] for p in self.pieces]) for k in self.pieces[-1][1]}
        info = {"status": self.status, "message": self.message, "t_end": self.t_now,
                **{k: int(v) for k, v in zip(_STEP_COUNTS, self.stats)},
                "wall_time": self.wall0 + time.perf_counter() - self.started}
        if self.compile_time is not None:
            info["compile_time"] = float(self.compile_time)
        return self.monitor.annotate(to_dataset(times, obs, self.model.structure, self.cfg, info))


def simulate(cfg=None, *, progress=None, y0=None, checkpoint=None, resume_from=None, handle_signals=False,
             stop_at=None, voltage_law=None):
    """Run one E-sail simulation and return its observables as an ``xarray.Dataset``.

    Arguments:
        cfg: a :class:`esail_jax.Config` (default: the paper's case).
        progress: show a progress bar in simulated time with the step size,
            the share of rejected steps and the time left (default: ``output.progress``).
        y0: optional initial :class:`~esail_jax.dynamics.State`.
        checkpoint: path of a checkpoint file rewritten (atomically) after every
            ``output.checkpoint_interval`` simulated seconds and on a failure or
            interruption; removed when the run completes.
        resume_from: a checkpoint Dataset (:func:`esail_jax.load_checkpoint`) to continue.
        handle_signals: turn SIGINT/SIGTERM into a clean stop (status
            ``interrupted``) instead of an exception: the running solve ends
            within :data:`~esail_jax.integrate.WATCH_EVERY` steps (a host callback reads the stop flag,
            :mod:`esail_jax.watch`), whatever ``output.checkpoint_interval``;
            the compile time is then measured (``attrs["compile_time"]``).
        stop_at: stop (status ``interrupted``) at the first chunk end at or after this time (s).
        voltage_law: a callable ``law(inputs) -> (m,) V`` of :mod:`esail_jax.voltage`
            in place of ``voltage_control.mode`` (not saved in the result's config).

    The run is integrated in chunks of ``output.checkpoint_interval`` (one
    chunk when unset), each a call of the same compiled :func:`solve`; a
    run stopped at a chunk end and resumed repeats exactly the chunks of an
    uninterrupted one, so its result is identical. A run stopped inside a
    chunk (a signal) keeps every save up to the step it stopped at and
    checkpoints the state there; resumed, it restarts the step-size
    controller at that time, so it agrees with an uninterrupted run to the
    solver tolerance rather than bitwise. The saved observables of each chunk go through the
    failure checks of :mod:`esail_jax.failures` (``solver.slack_time``,
    ``solver.constraint_tolerance``, ``solver.on_failure``).

    Returns:
        An ``xarray.Dataset``; ``attrs["status"]`` is one of
        :data:`esail_jax.integrate.STATUS` and ``attrs["message"]`` says what
        and when. A failed run keeps the saved times it reached (for
        ``slack`` and ``constraint``: up to the saved time that failed);
        flagged conditions are in ``attrs["warnings"]``.
    """
    from .results import write_checkpoint

    precision.require()
    cfg = config_mod.default_config() if cfg is None else cfg
    model = model_from_config(cfg, voltage_law)
    options = dataclasses.replace(model.options, interruptible=bool(handle_signals))
    if progress is not None:
        options = dataclasses.replace(options, progress=bool(progress))
    model = dataclasses.replace(model, options=options)
    run = _Run(cfg, model, y0, resume_from)
    bar = StepBar(run.t_now, run.duration) if options.progress else None
    Watch.on_step = None if bar is None else bar.step
    try:
        with signals_caught(handle_signals):
            for t1 in chunk_ends(run.t_now, run.duration, cfg.output.checkpoint_interval):
                run.advance(t1)
                run.interrupt_if_asked(stop_at)
                resumable = run.status in ("ok", "interrupted", "max_steps")
                if checkpoint is not None and resumable and not (run.done and run.status == "ok"):
                    write_checkpoint(run.dataset(), run.y0, run.t_now, checkpoint)
                if run.status != "ok":
                    break
    finally:
        Watch.on_step = None
        if bar is not None:
            bar.close(run.t_now, int(run.stats[1]))
    if checkpoint is not None and run.status == "ok" and os.path.exists(checkpoint):
        os.remove(checkpoint)
    return run.dataset()


def resume(path, *, progress=None, checkpoint=None, handle_signals=False):
    """Continue the run saved in checkpoint ``path``; returns the whole run's Dataset."""
    from .results import load_checkpoint

    ckpt = load_checkpoint(path)
    cfg = config_mod.load_config_text(ckpt.attrs["config"])
    return simulate(cfg, progress=progress, resume_from=ckpt, checkpoint=checkpoint, handle_signals=handle_signals)


make_callable(__name__)  # es.simulate(...) calls simulate() above
