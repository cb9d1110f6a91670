"""The driver: config -> (structure, parameters) -> one jitted diffrax solve -> Dataset.

Three layers: host-side validation and conversion (:func:`model_from_config`),
one jitted solve whose continuous inputs are all traced (:func:`solve`), and
the packaging of saved observables into an ``xarray.Dataset``
(:func:`simulate`).
"""

import dataclasses
import math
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
from .system import Params, Structure, assemble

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
        return project(y1, args), y_error, dense_info, solver_state, result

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
    """Traced integrator numbers: time span, first step and tolerances."""

    duration: jax.Array
    dt0: jax.Array
    rtol: jax.Array
    atol: jax.Array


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


@eqx.filter_jit
def solve(structure, params, options, controls, ts, y0=None):
    """Integrate one run; returns ``(observables dict (time, ...), final State, t_end, result, stats)``.

    ``structure`` and ``options`` are static (hashable); ``params``,
    ``controls``, ``ts`` and ``y0`` are traced, so a new value never recompiles.
    """
    system = assemble(structure, params)
    if y0 is None:
        y0 = initial.start(system, options.initial_state)
    solver = PROJECTED[options.method]()
    if options.adaptive:
        jumps = jnp.stack([params.control_start, jnp.where(jnp.isfinite(params.control_stop), params.control_stop, 0.0)])
        controller = diffrax.PIDController(
            rtol=controls.rtol, atol=controls.atol, jump_ts=jumps if structure.control_mode != "none" else None
        )
    else:
        controller = diffrax.ConstantStepSize()
    meter = diffrax.TqdmProgressMeter(refresh_steps=1000) if options.progress else diffrax.NoProgressMeter()
    saveat = diffrax.SaveAt(
        subs=[
            diffrax.SubSaveAt(ts=ts, fn=lambda t, y, args: observe(t, y, args)),
            diffrax.SubSaveAt(t1=True),
        ]
    )
    sol = diffrax.diffeqsolve(
        diffrax.ODETerm(vector_field),
        solver,
        t0=0.0,
        t1=controls.duration,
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


def simulate(cfg=None, *, progress=None, y0=None):
    """Run one E-sail simulation and return its observables as an ``xarray.Dataset``.

    Arguments:
        cfg: a :class:`esail_jax.Config` (default: the paper's case).
        progress: show a progress bar (default: ``output.progress``).
        y0: optional initial :class:`State` (for example a resumed run's).

    Returns:
        An ``xarray.Dataset`` (see :mod:`esail_jax.results`); ``attrs["status"]``
        is ``"ok"`` or the failure (``max_steps``, ``nonfinite``, ``failed``)
        and ``attrs["message"]`` says what and when. A failed run keeps the
        saved times it reached.
    """
    from .results import to_dataset

    cfg = config_mod.default_config() if cfg is None else cfg
    structure, params, options, controls, ts = model_from_config(cfg)
    if progress is not None:
        options = dataclasses.replace(options, progress=bool(progress))
    start = time.perf_counter()
    obs, final, t_end, result, stats = solve(structure, params, options, controls, jnp.asarray(ts), y0)
    obs = jax.tree.map(np.asarray, obs)
    wall = time.perf_counter() - start
    t_end = float(t_end)
    keep = ts <= t_end * (1 + 1e-12) + 1e-12
    obs = {k: v[keep] for k, v in obs.items()}
    status, message = _status(result, t_end, float(controls.duration), obs)
    finite = np.ones(int(keep.sum()), bool)
    for v in obs.values():
        finite &= np.all(np.isfinite(v.reshape(v.shape[0], -1)), axis=1)
    if not finite.all():
        cut = int(np.argmin(finite))
        obs = {k: v[:cut] for k, v in obs.items()}
        ts_kept = ts[keep][:cut]
    else:
        ts_kept = ts[keep]
    info = {
        "status": status,
        "message": message,
        "t_end": t_end,
        "num_steps": int(stats["num_steps"]),
        "num_accepted_steps": int(stats["num_accepted_steps"]),
        "num_rejected_steps": int(stats["num_rejected_steps"]),
        "wall_time": wall,
    }
    return to_dataset(ts_kept, obs, structure, cfg, info)


def final_state(cfg):
    """Run ``cfg`` and also return its final :class:`State` (for resuming or chaining runs)."""
    structure, params, options, controls, ts = model_from_config(cfg)
    _, final, _, _, _ = solve(structure, params, options, controls, jnp.asarray(ts))
    return final
