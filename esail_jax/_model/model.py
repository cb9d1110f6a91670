"""From a validated config to the model a solve integrates.

:func:`model_from_config` splits a :class:`~esail_jax.config.Config` into
what is static (the :class:`~esail_jax._model.system.Structure` and the
:class:`~esail_jax._solvers.integrate.SolverOptions`: one compile each) and what is
traced (the :class:`~esail_jax._model.system.Params`, the integrator
:class:`~esail_jax._solvers.integrate.Controls` and the saved times). The Params come
from the config's parameter table (``config.param_values``: the keys'
declared Params fields and the derived fields of ``config.Derivation``),
so the mapping is written once.
"""

from __future__ import annotations

import equinox as eqx
import jax

from .. import config as config_mod
from . import solar_wind
from .._solvers.integrate import Controls, SolverOptions, save_times
from .system import Params, Structure


class Model(eqx.Module):
    """One run's model: static structure and options, traced parameters, controls and saved times (s)."""

    structure: Structure = eqx.field(static=True)
    options: SolverOptions = eqx.field(static=True)
    params: Params
    controls: Controls
    ts: jax.Array


def structure_from_config(cfg, voltage_law=None) -> Structure:
    """The static :class:`Structure` of a config (its structural keys).

    ``voltage_law``: a callable of :mod:`esail_jax._model.voltage`'s signature, in place
    of ``voltage_control.mode``.
    """
    mt, at = cfg.main_tether, cfg.aux_tether
    return Structure(
        count=mt.count,
        main_elements=mt.elements,
        aux_elements=at.elements,
        aux=bool(at.enabled),
        main_lumped=mt.mass_matrix == "lumped",
        aux_lumped=at.mass_matrix == "lumped",
        smooth_tension=cfg.solver.tension_model == "smooth",
        control_mode=cfg.control.mode,
        smooth_saturation=cfg.control.saturation == "smooth",
        deployment=bool(cfg.deployment.enabled),
        nutation_damping=bool(cfg.control.nutation_damping),
        wind_model=cfg.environment.wind_model,
        voltage_law=cfg.voltage_control.mode if voltage_law is None else voltage_law,
        faults=tuple(f.kind for f in cfg.fault),
        save_shape=bool(cfg.output.save_shape),
    )


def model_from_config(cfg, voltage_law=None) -> Model:
    """The :class:`Model` of a validated Config (reads a wind series file; ConfigError if it is bad)."""
    structure = structure_from_config(cfg, voltage_law)
    sol, out = cfg.solver, cfg.output
    choice = config_mod.solver_choice(cfg)
    options = SolverOptions(
        method=choice.method,
        adaptive=bool(sol.adaptive),
        max_steps=int(sol.max_steps),
        initial_state=cfg.initial.state,
    )
    controls = Controls(duration=out.duration, dt0=sol.dt0, rtol=choice.rtol, atol=choice.atol)
    return Model(
        structure=structure,
        options=options,
        params=Params(**config_mod.param_values(cfg), **solar_wind.table(cfg)),
        controls=controls,
        ts=save_times(out.duration, out.save_interval),
    )
