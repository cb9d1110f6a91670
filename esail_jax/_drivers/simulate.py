"""One run: config -> model -> one jitted solve per segment -> Dataset.

Three layers: host-side validation and conversion
(:func:`esail_jax._model.model.model_from_config`), one jitted solve whose
continuous inputs are all traced (:func:`solve`, through the integration
core :mod:`esail_jax._solvers.integrate`), and the host driver :func:`simulate`,
which integrates in segments of at most
:data:`~esail_jax._solvers.integrate.SEGMENT_STEPS` steps, and between them draws
the progress bar, acts on signals, checks for
numerical failures (:mod:`esail_jax._drivers.failures`) and writes checkpoints, then
packages the saved observables into an ``xarray.Dataset``. The solve never
calls the host, so JAX's persistent compilation cache keeps it for the next
process, and the start and the segments go through the program store
(:func:`esail_jax._runtime.compilation.stored`), so that process does not
trace them again.
"""

import dataclasses
import logging
import os
import time

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .. import config as config_mod
from .._model import initial
from .._runtime import precision
from .._runtime.compilation import CompileClock, stored
from .._model.deployment import deployment_segments, first_system, solve_deploying
from .._model.fault_run import solve_faulted
from .._model.dynamics import State
from .failures import FailureMonitor, settle
from .._solvers.integrate import (SAVE_WINDOW, SEGMENT_STEPS, STATUS, Solution, chunk_ends, integrate_system, save_window,
                        status_code)
from .._model.model import Model, model_from_config
from .._runtime.progress import StepBar
from .._model.system import assemble
from .._runtime.signals import Watch, signals_caught

__all__ = ["resume", "simulate", "solve", "start"]

log = logging.getLogger(__name__)


@eqx.filter_jit
def start(model: Model) -> State:
    """The state a run of ``model`` starts from at t = 0 (``model.options.initial_state``).

    A deploying sail starts on its first phase's System. :func:`simulate`
    computes it once and hands it to every segment's :func:`solve`, so the
    segments share one compiled solve.
    """
    s = model.structure
    if s.deployment:
        system = first_system(s, model.params, deployment_segments(s, model.params, model.controls.duration)[1])
    else:
        system = assemble(s, model.params)
    return initial.start(system, model.options.initial_state)


@eqx.filter_jit
def solve(model: Model, y0=None) -> Solution:
    """Integrate one run from ``model.controls.start`` to ``model.controls.duration`` (s).

    ``model.structure`` and ``model.options`` are static; the parameters,
    controls, saved times and ``y0`` (default: :func:`start`) are traced, so
    a new value never recompiles.
    """
    precision.require()
    if y0 is None:
        y0 = start(model)
    if model.structure.deployment:
        return solve_deploying(model, y0)
    if model.structure.faults:
        return solve_faulted(model, y0)
    system = assemble(model.structure, model.params)
    c = model.controls
    ts = jnp.clip(model.ts, c.start, c.duration)
    return integrate_system(system, y0, c.start, c.duration, ts, options=model.options, controls=c)


@stored
def _start_arrays(model: Model):
    """:func:`start` as ``(q, qd)``, through the program store."""
    y0 = start(model)
    return y0.q, y0.qd


@stored
def _segment(model: Model, y0: State) -> dict:
    """One segment's :func:`solve` as the dict the host driver reads, through the program store:
    ``observables``, ``final`` ``(q, qd)``, ``t_end`` (s), ``status`` (an index of ``STATUS``), ``stats``."""
    sol = solve(model, y0)
    return {"observables": sol.observables, "final": (sol.final.q, sol.final.qd), "t_end": sol.t_end,
            "status": status_code(sol.result), "stats": sol.stats, "frozen": sol.frozen}


_STEP_COUNTS = ("num_steps", "num_accepted_steps", "num_rejected_steps")


class _Run:
    """What a run has computed so far, on the host: saved pieces, state, time, step counts, failures."""

    def __init__(self, cfg, model, y0, resume_from):
        self.cfg, self.y0 = cfg, y0
        self.max_steps = model.options.max_steps
        steps = min(SEGMENT_STEPS, self.max_steps)
        self.ts = np.asarray(model.ts)
        self.window = min(len(self.ts), SAVE_WINDOW)
        model = eqx.tree_at(lambda m: m.ts, model, jnp.asarray(self.ts[: self.window]))
        self.model = dataclasses.replace(model, options=dataclasses.replace(model.options, max_steps=steps))
        self.duration = float(model.controls.duration)
        self.pieces, self.t_now, self.stats, self.wall0 = [], 0.0, np.zeros(3, np.int64), 0.0
        self.status, self.message = "ok", "the run completed"
        self.monitor = FailureMonitor(cfg)
        self.clock, self.compile_before, self.segments = CompileClock(), 0.0, 0
        if resume_from is not None:
            self.t_now = float(resume_from.attrs["checkpoint_time"])
            self.y0 = State(jnp.asarray(resume_from["state_q"].values), jnp.asarray(resume_from["state_qd"].values))
            old = resume_from.drop_vars(["state_q", "state_qd"])
            self.pieces.append((old.time.values, {k: old[k].values for k in old.data_vars}))
            self.stats += [int(resume_from.attrs[k]) for k in _STEP_COUNTS]
            self.wall0 = float(resume_from.attrs.get("wall_time", 0.0))
            self.compile_before = float(resume_from.attrs.get("compile_time", 0.0))
            self.monitor.check(*self.pieces[0], stop=False)  # rebuild the slack clocks (and flags)
            if "fault_frozen" in resume_from.attrs:
                self.keep_frozen(np.atleast_1d(np.asarray(resume_from.attrs["fault_frozen"], np.float64)))
        self.started = time.perf_counter()

    @property
    def compile_time(self):
        """Seconds spent compiling (or loading compiled code) for this run, earlier parts of a resumed one included."""
        return self.compile_before + self.clock.seconds

    @property
    def done(self):
        return self.status != "ok" or self.t_now >= self.duration * (1 - 1e-12)

    def advance(self, t1):
        """Integrate from ``t_now`` towards ``t1`` (s) for at most a segment's steps (one call of the
        compiled :func:`solve`) and check what it saved."""
        window, count, t_stop = save_window(self.ts, self.t_now, t1, not self.pieces, self.window)
        chunk = eqx.tree_at(lambda m: (m.controls.start, m.controls.duration, m.ts), self.model,
                            (jnp.asarray(self.t_now, jnp.float64), jnp.asarray(t_stop, jnp.float64),
                             jnp.asarray(window)))
        with self.clock.timing():
            if self.y0 is None:
                self.y0 = State(*_start_arrays(self.model))
            sol = _segment(chunk, self.y0)  # compiles on first use (or loads it from the store and the cache)
        if not self.segments:
            hint = " (Ctrl-C stops and keeps the result)" if Watch.wakeup_fd is not None else ""
            cached = f" ({self.clock.loaded} loaded from the compilation cache)" if self.clock.loaded else ""
            log.info("esail: compiled in %.1f s%s; integrating t = %g .. %g s%s",
                     self.compile_time, cached, self.t_now, self.duration, hint)
        self.segments += 1
        obs = jax.tree.map(np.asarray, sol["observables"])
        self.stats += [int(sol["stats"][k]) for k in _STEP_COUNTS]
        t_end = float(sol["t_end"])
        keep = np.arange(self.window) < count
        keep &= window <= t_end * (1 + 1e-12) + 1e-12
        times, piece = window[keep], {k: v[keep] for k, v in obs.items()}
        status = STATUS[int(sol["status"])]
        if status == "max_steps" and self.stats[0] < self.max_steps:
            status = "ok"  # the segment's steps are done; the next call goes on from t_end
        if status == "ok" and t_end <= self.t_now < t_stop:
            status = "failed"  # a solve that ends where it began would be called again forever
        kept, self.status, self.message = settle(times, piece, status, t_end, self.duration, self.monitor)
        times, piece = times[:kept], {k: v[:kept] for k, v in piece.items()}
        if self.status in ("slack", "constraint"):  # the run ends at the save that failed
            t_end = float(times[-1])
        self.pieces.append((times, piece))
        self.y0, self.t_now = State(*sol["final"]), t_end
        self.keep_frozen(np.asarray(sol["frozen"]))

    def keep_frozen(self, frozen):
        """Hold the forces stuck thrusters were frozen at (N, (F,)) as given values for the segments after."""
        p = self.model.params
        if not frozen.size:
            return
        read = (np.asarray(p.fault_given) == 0) & (np.asarray(p.fault_time) <= self.t_now)
        read &= np.array([kind == "stuck_thruster" for kind in self.model.structure.faults])
        value = np.where(read, frozen, np.asarray(p.fault_value))
        given = np.where(read, 1.0, np.asarray(p.fault_given))
        self.model = eqx.tree_at(lambda m: (m.params.fault_value, m.params.fault_given), self.model,
                                 (jnp.asarray(value), jnp.asarray(given)))

    def interrupt_if_asked(self, stop_at):
        """Stop (status ``interrupted``) on a caught signal or at ``stop_at`` (s), unless already done."""
        asked = Watch.signal or (stop_at is not None and self.t_now >= stop_at - 1e-9)
        if self.status == "ok" and asked and self.t_now < self.duration * (1 - 1e-12):
            why = f"interrupted by {Watch.signal}" if Watch.signal else "stopped as asked"
            self.status, self.message = "interrupted", f"{why} at t = {self.t_now:.6g} s"

    def dataset(self):
        """The run so far as an ``xarray.Dataset`` (see :mod:`esail_jax._io.results`)."""
        from .._io.results import to_dataset

        times = np.concatenate([p[0] for p in self.pieces])
        obs = {k: np.concatenate([p[1][k] for p in self.pieces]) for k in self.pieces[-1][1]}
        choice = config_mod.solver_choice(self.cfg)
        info = {"status": self.status, "message": self.message, "t_end": self.t_now,
                "method": choice.method, "rtol": choice.rtol, "atol": choice.atol, "method_reason": choice.reason,
                **{k: int(v) for k, v in zip(_STEP_COUNTS, self.stats)},
                "wall_time": self.wall0 + time.perf_counter() - self.started}
        info["compile_time"] = float(self.compile_time)
        if self.cfg.fault:
            info["faults"] = "\n".join(config_mod.describe_faults(self.cfg))
        if "stuck_thruster" in self.model.structure.faults:  # what a resumed run needs
            info["fault_frozen"] = np.asarray(self.model.params.fault_value, np.float64)
        if self.cfg.warnings():
            info["config_warnings"] = "\n".join(self.cfg.warnings())
        return self.monitor.annotate(to_dataset(times, obs, self.model.structure, self.cfg, info))


def simulate(cfg=None, *, progress=None, y0=None, checkpoint=None, resume_from=None, handle_signals=False,
             stop_at=None, voltage_law=None):
    """Run one E-sail simulation and return its observables as an ``xarray.Dataset``.

    Arguments:
        cfg: a :class:`esail_jax.Config` (default: the paper's case).
        progress: show a progress bar in simulated time with the mean step,
            the share of rejected steps and the time left, redrawn after each
            segment (default: ``output.progress``).
        y0: optional initial :class:`~esail_jax._model.dynamics.State`.
        checkpoint: path of a checkpoint file rewritten (atomically) after every
            ``output.checkpoint_interval`` simulated seconds and on a failure or
            interruption; removed when the run completes.
        resume_from: a checkpoint Dataset (:func:`esail_jax.load_checkpoint`) to continue.
        handle_signals: turn SIGINT/SIGTERM into a clean stop (status
            ``interrupted``) instead of an exception: the run ends at the end of
            the running segment, whatever ``output.checkpoint_interval``.
        stop_at: stop (status ``interrupted``) at the first segment end at or after this time (s).
        voltage_law: a callable ``law(inputs) -> (m,) V`` of :mod:`esail_jax._model.voltage`
            in place of ``voltage_control.mode`` (not saved in the result's config).

    The run is integrated in chunks of ``output.checkpoint_interval`` (one
    chunk when unset), and each chunk in segments: calls of the same
    compiled :func:`solve` of at most
    :data:`~esail_jax._solvers.integrate.SEGMENT_STEPS` steps, each going on from
    where the last stopped with the step-size controller restarted at
    ``solver.dt0``. Between two segments the progress bar is drawn and a
    stop request acted on; ``solver.max_steps`` is checked there too (so a
    run may overshoot it by less than a segment). The segments follow from
    the configuration alone, so a run stopped at any segment end (a signal,
    ``stop_at``, a checkpoint) and resumed repeats exactly the segments of an
    uninterrupted one, and its result is identical. The saved observables
    of each segment go through the failure checks of
    :mod:`esail_jax._drivers.failures` (``solver.slack_time``,
    ``solver.constraint_tolerance``, ``solver.on_failure``).

    Returns:
        An ``xarray.Dataset``; ``attrs["status"]`` is one of
        :data:`esail_jax._solvers.integrate.STATUS` and ``attrs["message"]`` says what
        and when; ``attrs["compile_time"]`` is what compiling (or loading the
        compiled solve from the cache) cost, s. A failed run keeps the saved
        times it reached (for ``slack`` and ``constraint``: up to the saved
        time that failed); flagged conditions are in ``attrs["warnings"]``.
    """
    from .._io.results import write_checkpoint

    precision.require()
    cfg = config_mod.default_config() if cfg is None else cfg
    model = model_from_config(cfg, voltage_law)
    run = _Run(cfg, model, y0, resume_from)
    show = cfg.output.progress if progress is None else progress
    bar = StepBar(run.t_now, run.duration, steps=int(run.stats[1]), rejected=int(run.stats[2])) if show else None
    try:
        with signals_caught(handle_signals):
            for t1 in chunk_ends(run.t_now, run.duration, cfg.output.checkpoint_interval):
                while run.status == "ok" and run.t_now < t1 * (1 - 1e-12):
                    run.advance(t1)
                    if bar is not None:
                        bar.update(run.t_now, int(run.stats[1]), int(run.stats[2]))
                    run.interrupt_if_asked(stop_at)
                resumable = run.status in ("ok", "interrupted", "max_steps")
                if checkpoint is not None and resumable and not (run.done and run.status == "ok"):
                    write_checkpoint(run.dataset(), run.y0, run.t_now, checkpoint)
                if run.status != "ok":
                    break
    finally:
        if bar is not None:
            bar.close()
    if checkpoint is not None and run.status == "ok" and os.path.exists(checkpoint):
        os.remove(checkpoint)
    return run.dataset()


def resume(path, *, progress=None, checkpoint=None, handle_signals=False):
    """Continue the run saved in checkpoint ``path``; returns the whole run's Dataset."""
    from .._io.results import load_checkpoint

    ckpt = load_checkpoint(path)
    cfg = config_mod.load_config_text(ckpt.attrs["config"])
    return simulate(cfg, progress=progress, resume_from=ckpt, checkpoint=checkpoint, handle_signals=handle_signals)


