"""The configuration of an E-sail run: the schema, its rules, the :class:`Config`, and what a config means.

Every key of every section is declared once in :data:`SCHEMA` with its
default (the paper's Table 1), kind, units, one-line doc and allowed range;
combinations refused together are the :data:`RULES`, valid but implausible
ones the :data:`WARNINGS`. :class:`Config` validates a nested set of values
against both on construction, so a bad configuration is refused on the host
before anything is compiled. No JAX is imported here.

The implementation is the private package ``esail_jax._config``:
``schema`` (the keys), ``values`` (names, suggestions, one value's check,
override text), ``rules`` (refusals and warnings), ``container``
(:class:`Config`, loading) and ``params`` (the parameter table, derived
fields, the integration method, the keys a gradient or sweep may name).
"""

from ._config.container import Config, Section, default_config, load_config, load_config_text
from ._config.params import (
    CONFIGURATION_OFFSET,
    DIFFERENTIABLE_KEYS,
    FAULT_FIELDS,
    HUB_CONTROL_TOLERANCE,
    PARAM_KEYS,
    RINGING_TOLERANCE,
    SHARED_STEP_KEYS,
    STRUCTURAL_KEYS,
    TOLERANCE,
    Derivation,
    SolverChoice,
    aux_chord,
    aux_length,
    describe_faults,
    differentiable_keys,
    param_values,
    solver_choice,
    spin_plane_offset,
    varied_key,
)
from ._config.rules import FIXED_STEP_ONLY, RULES, WARNINGS, Rule, cut_place, ringing
from ._config.schema import (FAULT_KEYS, FAULT_KINDS, METHODS, SCHEMA, SECTION_DOCS, SOLVER_CLASSES, ConfigError, Key,
                             iter_keys)
from ._config.values import key_of, parse_override, parse_vary, split_dotted, suggest

__all__ = [
    "CONFIGURATION_OFFSET", "DIFFERENTIABLE_KEYS", "FAULT_FIELDS", "FAULT_KEYS", "FAULT_KINDS", "FIXED_STEP_ONLY", "METHODS", "PARAM_KEYS",
    "HUB_CONTROL_TOLERANCE", "RINGING_TOLERANCE", "RULES", "SCHEMA", "SECTION_DOCS", "SHARED_STEP_KEYS", "SOLVER_CLASSES",
    "STRUCTURAL_KEYS", "TOLERANCE", "WARNINGS", "Config", "ConfigError", "Derivation", "Key", "Rule",
    "Section", "SolverChoice", "aux_chord", "aux_length", "cut_place", "default_config", "describe_faults", "differentiable_keys",
    "iter_keys", "key_of", "load_config", "load_config_text", "param_values", "parse_override", "parse_vary", "ringing",
    "solver_choice", "spin_plane_offset", "split_dotted", "suggest", "varied_key",
]
