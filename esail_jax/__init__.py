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

``es.simulate``, ``es.sweep`` and ``es.tune`` are the modules of the same
name, callable as their main function (``es.sweep(...)`` is
``esail_jax.sweep.sweep(...)``), so ``import esail_jax.sweep`` gives the
module and nothing shadows it. Everything but the config is imported on
first use, so ``esail check`` and ``esail --help`` never import JAX.
Float64 is switched on in one place, :mod:`esail_jax.precision`, when the
numerical core is first imported.
"""

import importlib

from .config import Config as Config
from .config import ConfigError as ConfigError
from .config import default_config as default_config
from .config import load_config as load_config

_LAZY = {
    # callable modules
    "simulate": ("simulate", None),
    "sweep": ("sweep", None),
    "tune": ("tune", None),
    "gradients": ("gradients", None),
    "plot": ("plot", None),
    # single runs and their parts
    "resume": ("simulate", "resume"),
    "solve": ("simulate", "solve"),
    "model_from_config": ("model", "model_from_config"),
    "Model": ("model", "Model"),
    "Solution": ("integrate", "Solution"),
    "SolverOptions": ("integrate", "SolverOptions"),
    "Controls": ("integrate", "Controls"),
    "State": ("dynamics", "State"),
    "Params": ("system", "Params"),
    "Structure": ("system", "Structure"),
    "assemble": ("system", "assemble"),
    # gradients
    "observables_fn": ("gradients", "observables_fn"),
    "sensitivity": ("gradients", "sensitivity"),
    # results
    "summary": ("results", "summary"),
    "write_dataset": ("results", "write_dataset"),
    "load_checkpoint": ("results", "load_checkpoint"),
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
