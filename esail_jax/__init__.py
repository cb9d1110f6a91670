"""esail_jax: differentiable rigid-flexible dynamics of an electric solar wind sail.

Implements the model of Du, Zhu & Li, CNSNS 95 (2021) 105663: the hub in
natural coordinates, tethers as nodal-position finite elements, solar-wind
thrust and solar gravity, integrated with diffrax in float64.

The public API (docs/interface.md)::

    import esail_jax as es
    cfg = es.default_config().replace(**{"output.duration": 600.0})
    ds = es.simulate(cfg)                          # one run -> xarray.Dataset
    sw = es.sweep(cfg, {"hub.spin_rate": [0.004, 0.005]})   # a batched sweep
    f = es.observables_fn(cfg, wrt=["control.gain_hub"])    # pure, differentiable
    tuned = es.tune(cfg, ["control.gain_hub"])     # optax on f

The names below are the public face; the implementation lives in private
packages (``_model``, ``_solvers``, ``_drivers``, ``_io``, ``_runtime``,
docs/architecture.md). Only the config is imported eagerly; everything else
on first use, so ``esail check`` and ``esail --help`` never import JAX.
Float64 is switched on in one place, ``_runtime/precision.py``, when the
numerical core is first imported.
"""

import importlib

from .config import Config as Config
from .config import ConfigError as ConfigError
from .config import default_config as default_config
from .config import load_config as load_config

# public name -> (private module, attribute; None: the module itself)
_LAZY = {
    # runs
    "simulate": ("_drivers.simulate", "simulate"),
    "resume": ("_drivers.simulate", "resume"),
    "solve": ("_drivers.simulate", "solve"),
    "start": ("_drivers.simulate", "start"),
    "model_from_config": ("_model.model", "model_from_config"),
    "Model": ("_model.model", "Model"),
    "Solution": ("_solvers.integrate", "Solution"),
    "SolverOptions": ("_solvers.integrate", "SolverOptions"),
    "Controls": ("_solvers.integrate", "Controls"),
    "State": ("_model.dynamics", "State"),
    "Params": ("_model.system", "Params"),
    "Structure": ("_model.system", "Structure"),
    "assemble": ("_model.system", "assemble"),
    "VoltageInputs": ("_model.voltage", "VoltageInputs"),
    # sweeps
    "sweep": ("_drivers.sweep.driver", "sweep"),
    "plan_sweep": ("_drivers.sweep.plan", "plan_sweep"),
    "use_cpu_cores": ("_drivers.sweep.devices", "use_cpu_cores"),
    # gradients and tuning
    "observables_fn": ("_drivers.gradients", "observables_fn"),
    "ObservablesFn": ("_drivers.gradients", "ObservablesFn"),
    "sensitivity": ("_drivers.gradients", "sensitivity"),
    "Sensitivity": ("_drivers.gradients", "Sensitivity"),
    "SlackCrossingWarning": ("_drivers.gradients", "SlackCrossingWarning"),
    "tune": ("_drivers.tune", "tune"),
    "TuneResult": ("_drivers.tune", "TuneResult"),
    "OBJECTIVES": ("_drivers.tune", "OBJECTIVES"),
    "read_history": ("_drivers.tune", "read_history"),
    # linear modes and stability
    "modes": ("_drivers.modes", "modes"),
    "campbell": ("_drivers.modes", "campbell"),
    "floquet": ("_drivers.modes", "floquet"),
    "stability_map": ("_drivers.modes", "stability_map"),
    "mode_sensitivity": ("_drivers.modes", "mode_sensitivity"),
    "excited_state": ("_drivers.modes", "excited_state"),
    "ModesWarning": ("_drivers.modes", "ModesWarning"),
    # results and plots
    "summary": ("_io.results", "summary"),
    "write_dataset": ("_io.results", "write_dataset"),
    "load_checkpoint": ("_io.results", "load_checkpoint"),
    "plot": ("_io.plot", None),
    # runtime
    "cache_directory": ("_runtime.compilation", "cache_directory"),
}

__all__ = ["Config", "ConfigError", "default_config", "load_config", *_LAZY]


def __getattr__(name):
    """Import the public names on first use (PEP 562)."""
    try:
        module, attr = _LAZY[name]
    except KeyError:
        raise AttributeError(f"module 'esail_jax' has no attribute '{name}'") from None
    value = importlib.import_module(f".{module}", __name__)
    if attr is not None:
        value = getattr(value, attr)
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(_LAZY))
