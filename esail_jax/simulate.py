"""The driver: config -> (structure, parameters) -> one jitted diffrax solve -> Dataset.

Three layers: host-side validation and conversion (:func:`model_from_config`),
one jitted solve whose continuous inputs are all traced (:func:`solve`), and
the packaging of saved observables into an ``xarray.Dataset``
(:func:`simulate`).
"""

import dataclasses
import math
import os
import signal
import time

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from . import config as config_mod
from . import initial
from .constants import AU
from .dynamics import State, project, vector_field
from .observables import observe
from .system import Params, Segment, Structure, assemble, element_length

jax.config.update("jax_enable_x64", True)

SOLVERS = {
    "tsit5": diffrax.Tsit5,
    "dopri5": diffrax.Dopri5,
    "dopri8": diffrax.Dopri8,
    "heun": diffrax.Heun,
    "bosh3": diffrax.Bosh3,
    "ralston": diffrax.Ralston,
    "midpoint": diffrax.Midpoint,
    "euler": diffrax.Euler,
}

STATUS_OK = "ok"

ADJOINTS = {
    "checkpoint": diffrax.RecursiveCheckpointAdjoint,
    "forward": diffrax.ForwardMode,
    "direct": diffrax.DirectAdjoint,
}


def projected(solver_cls):
    """``solver_cls`` whose every step ends with :func:`esail_jax.dynamics.project`.

    diffrax has no DAE solver; projecting after each step keeps the hub
    constraints at round-off (the in-field Baumgarte term only bounds drift).
    """

    def step(self, terms, t0, t1, y0, args, solver_state, made_jump):
        y1, y_error, dense_info, solver_state, result = solver_cls.step(
            self, terms, t0, t1, y0, args, solver_state, made_jump
        )
        return project(y1, args, t1), y_error, dense_info, solver_state, result

    return type(f"Projected{solver_cls.__name__}", (solver_cls,), {"step": step})


PROJECTED = {name: projected(cls) for name, cls in SOLVERS.items()}


@dataclasses.dataclass(frozen=True)
class SolverOptions:
    """Static integrator choices (hashable)."""

    method: str = "dopri8"
    adaptive: bool = True
    max_steps: int = 10_000_000
    initial_state: str = "unstretched"
    progress: bool = False
    adjoint: str = "checkpoint"  # "checkpoint" (reverse mode), "forward" (jvp/jacfwd), "direct"


class Controls(eqx.Module):
    """Traced integrator numbers: time span ``[start, duration]`` (s), first step and tolerances."""

    duration: jax.Array
    dt0: jax.Array
    rtol: jax.Array
    atol: jax.Array
    start: jax.Array = eqx.field(default=0.0, converter=lambda x: jnp.asarray(x, jnp.float64))


def model_from_config(cfg):
    """``(Structure, Params, SolverOptions, Controls, save_times)`` from a validated Config."""
    mt, at, hb = cfg.main_tether, cfg.aux_tether, cfg.hub
    env, att, ctl, sol, out = cfg.environment, cfg.attitude, cfg.control, cfg.solver, cfg.output
    structure = Structure(
        count=mt.count,
        main_elements=mt.elements,
        aux_elements=at.elements,
        aux=bool(at.enabled),
        main_lumped=mt.mass_matrix == "lumped",
        aux_lumped=at.mass_matrix == "lumped",
        smooth_tension=sol.tension_model == "smooth",
        control_mode=ctl.mode,
        smooth_saturation=ctl.saturation == "smooth",
        deployment=bool(cfg.deployment.enabled),
    )
    dep = cfg.deployment
    if structure.deployment and cfg.initial.state != "unstretched":
        raise config_mod.ConfigError(
            f"initial.state = {cfg.initial.state!r} with deployment.enabled = true: a deploying sail "
            "starts unstretched (initial.state must be 'unstretched')"
        )
    params = Params(
        hub_mass=hb.mass,
        hub_radius=hb.radius,
        hub_height=hb.height,
        spin_rate=hb.spin_rate,
        main_length=mt.length,
        main_youngs_modulus=mt.youngs_modulus,
        main_linear_density=mt.linear_density,
        main_radius=mt.radius,
        voltage=mt.voltage,
        main_damping=mt.damping,
        aux_youngs_modulus=at.youngs_modulus,
        aux_linear_density=at.linear_density,
        aux_radius=at.radius,
        aux_length=config_mod.aux_length(cfg),
        aux_damping=at.damping,
        remote_unit_mass=cfg.remote_unit.mass,
        sail_angle=math.radians(att.sail_angle_deg),
        spin_plane_offset=config_mod.spin_plane_offset(cfg),
        sun_distance=env.sun_distance_au * AU,
        solar_wind_speed=env.solar_wind_speed,
        electron_density_1au=env.electron_density_1au,
        electron_temperature_ev=env.electron_temperature_ev,
        thrust_coefficient=env.thrust_coefficient,
        gravity=float(env.gravity),
        thrust=float(env.thrust),
        temperature_scaling=float(env.temperature_scaling),
        desired_spin_rate=ctl.desired_spin_rate,
        gain_hub=ctl.gain_hub,
        gain_remote=ctl.gain_remote,
        max_torque=ctl.max_torque,
        max_force=ctl.max_force,
        control_start=ctl.start,
        control_stop=math.inf if ctl.stop is None else ctl.stop,
        deployment_initial_length=dep.initial_length,
        deployment_final_length=dep.final_length,
        deployment_speed=dep.speed,
        deployment_start=dep.start,
        constraint_stabilization=sol.constraint_stabilization,
        smooth_strain_width=sol.smooth_strain_width,
    )
    options = SolverOptions(
        method=sol.method,
        adaptive=bool(sol.adaptive),
        max_steps=int(sol.max_steps),
        initial_state=cfg.initial.state,
        progress=bool(out.progress),
    )
    controls = Controls(
        duration=jnp.asarray(out.duration, jnp.float64),
        dt0=jnp.asarray(sol.dt0, jnp.float64),
        rtol=jnp.asarray(sol.rtol, jnp.float64),
        atol=jnp.asarray(sol.atol, jnp.float64),
    )
    return structure, params, options, controls, save_times(out.duration, out.save_interval)


def save_times(duration, interval):
    """Saved times (s): ``0, interval, 2 interval, ...`` and the end of the run."""
    n = int(math.floor(duration / interval + 1e-9))
    ts = np.arange(n + 1) * interval
    if duration - ts[-1] > 1e-9 * max(duration, 1.0):
        ts = np.append(ts, duration)
    return ts


def _nonfinite(t, y, args, **kwargs):
    """Event condition: the state holds a NaN or an infinity."""
    return ~jnp.all(jnp.isfinite(y.q)) | ~jnp.all(jnp.isfinite(y.qd))


def _integrate(system, options, controls, ts, y0, t0, t1):
    """One diffrax solve of ``system`` from ``t0`` to ``t1`` saving observables at ``ts``."""
    structure, params = system.structure, system.params
    solver = PROJECTED[options.method]()
    if options.adaptive:
        jumps = jnp.stack([params.control_start, jnp.where(jnp.isfinite(params.control_stop), params.control_stop, 0.0)])
        controller = diffrax.PIDController(
            rtol=controls.rtol, atol=controls.atol, jump_ts=jumps if structure.control_mode != "none" else None
        )
    else:
        controller = diffrax.ConstantStepSize()
    progress = options.progress and not structure.deployment
    meter = diffrax.TqdmProgressMeter(refresh_steps=1000) if progress else diffrax.NoProgressMeter()
    saveat = diffrax.SaveAt(
        subs=[
            diffrax.SubSaveAt(ts=ts, fn=lambda t, y, args: observe(t, project(y, args, t), args)),
            diffrax.SubSaveAt(t1=True),
        ]
    )
    sol = diffrax.diffeqsolve(
        diffrax.ODETerm(vector_field),
        solver,
        t0=t0,
        t1=t1,
        dt0=controls.dt0,
        y0=y0,
        args=system,
        saveat=saveat,
        stepsize_controller=controller,
        max_steps=options.max_steps,
        event=diffrax.Event(_nonfinite),
        progress_meter=meter,
        adjoint=ADJOINTS[options.adjoint](),
        throw=False,
    )
    obs, final = sol.ys
    return obs, State(final.q[0], final.qd[0]), sol.ts[1][0], sol.result, sol.stats


@eqx.filter_jit
def solve(structure, params, options, controls, ts, y0=None):
    """Integrate one run; returns ``(observables dict (time, ...), final State, t_end, result, stats)``.

    ``structure`` and ``options`` are static (hashable); ``params``,
    ``controls``, ``ts`` and ``y0`` are traced, so a new value never recompiles.
    """
    if structure.deployment:
        return _solve_deploying(structure, params, options, controls, ts, y0)
    system = assemble(structure, params)
    if y0 is None:
        y0 = initial.start(system, options.initial_state)
    ts = jnp.clip(ts, controls.start, controls.duration)
    return _integrate(system, options, controls, ts, y0, controls.start, controls.duration)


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


def _insert_node(state, system, length, new_active):
    """Release the next node from the reel: split the root element where its last ``l_e`` begins.

    The node takes the position and velocity interpolated along the root
    chord, which leaves the (linear) position and velocity fields, hence the
    mass, momentum, angular momentum and kinetic energy, unchanged.
    """
    s = system.structure
    m, ne = s.count, s.main_elements
    le = element_length(s, system.params)
    old = new_active - 1
    frac = (length - old * le) / (length - (old - 1) * le)
    node = ne - new_active + 1  # 1-based free node index
    cols = 4 + ne * jnp.arange(m) + node - 1

    def place(q):
        anchor = q[:, :4] @ system.anchor_coeffs
        outer = q[:, cols + 1]
        return q.at[:, cols].set(anchor + frac * (outer - anchor))

    return State(place(state.q), place(state.qd))


def _solve_deploying(structure, params, options, controls, ts, y0):
    """:func:`solve` for a deploying sail: one solve per segment in a ``lax.scan`` (one compile)."""
    bounds, segments = deployment_segments(structure, params, controls.duration)
    first = jax.tree.map(lambda x: x[0], segments)
    system0 = assemble(structure, params, first)
    if y0 is None:
        y0 = initial.start(system0, options.initial_state)
    probe = jax.eval_shape(lambda: _integrate(system0, options, controls, ts, y0, 0.0, controls.duration))
    obs0 = jax.tree.map(lambda x: jnp.zeros(x.shape, x.dtype), probe[0])
    stats0 = jax.tree.map(lambda x: jnp.zeros(x.shape, x.dtype), probe[4])

    def segment_step(carry, k):
        state, t_now, result, obs_acc, stats = carry
        seg = jax.tree.map(lambda x: x[k], segments)
        system = assemble(structure, params, seg)
        ok = result == diffrax.RESULTS.successful
        t1 = jnp.where(ok, jnp.maximum(bounds[k + 1], t_now), t_now)
        obs, final, t_end, res, st = _integrate(system, options, controls, jnp.clip(ts, t_now, t1), state, t_now, t1)
        inside = (ts >= t_now) & (ts <= t1) & ok
        obs_acc = jax.tree.map(
            lambda new, old: jnp.where(inside.reshape((-1,) + (1,) * (new.ndim - 1)), new, old), obs, obs_acc
        )
        stats = jax.tree.map(lambda a, b: a + b, stats, st)
        nxt = jax.tree.map(lambda x: x[jnp.minimum(k + 1, bounds.shape[0] - 2)], segments)
        reached = (t_now < bounds[k + 1]) & (t_end >= bounds[k + 1])  # not a segment an earlier chunk ended
        grow = ok & reached & (k + 1 < bounds.shape[0] - 1) & (nxt.active > seg.active)
        inserted = _insert_node(final, system, deployment_length(params, t_end), nxt.active)
        final = jax.tree.map(lambda a, b: jnp.where(grow, a, b), inserted, final)
        result = diffrax.RESULTS.where(ok, res, result)
        return (final, jnp.where(ok, t_end, t_now), result, obs_acc, stats), None

    init = (y0, controls.start, diffrax.RESULTS.successful, obs0, stats0)
    (final, t_end, result, obs, stats), _ = jax.lax.scan(segment_step, init, jnp.arange(bounds.shape[0] - 1))
    return obs, final, t_end, result, stats


def _status(result, t_end, duration, obs):
    """Map a diffrax result to ``(status, message)``."""
    if result == diffrax.RESULTS.max_steps_reached:
        return "max_steps", f"the solver reached solver.max_steps before t = {duration:g} s (stopped at t = {t_end:.6g} s)"
    if result == diffrax.RESULTS.event_occurred:
        return "nonfinite", f"the state became non-finite at t = {t_end:.6g} s"
    if result != diffrax.RESULTS.successful:
        return "failed", f"the solver failed at t = {t_end:.6g} s: {diffrax.RESULTS[result]}"
    bad = [k for k, v in obs.items() if not np.all(np.isfinite(v))]
    if bad:
        return "nonfinite", f"non-finite observables: {', '.join(sorted(bad))}"
    return STATUS_OK, "the run completed"


class _Interrupt:
    """SIGINT/SIGTERM seen during a run: acted on at the next chunk boundary."""

    signal = None

    @classmethod
    def handler(cls, signum, frame):
        cls.signal = signal.Signals(signum).name


def _chunk_ends(start, duration, interval):
    """Chunk end times (s) from ``start``: every ``interval`` (None: one chunk), and ``duration``."""
    if interval is None:
        return [duration]
    n = int(math.floor((duration - start) / interval * (1 + 1e-12)))
    ends = [start + (k + 1) * interval for k in range(n)]
    if not ends or duration - ends[-1] > 1e-9 * max(duration, 1.0):
        ends.append(duration)
    return [min(e, duration) for e in ends]


def simulate(cfg=None, *, progress=None, y0=None, checkpoint=None, resume_from=None, handle_signals=False,
             stop_at=None):
    """Run one E-sail simulation and return its observables as an ``xarray.Dataset``.

    Arguments:
        cfg: a :class:`esail_jax.Config` (default: the paper's case).
        progress: show a progress bar (default: ``output.progress``).
        y0: optional initial :class:`State`.
        checkpoint: path of a checkpoint file rewritten (atomically) after every
            ``output.checkpoint_interval`` simulated seconds and on a failure or
            interruption; removed when the run completes.
        resume_from: a checkpoint Dataset (:func:`load_checkpoint`) to continue.
        handle_signals: turn SIGINT/SIGTERM into a clean stop at the next
            checkpoint (status ``interrupted``) instead of an exception.
        stop_at: stop (status ``interrupted``) at the first chunk end at or after this time (s).

    The run is integrated in chunks of ``output.checkpoint_interval`` (one
    chunk when unset), each a call of the same compiled :func:`solve`; a
    resumed run repeats exactly the chunks of an uninterrupted one, so its
    result is identical.

    Returns:
        An ``xarray.Dataset`` (see :mod:`esail_jax.results`); ``attrs["status"]``
        is ``"ok"`` or the failure (``max_steps``, ``nonfinite``, ``failed``,
        ``slack``, ``constraint``, ``interrupted``) and ``attrs["message"]``
        says what and when. A failed run keeps the saved times it reached
        (for ``slack`` and ``constraint``: up to the saved time that failed).

    Numerical-failure checks on the saved observables of each chunk: a main
    tether whose ``tension_main_max`` is 0 (all elements slack; with
    ``solver.tension_model = "smooth"``: at most the zero-strain ramp value
    ``EA w / 2``) at consecutive saved times spanning longer than
    ``solver.slack_time`` gives ``slack``; a ``constraint_residual`` above
    ``solver.constraint_tolerance`` gives ``constraint``. With
    ``solver.on_failure = "flag"`` the run goes on and each condition is
    recorded once (per tether / residual level) in ``attrs["warnings"]``
    (newline-separated text).
    """
    from .results import write_checkpoint

    cfg = config_mod.default_config() if cfg is None else cfg
    structure, params, options, controls, ts = model_from_config(cfg)
    if progress is not None:
        options = dataclasses.replace(options, progress=bool(progress))
    duration = float(controls.duration)
    pieces, t_now, stats_sum, wall0 = [], 0.0, np.zeros(3, np.int64), 0.0
    if resume_from is not None:
        t_now = float(resume_from.attrs["checkpoint_time"])
        y0 = State(jnp.asarray(resume_from["state_q"].values), jnp.asarray(resume_from["state_qd"].values))
        old = resume_from.drop_vars(["state_q", "state_qd"])
        pieces.append((old.time.values, {k: old[k].values for k in old.data_vars}))
        stats_sum += [int(resume_from.attrs[k]) for k in ("num_steps", "num_accepted_steps", "num_rejected_steps")]
        wall0 = float(resume_from.attrs.get("wall_time", 0.0))
    previous = {}
    if handle_signals:
        _Interrupt.signal = None
        for sig in (signal.SIGINT, signal.SIGTERM):
            previous[sig] = signal.signal(sig, _Interrupt.handler)
    sol_cfg = cfg.solver
    flag, tol, slack_time = sol_cfg.on_failure == "flag", sol_cfg.constraint_tolerance, sol_cfg.slack_time
    slack_level = 0.0
    if sol_cfg.tension_model == "smooth":  # the smooth ramp carries EA w / 2 at zero strain
        slack_level = 0.5 * cfg.main_tether.youngs_modulus * math.pi * cfg.main_tether.radius**2 * sol_cfg.smooth_strain_width
    slack_since = np.full(structure.count, np.nan)  # saved time each main tether went slack; nan: taut
    warnings, flagged = [], set()

    def check(times, piece, stop):
        """``(index, status, message)`` of the first failure among saved ``times``, or None; flags recorded."""
        tmax, res = piece.get("tension_main_max"), piece.get("constraint_residual")
        for j, t in enumerate(times):
            found = []
            for level, name in enumerate(("position", "velocity") if res is not None else ()):
                if res[j, level] > tol:
                    found.append(("constraint", name, f"the {name}-level constraint residual (constraint_residual) "
                                  f"= {res[j, level]:.3g} exceeds solver.constraint_tolerance = {tol:g} at t = {t:.6g} s"))
            if slack_time is not None and tmax is not None:
                slack = tmax[j] <= slack_level
                slack_since[:] = np.where(slack, np.where(np.isnan(slack_since), t, slack_since), np.nan)
                for i in np.nonzero(slack & (t - slack_since > slack_time * (1 + 1e-12)))[0]:
                    found.append(("slack", int(i), f"main tether {i} went slack (tension_main_max = {tmax[j, i]:.3g} N: "
                                  f"all its elements untensioned) at t = {slack_since[i]:.6g} s and is still slack at "
                                  f"t = {t:.6g} s, longer than solver.slack_time = {slack_time:g} s"))
            for kind, what, msg in found:
                if stop:
                    return j, kind, msg
                if (kind, what) not in flagged:
                    flagged.add((kind, what))
                    warnings.append(f"{kind}: {msg}")
        return None

    def with_warnings(ds):
        if warnings:
            ds.attrs["warnings"] = "\n".join(warnings)
            if ds.attrs["status"] == STATUS_OK:
                ds.attrs["message"] += f" with {len(warnings)} flagged condition(s) (attrs['warnings'])"
        return ds

    if resume_from is not None:  # rebuild the slack clocks (and flags) from the part already run
        check(pieces[0][0], pieces[0][1], stop=False)
    start = time.perf_counter()
    status, message = STATUS_OK, "the run completed"
    ts_dev = jnp.asarray(ts)
    try:
        for t1 in _chunk_ends(t_now, duration, cfg.output.checkpoint_interval):
            chunk = eqx.tree_at(lambda c: (c.start, c.duration), controls,
                                (jnp.asarray(t_now, jnp.float64), jnp.asarray(t1, jnp.float64)))
            obs, final, t_end, result, stats = solve(structure, params, options, chunk, ts_dev, y0)
            obs = jax.tree.map(np.asarray, obs)
            stats_sum += [int(stats[k]) for k in ("num_steps", "num_accepted_steps", "num_rejected_steps")]
            t_end = float(t_end)
            lo = ts > t_now * (1 + 1e-12) + 1e-12 if pieces else ts >= t_now - 1e-12
            keep = lo & (ts <= t_end * (1 + 1e-12) + 1e-12)
            piece = {k: v[keep] for k, v in obs.items()}
            status, message = _status(result, t_end, duration, piece)
            finite = np.ones(int(keep.sum()), bool)
            for v in piece.values():
                finite &= np.all(np.isfinite(v.reshape(v.shape[0], -1)), axis=1)
            cut = int(np.argmin(finite)) if not finite.all() else int(keep.sum())
            times = ts[keep][:cut]
            piece = {k: v[:cut] for k, v in piece.items()}
            hit = check(times, piece, stop=not flag)
            if hit is not None:  # a slack tether or a constraint residual: keep up to the failing save
                j, status, message = hit
                times, piece = times[: j + 1], {k: v[: j + 1] for k, v in piece.items()}
                t_end = float(times[-1])
            pieces.append((times, piece))
            y0, t_now = final, t_end
            if status == STATUS_OK and (_Interrupt.signal or (stop_at is not None and t_now >= stop_at - 1e-9)):
                if t_now < duration * (1 - 1e-12):
                    why = f"interrupted by {_Interrupt.signal}" if _Interrupt.signal else "stopped as asked"
                    status, message = "interrupted", f"{why} at t = {t_now:.6g} s"
            done = status != STATUS_OK or t_now >= duration * (1 - 1e-12)
            resumable = status in (STATUS_OK, "interrupted", "max_steps")
            if checkpoint is not None and resumable and (status != STATUS_OK or not done):
                ds = with_warnings(_assemble_dataset(pieces, structure, cfg, status, message, t_now, stats_sum,
                                                     wall0 + time.perf_counter() - start))
                write_checkpoint(ds, y0, t_now, checkpoint)
            if status != STATUS_OK:
                break
    finally:
        for sig, old_handler in previous.items():
            signal.signal(sig, old_handler)
    if checkpoint is not None and status == STATUS_OK and os.path.exists(checkpoint):
        os.remove(checkpoint)
    return with_warnings(_assemble_dataset(pieces, structure, cfg, status, message, t_now, stats_sum,
                                           wall0 + time.perf_counter() - start))


def _assemble_dataset(pieces, structure, cfg, status, message, t_end, stats, wall):
    from .results import to_dataset

    times = np.concatenate([p[0] for p in pieces])
    obs = {k: np.concatenate([p[1][k] for p in pieces]) for k in pieces[-1][1]}
    info = {
        "status": status,
        "message": message,
        "t_end": t_end,
        "num_steps": int(stats[0]),
        "num_accepted_steps": int(stats[1]),
        "num_rejected_steps": int(stats[2]),
        "wall_time": wall,
    }
    return to_dataset(times, obs, structure, cfg, info)


def resume(path, *, progress=None, checkpoint=None, handle_signals=False):
    """Continue the run saved in checkpoint ``path``; returns the whole run's Dataset."""
    from .results import load_checkpoint

    ckpt = load_checkpoint(path)
    cfg = config_mod.load_config_text(ckpt.attrs["config"])
    return simulate(cfg, progress=progress, resume_from=ckpt, checkpoint=checkpoint, handle_signals=handle_signals)


def final_state(cfg):
    """Run ``cfg`` and also return its final :class:`State` (for resuming or chaining runs)."""
    structure, params, options, controls, ts = model_from_config(cfg)
    _, final, _, _, _ = solve(structure, params, options, controls, jnp.asarray(ts))
    return final
