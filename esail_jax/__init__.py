"""esail_jax: differentiable rigid-flexible dynamics of an electric solar wind sail.

Implements the model of Du, Zhu & Li, CNSNS 95 (2021) 105663: the hub in
natural coordinates, tethers as nodal-position finite elements, solar-wind
thrust and solar gravity, integrated with diffrax in float64.
"""

from .config import Config as Config
from .config import ConfigError as ConfigError
from .config import default_config as default_config
from .config import load_config as load_config
from . import gradients as gradients
from . import plot as plot
from .results import summary as summary
from .results import write_dataset as write_dataset
from .results import load_checkpoint as load_checkpoint
from .simulate import model_from_config as model_from_config
from .simulate import resume as resume
from .simulate import simulate as simulate
from .simulate import solve as solve
from .sweep import sweep as sweep  # es.sweep is the function; the module is esail_jax.sweep in sys.modules
from .system import Params as Params
from .system import Structure as Structure
from .system import assemble as assemble
from .tune import tune as tune

__all__ = [
    "Config", "ConfigError", "default_config", "load_config", "simulate", "solve",
    "model_from_config", "summary", "write_dataset", "Params", "Structure", "assemble",
    "sweep", "tune", "plot", "gradients", "resume", "load_checkpoint",
]
