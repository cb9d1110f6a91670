"""The configuration schema of an E-sail run: one source of truth.

Every key of every section is declared once in :data:`SCHEMA` with its
default (the paper's Table 1), kind, units, one-line doc and allowed range;
combinations of keys that are refused together are the :data:`RULES`.
:class:`Config` validates a nested set of values against both on
construction, so a bad configuration is refused on the host before anything
is compiled. ``docs/config.md`` is generated from these tables
(``python -m esail_jax.docs``).

Type rules (documented contract):

* float keys accept ``int`` and ``float`` (converted to ``float``), never
  ``bool`` or ``str``; ``nan`` and ``inf`` are refused everywhere;
* int keys accept ``int`` and floats that are *exactly* integral (``12.0``
  becomes ``12``); ``2.5`` and ``bool`` are refused;
* bool keys accept only ``bool``; str keys accept only ``str``;
* optional keys also accept ``None`` (meaning "derived", see the key's doc).
"""

from __future__ import annotations

import difflib
import math
import numbers
import tomllib
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType
from typing import Any, NamedTuple

import tomli_w

from .constants import AU

__all__ = [
    "SCHEMA",
    "SECTION_DOCS",
    "Config",
    "ConfigError",
    "Key",
    "RULES",
    "Rule",
    "Section",
    "CONFIGURATION_OFFSET",
    "DIFFERENTIABLE_KEYS",
    "FIXED_STEP_ONLY",
    "Derivation",
    "PARAM_KEYS",
    "METHODS",
    "SOLVER_CLASSES",
    "STRUCTURAL_KEYS",
    "aux_chord",
    "aux_length",
    "default_config",
    "iter_keys",
    "load_config",
    "load_config_text",
    "param_values",
    "parse_override",
    "RINGING_TOLERANCE",
    "SolverChoice",
    "TOLERANCE",
    "solver_choice",
    "spin_plane_offset",
    "split_dotted",
    "suggest",
]


class ConfigError(ValueError):
    """A configuration refused: the message names the key, value and rule."""


@dataclass(frozen=True)
class Key:
    """One configuration key: default, kind, units, doc and allowed values."""

    default: Any
    kind: type
    units: str
    doc: str
    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    choices: tuple[str, ...] | None = None
    optional: bool = False
    hi_open: bool = False
    param: str | None = None  # the Params field it sets (SI value = factor * config value)
    factor: float = 1.0
    structural: bool = False  # changes array shapes, compiled code or the saved times
    differentiable: bool = True  # (param keys) a derivative with respect to it is meaningful

    def range_text(self) -> str:
        """The allowed range in words, e.g. ``must be > 0``; '' if unbounded."""
        lo, hi = self.lo, self.hi
        if lo is not None and hi is not None:
            left = "(" if self.lo_open else "["
            right = ")" if self.hi_open else "]"
            return f"must be in {left}{_num(lo)}, {_num(hi)}{right}"
        if lo is not None:
            return f"must be {'>' if self.lo_open else '>='} {_num(lo)}"
        if hi is not None:
            return f"must be {'<' if self.hi_open else '<='} {_num(hi)}"
        return ""

    def in_range(self, value: float) -> bool:
        """Whether a (finite, converted) number lies in the allowed range."""
        if self.lo is not None:
            if value < self.lo or (self.lo_open and value == self.lo):
                return False
        if self.hi is not None:
            if value > self.hi or (self.hi_open and value == self.hi):
                return False
        return True


def _num(x: float) -> str:
    """A number as a user reads it in a message (1e+07, 0.5, -180)."""
    return f"{x:g}"


def _f(default, units, doc, **kw) -> Key:
    return Key(default, float, units, doc, **kw)


def _i(default, units, doc, **kw) -> Key:
    return Key(default, int, units, doc, **kw)


def _b(default, doc, **kw) -> Key:
    return Key(default, bool, "-", doc, **kw)


def _s(default, doc, choices, **kw) -> Key:
    return Key(default, str, "-", doc, choices=tuple(choices), **kw)


_DEG = math.pi / 180.0
_POS = {"lo": 0.0, "lo_open": True}
_NONNEG = {"lo": 0.0}
_MASS_MATRIX = ("consistent", "lumped")
SOLVER_CLASSES: Mapping[str, str] = MappingProxyType({
    "tsit5": "Tsit5", "dopri5": "Dopri5", "dopri8": "Dopri8", "heun": "Heun",
    "bosh3": "Bosh3", "ralston": "Ralston", "midpoint": "Midpoint", "euler": "Euler", "rk4": "RK4",
    "ros34pw2": "Ros34PW2", "ros34pw3": "Ros34PW3",
})
"""``solver.method`` -> the solver class name: diffrax's explicit Runge-Kutta methods, the adaptive classical
RK4 of ``esail_jax.rk4``, and the linearly implicit Rosenbrock-W methods of ``esail_jax.rosenbrock``
(``esail_jax.integrate.SOLVERS`` holds the classes)."""

METHODS = ("auto", *SOLVER_CLASSES)
"""The choices of ``solver.method``: ``"auto"`` (:func:`solver_choice` picks one) or a solver of :data:`SOLVER_CLASSES`."""

SECTION_DOCS: Mapping[str, str] = MappingProxyType(
    {
        "hub": "The rigid central hub (a cylinder).",
        "main_tether": "The charged main tethers, radial from the hub to the remote units.",
        "aux_tether": "The uncharged auxiliary tethers joining neighbouring remote units.",
        "remote_unit": "The point-mass remote units at the main tether tips.",
        "attitude": "Initial sail angle and the position of the spin plane on the hub.",
        "environment": "The Sun's gravity and the solar wind.",
        "control": "Spin-rate control by hub torque and remote-unit thrusters, and hub nutation damping.",
        "voltage_control": "Attitude control by the main tethers' voltages, modulated with their spin phase.",
        "deployment": "Reeling the main tethers out from the hub.",
        "initial": "The initial state.",
        "solver": "Time integration and constraint handling.",
        "output": "Run length, saving and progress reporting.",
    }
)

_SCHEMA: dict[str, dict[str, Key]] = {
    "hub": {
        "mass": _f(1000.0, "kg", "Hub mass.", **_POS, param="hub_mass"),
        "radius": _f(1.0, "m", "Hub cylinder radius.", **_POS, param="hub_radius"),
        "height": _f(1.0, "m", "Hub cylinder height along the spin axis Xb.", **_POS, param="hub_height"),
        "spin_rate": _f(0.004, "rad/s", "Initial spin rate about Xb.", param="spin_rate"),
    },
    "main_tether": {
        "count": _i(12, "1", "Number of main tethers.", lo=1, hi=64, structural=True),
        "length": _f(10000.0, "m", "Unstretched length of each main tether.", **_POS, param="main_length"),
        "youngs_modulus": _f(70e9, "Pa", "Young's modulus of the main tether.", **_POS, param="main_youngs_modulus"),
        "linear_density": _f(1.155e-5, "kg/m", "Mass per unit length of the main tether.", **_POS, param="main_linear_density"),
        "radius": _f(3.69e-5, "m", "Main tether wire radius (also the thrust wire radius r_w).", **_POS, param="main_radius"),
        "elements": _i(10, "1", "Finite elements per main tether.", lo=1, hi=400, structural=True),
        "mass_matrix": _s("consistent", "Element mass matrix of the main tether.", _MASS_MATRIX, structural=True),
        "voltage": _f(20000.0, "V", "Main tether potential relative to the plasma.", **_NONNEG, param="voltage"),
        "damping": _f(0.0, "s", "Kelvin-Voigt retardation time: stress = E (eps + damping deps/dt).", **_NONNEG, param="main_damping"),
    },
    "aux_tether": {
        "enabled": _b(True, "Whether the auxiliary ring of tethers is present.", structural=True),
        "youngs_modulus": _f(2.5e9, "Pa", "Young's modulus of the auxiliary tether.", **_POS, param="aux_youngs_modulus"),
        "linear_density": _f(2.705e-4, "kg/m", "Mass per unit length of the auxiliary tether.", **_POS, param="aux_linear_density"),
        "radius": _f(2.462e-5, "m", "Auxiliary tether radius.", **_POS, param="aux_radius"),
        "length": _f(
            None, "m", "Unstretched length; unset: the remote-unit chord 2 (r + L) sin(pi/m).",
            optional=True, **_POS, param="aux_length",
        ),
        "elements": _i(4, "1", "Finite elements per auxiliary tether.", lo=1, hi=400, structural=True),
        "mass_matrix": _s("consistent", "Element mass matrix of the auxiliary tether.", _MASS_MATRIX, structural=True),
        "damping": _f(0.0, "s", "Kelvin-Voigt retardation time of the auxiliary tether.", **_NONNEG, param="aux_damping"),
    },
    "remote_unit": {
        "mass": _f(1.5, "kg", "Mass of each remote unit.", **_NONNEG, param="remote_unit_mass"),
    },
    "attitude": {
        "sail_angle_deg": _f(0.0, "deg", "Initial sail angle: spin axis turned from the sun line about Zs.", lo=-180.0, hi=180.0, param="sail_angle", factor=_DEG),
        "configuration": _s("II", "Spin plane at the hub's bottom (I), middle (II) or top (III).", ("I", "II", "III")),
        "spin_plane_offset": _f(
            None, "m", "Spin plane position along Xb from the hub centre; overrides configuration.",
            optional=True, lo=-1e3, hi=1e3, param="spin_plane_offset",
        ),
    },
    "environment": {
        "sun_distance_au": _f(1.0, "au", "Initial heliocentric distance of the centre of mass.", lo=0.0, lo_open=True, hi=100.0, param="sun_distance", factor=AU),
        "solar_wind_speed": _f(4.0e5, "m/s", "Radial solar wind speed.", **_NONNEG, param="solar_wind_speed"),
        "electron_density_1au": _f(7.3e6, "m^-3", "Solar wind electron density at 1 au (scales as r^-2).", **_POS, param="electron_density_1au"),
        "electron_temperature_ev": _f(12.0, "eV", "Solar wind electron temperature.", **_POS, param="electron_temperature_ev"),
        "thrust_coefficient": _f(11.74, "1", "Thrust law coefficient K (paper 11.74; Janhunen & Sandroos 2007 use 3.09).", **_NONNEG, param="thrust_coefficient"),
        "gravity": _b(True, "Whether solar gravity acts.", param="gravity"),
        "thrust": _b(True, "Whether the solar wind thrust acts on the main tethers.", param="thrust"),
        "temperature_scaling": _b(False, "Whether the electron temperature scales as r^(-1/3).", param="temperature_scaling"),
        "wind_model": _s("constant", "Solar wind in time: the constant keys above, a time series file (wind_file), or a seeded log-normal synthetic series whose means are the keys above.", ("constant", "series", "synthetic"), structural=True),
        "wind_file": Key(None, str, "-", "Wind time series (CSV or NetCDF) for wind_model = 'series': columns time, speed, density (at 1 au), temperature with units; path relative to the working directory.", optional=True),
        "wind_seed": _i(0, "1", "Seed of the synthetic wind series (numpy PCG64): the same seed gives the same wind.", lo=0, hi=2**63 - 1),
        "wind_speed_sigma": _f(0.2, "1", "Synthetic wind: standard deviation of ln(speed).", lo=0.0, hi=3.0, param="wind_speed_sigma"),
        "wind_density_sigma": _f(0.5, "1", "Synthetic wind: standard deviation of ln(density).", lo=0.0, hi=3.0, param="wind_density_sigma"),
        "wind_temperature_sigma": _f(0.4, "1", "Synthetic wind: standard deviation of ln(temperature).", lo=0.0, hi=3.0, param="wind_temperature_sigma"),
        "wind_correlation_time": _f(21600.0, "s", "Synthetic wind: correlation time of the Ornstein-Uhlenbeck log-fluctuations.", **_POS),
        "wind_sample_interval": _f(600.0, "s", "Synthetic wind: interval of the generated samples (interpolated between; nothing faster is represented).", **_POS, structural=True),
        "wind_angle_deg": _f(0.0, "deg", "Flow direction turned from radial about Zs, towards +Ys when positive (aberration at 1 au: about -4 deg).", lo=-90.0, hi=90.0, param="wind_angle", factor=_DEG),
    },
    "control": {
        "mode": _s("none", "Which actuators control the spin rate.", ("none", "hub", "hub+remote"), structural=True),
        "desired_spin_rate": _f(0.0045, "rad/s", "Target spin rate w_des.", param="desired_spin_rate"),
        "gain_hub": _f(0.0, "N m s", "Hub torque gain kappa_c.", **_NONNEG, param="gain_hub"),
        "gain_remote": _f(0.0, "N s", "Remote-unit force gain kappa_t.", **_NONNEG, param="gain_remote"),
        "max_torque": _f(0.01, "N m", "Saturation of the hub control torque.", **_POS, param="max_torque"),
        "max_force": _f(0.01, "N", "Saturation of each remote-unit control force.", **_POS, param="max_force"),
        "saturation": _s("clip", "Saturation law: hard clip or a smooth variant.", ("clip", "smooth"), structural=True),
        "start": _f(0.0, "s", "Time the control switches on.", **_NONNEG, param="control_start", differentiable=False),
        "stop": _f(None, "s", "Time the control switches off; unset: the end of the run.", optional=True, **_NONNEG, param="control_stop", differentiable=False),
        "nutation_damping": _b(False, "Whether the hub damps its nutation: a torque -gain_nutation x (transverse hub angular velocity), saturated at max_nutation_torque.", structural=True),
        "gain_nutation": _f(0.0, "N m s", "Nutation damping gain.", **_NONNEG, param="gain_nutation"),
        "max_nutation_torque": _f(0.01, "N m", "Saturation of the nutation damping torque (its magnitude).", **_POS, param="max_nutation_torque"),
    },
    "voltage_control": {
        "mode": _s("constant", "Each main tether at main_tether.voltage, or its thrust modulated with its spin phase to hold the commanded sail angle (Toivanen & Janhunen 2013).", ("constant", "sail_angle"), structural=True),
        "sail_angle_deg": _f(None, "deg", "Commanded sail angle (between the spin axis and the Sun line); unset: |attitude.sail_angle_deg|.", optional=True, lo=0.0, hi=180.0, param="commanded_sail_angle", factor=_DEG),
        "gain": _f(10.0, "1/rad", "Modulation per radian of sail-angle error, as a fraction of the margin (saturates at 1).", **_NONNEG, param="voltage_gain"),
        "margin": _f(0.2, "1", "Thrust margin: each tether's nominal thrust is (1 - margin) of its full-voltage thrust, modulated by +-margin.", lo=0.0, hi=0.5, param="thrust_margin"),
        "max_voltage": _f(None, "V", "Highest voltage a tether may be given; unset: main_tether.voltage.", optional=True, **_POS, param="max_voltage"),
    },
    "deployment": {
        "enabled": _b(False, "Whether the main tethers are reeled out during the run.", structural=True),
        "initial_length": _f(1000.0, "m", "Main tether length when deployment starts.", **_POS, param="deployment_initial_length", differentiable=False),
        "final_length": _f(10000.0, "m", "Main tether length when deployment ends.", **_POS, param="deployment_final_length", differentiable=False),
        "speed": _f(0.5, "m/s", "Reel-out speed.", **_NONNEG, param="deployment_speed", differentiable=False),
        "start": _f(0.0, "s", "Time the reel-out starts.", **_NONNEG, param="deployment_start", differentiable=False),
    },
    "initial": {
        "state": _s("equilibrium", "Start from the spinning static equilibrium (the default: it reproduces the paper's steady sail) or from unstretched tethers at zero tension (the paper's stated start; the undamped hub then tumbles within ~1000 s, docs/model.md section 6).", ("unstretched", "equilibrium"), structural=True),
    },
    "solver": {
        "method": _s("auto", "Time integration method: auto (the default: chosen from the case, docs/model.md section 4: rk4 from the spinning equilibrium, dopri8 where the tethers' axial waves ring or the hub torque drives them), rk4 (the classical fourth-order Runge-Kutta method, adaptive; it damps the axial waves it steps over), another explicit Runge-Kutta method of diffrax (dopri8 resolves ringing axial waves), or a linearly implicit Rosenbrock-W method (ros34pw2, ros34pw3) with the tethers' axial stiffness implicit.", METHODS, structural=True),
        "adaptive": _b(True, "Adaptive step size (PID controller) or fixed steps of dt0.", structural=True),
        "rtol": _f(None, "1", "Relative tolerance of the step-size controller; unset: 1e-8, or 1e-11 where the tethers' axial waves ring (a deployment, an unstretched start), which 1e-8 damps (docs/model.md section 4).", optional=True, lo=0.0, lo_open=True, hi=1.0, hi_open=True),
        "atol": _f(None, "1", "Absolute tolerance of the step-size controller; unset: as rtol unset.", optional=True, **_POS),
        "dt0": _f(0.01, "s", "Initial (or fixed) step size.", **_POS),
        "max_steps": _i(10_000_000, "1", "Maximum number of solver steps.", lo=1, hi=1e12, structural=True),
        "constraint_tolerance": _f(1e-10, "1", "Tolerance on the constraint residuals; a saved residual above it is a numerical failure (status 'constraint').", **_POS),
        "slack_time": _f(None, "s", "A main tether slack (all its elements untensioned) at saved times spanning longer than this is a numerical failure (status 'slack'); unset: no check.", optional=True, **_POS),
        "on_failure": _s("stop", "On a slack tether or a constraint residual above tolerance: stop the run, or flag it in attrs['warnings'] and continue.", ("stop", "flag")),
        "constraint_stabilization": _f(1.0, "1/s", "Baumgarte stabilisation rate of the constraint drift.", **_NONNEG, param="constraint_stabilization"),
        "tension_model": _s("hard", "Slack tether law: hard max(eps, 0), or the smooth ramp (eps + sqrt(eps^2 + w^2)) / 2.", ("hard", "smooth"), structural=True),
        "smooth_strain_width": _f(1e-7, "1", "Strain width w of the smooth tension ramp.", **_POS, param="smooth_strain_width"),
    },
    "output": {
        "duration": _f(54000.0, "s", "Simulated time (15 h).", **_POS, structural=True),
        "save_interval": _f(60.0, "s", "Interval between saved samples.", **_POS, structural=True),
        "progress": _b(True, "Whether to show a progress bar."),
        "checkpoint_interval": _f(None, "s", "Simulated time between checkpoints; unset: no checkpoints.", optional=True, **_POS),
    },
}

SCHEMA: Mapping[str, Mapping[str, Key]] = MappingProxyType(
    {name: MappingProxyType(keys) for name, keys in _SCHEMA.items()}
)

_DOTTED = tuple(f"{s}.{k}" for s, keys in SCHEMA.items() for k in keys)


def iter_keys() -> Iterator[tuple[str, Key]]:
    """Yield ``(dotted_key, Key)`` for every key, in schema order."""
    for section, keys in SCHEMA.items():
        for name, key in keys.items():
            yield f"{section}.{name}", key


# --------------------------------------------------------------------------
# Names and suggestions


def suggest(word: str, candidates, prefix: str = "") -> str:
    """'; did you mean 'x'?' for the nearest candidate, or ''."""
    close = difflib.get_close_matches(word, list(candidates), n=1, cutoff=0.6)
    return f"; did you mean '{prefix}{close[0]}'?" if close else ""


def _elsewhere(name: str) -> str:
    """'; did you mean 'a.name' or 'b.name'?' for sections holding key name."""
    homes = [d for d in _DOTTED if d.endswith("." + name)]
    return f"; did you mean {' or '.join(repr(h) for h in homes)}?" if homes else ""


def _unknown_section(section: str) -> ConfigError:
    hint = suggest(section, SCHEMA) or _elsewhere(section)
    if not hint:
        hint = f"; sections are {', '.join(SCHEMA)}"
    return ConfigError(f"unknown section '{section}'{hint}")


def _unknown_key(section: str, name: str) -> ConfigError:
    dotted = f"{section}.{name}"
    hint = suggest(name, SCHEMA[section], prefix=f"{section}.")
    hint = hint or _elsewhere(name) or suggest(dotted, _DOTTED)
    if not hint:
        hint = f"; keys of [{section}] are {', '.join(SCHEMA[section])}"
    return ConfigError(f"unknown key '{dotted}'{hint}")


def split_dotted(dotted: str) -> tuple[str, str]:
    """``'a.b'`` -> ``('a', 'b')``, checked against the schema."""
    section, dot, name = dotted.partition(".")
    if not dot or not name or "." in name:
        hint = _elsewhere(dotted) or suggest(dotted, _DOTTED)
        raise ConfigError(f"'{dotted}' is not a 'section.key' name{hint}")
    if section not in SCHEMA:
        hint = suggest(dotted, _DOTTED)
        if hint:
            raise ConfigError(f"unknown key '{dotted}'{hint}")
        raise _unknown_section(section)
    if name not in SCHEMA[section]:
        raise _unknown_key(section, name)
    return section, name


# --------------------------------------------------------------------------
# Value checks


def _bad(dotted: str, value: Any, rule: str) -> ConfigError:
    return ConfigError(f"{dotted} = {_short(value)!r}: {rule}")


class _Shown(str):
    """A value's text, shown without quotes in a message."""

    def __repr__(self) -> str:
        return str(self)


def _short(value: Any, limit: int = 60) -> Any:
    """The value, or its repr cut to ``limit`` characters, for a one-line message."""
    if isinstance(value, _Shown):
        return value
    try:
        text = repr(value)
    except ValueError:  # an int too long to print
        return _Shown(f"<{type(value).__name__} too large to print>")
    return value if len(text) <= limit else _Shown(text[: limit - 3] + "...")


def _coerce(dotted: str, key: Key, value: Any) -> Any:
    """Check one value against its key; return it converted to the key's kind."""
    if value is None:
        if key.optional:
            return None
        raise _bad(dotted, value, f"expected {_kind_word(key)}, got None")
    if key.kind is bool:
        if not isinstance(value, bool):
            raise _bad(dotted, value, f"expected true or false, got {type(value).__name__}")
        return value
    if key.kind is str:
        if not isinstance(value, str):
            raise _bad(dotted, value, f"expected a string, got {type(value).__name__}")
        if key.choices is not None and value not in key.choices:
            options = ", ".join(repr(c) for c in key.choices)
            hint = suggest(value, key.choices)
            raise _bad(dotted, value, f"must be one of {options}{hint}")
        return value
    number = _number(dotted, key, value)
    if not key.in_range(number):
        raise _bad(dotted, value, key.range_text())
    return number


def _kind_word(key: Key) -> str:
    """What a key expects, with its range: 'an integer (must be in [1, 64])'."""
    word = {float: "a number", int: "an integer", bool: "true or false", str: "a string"}[key.kind]
    return f"{word} ({key.range_text()})" if key.range_text() else word


def _number(dotted: str, key: Key, value: Any) -> float | int:
    """A finite float or integral int for a numeric key."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise _bad(dotted, value, f"expected {_kind_word(key)}, got {type(value).__name__}")
    try:
        finite = math.isfinite(value)
    except OverflowError:  # an int beyond float range (TOML integers are unbounded)
        raise _bad(dotted, value, f"too large: expected {_kind_word(key)}") from None
    if not finite:
        raise _bad(dotted, value, "must be a finite number")
    if key.kind is float:
        return float(value)
    if isinstance(value, numbers.Integral):
        return int(value)
    if float(value).is_integer():
        return int(value)
    raise _bad(dotted, value, f"expected {_kind_word(key)}")


@dataclass(frozen=True)
class Rule:
    """A cross-key check: valid keys that are refused together.

    ``check(values)`` returns the refusal message (naming the keys, their
    values and what is required) or ``None``; ``doc`` says the rule in words
    for the configuration reference.
    """

    keys: tuple[str, ...]
    doc: str
    check: Callable[[Mapping[str, Mapping[str, Any]]], str | None]


RULES: list[Rule] = []


def _rule(*keys: str, doc: str):
    """Register the decorated function as a :class:`Rule` over ``keys``."""

    def register(check):
        RULES.append(Rule(tuple(keys), doc, check))
        return check

    return register


@_rule("aux_tether.enabled", "main_tether.count",
       doc="An auxiliary ring needs at least 3 main tethers.")
def _aux_ring(v):
    if v["aux_tether"]["enabled"] and v["main_tether"]["count"] < 3:
        return (
            f"aux_tether.enabled = true with main_tether.count = {v['main_tether']['count']}: "
            "an auxiliary ring needs at least 3 main tethers (set aux_tether.enabled = false)"
        )
    return None


@_rule("deployment.final_length", "deployment.initial_length", "deployment.speed",
       doc="With deployment enabled and a positive speed, final_length must be >= initial_length "
           "(tethers are reeled out, never in).")
def _deploy_direction(v):
    dep = v["deployment"]
    if dep["enabled"] and dep["speed"] > 0 and dep["final_length"] < dep["initial_length"]:
        return (
            f"deployment.final_length = {dep['final_length']!r} is less than "
            f"deployment.initial_length = {dep['initial_length']!r} with deployment.speed = "
            f"{dep['speed']!r}: tethers are reeled out, so final_length must be >= initial_length"
        )
    return None


@_rule("deployment.speed", "deployment.initial_length", "deployment.final_length",
       doc="With deployment enabled and speed 0, initial_length must equal final_length.")
def _deploy_speed(v):
    dep = v["deployment"]
    if dep["enabled"] and dep["speed"] == 0 and dep["final_length"] != dep["initial_length"]:
        return (
            f"deployment.speed = {dep['speed']!r} with deployment.initial_length = "
            f"{dep['initial_length']!r} and deployment.final_length = {dep['final_length']!r}: "
            "the tethers would never reach final_length (deployment.speed must be > 0)"
        )
    return None


@_rule("deployment.start", "output.duration",
       doc="With deployment enabled, deployment.start must be < output.duration.")
def _deploy_window(v):
    dep, out = v["deployment"], v["output"]
    if dep["enabled"] and dep["start"] >= out["duration"]:
        return (
            f"deployment.start = {dep['start']!r} with output.duration = {out['duration']!r}: "
            "the deployment starts after the run ends (deployment.start must be < output.duration)"
        )
    return None


@_rule("environment.wind_model", "environment.wind_file",
       doc="wind_model = 'series' needs environment.wind_file.")
def _wind_file(v):
    env = v["environment"]
    if env["wind_model"] == "series" and env["wind_file"] is None:
        return ("environment.wind_model = 'series' with environment.wind_file unset: name the time series "
                "file (CSV or NetCDF with columns time, speed, density, temperature)")
    return None


@_rule("control.stop", "control.start",
       doc="control.stop, when set, must be > control.start (a non-empty window).")
def _control_order(v):
    ctl = v["control"]
    if ctl["stop"] is not None and ctl["stop"] <= ctl["start"]:
        return (
            f"control.stop = {ctl['stop']!r} is not after control.start = {ctl['start']!r}: "
            "control.stop must be > control.start"
        )
    return None


@_rule("control.start", "output.duration",
       doc="With control.mode other than 'none', control.start must be < output.duration.")
def _control_window(v):
    ctl, out = v["control"], v["output"]
    if ctl["mode"] != "none" and ctl["start"] >= out["duration"]:
        return (
            f"control.start = {ctl['start']!r} with output.duration = {out['duration']!r}: "
            "the control window starts after the run ends (control.start must be < output.duration)"
        )
    return None


@_rule("output.save_interval", "output.duration",
       doc="output.save_interval must be <= output.duration.")
def _save_interval(v):
    out = v["output"]
    if out["save_interval"] > out["duration"]:
        return (
            f"output.save_interval = {out['save_interval']!r}: must be <= "
            f"output.duration = {out['duration']!r}"
        )
    return None


@_rule("solver.dt0", "output.duration", doc="solver.dt0 must be <= output.duration.")
def _first_step(v):
    sol, out = v["solver"], v["output"]
    if sol["dt0"] > out["duration"]:
        return f"solver.dt0 = {sol['dt0']!r}: must be <= output.duration = {out['duration']!r}"
    return None


FIXED_STEP_ONLY = frozenset({"euler"})
"""The methods that give no error estimate, so take fixed steps only (tests/test_config.py checks this
against the solvers)."""


@_rule("solver.method", "solver.adaptive",
       doc="A method without an error estimate (euler) needs solver.adaptive = false.")
def _fixed_step_method(v):
    sol = v["solver"]
    if sol["method"] in FIXED_STEP_ONLY and sol["adaptive"]:
        return (f"solver.method = {sol['method']!r} with solver.adaptive = true: this method gives no error "
                "estimate for a step-size controller (set solver.adaptive = false, or choose another method)")
    return None


@_rule("solver.max_steps", "solver.adaptive", "solver.dt0", "output.duration",
       doc="With fixed steps (solver.adaptive = false), solver.max_steps must be >= "
           "output.duration / solver.dt0.")
def _fixed_steps(v):
    sol, out = v["solver"], v["output"]
    if sol["adaptive"]:
        return None
    needed = out["duration"] / sol["dt0"]
    if needed * (1 - 1e-12) > sol["max_steps"]:
        return (
            f"solver.max_steps = {sol['max_steps']!r} with solver.adaptive = false: "
            f"output.duration / solver.dt0 = {needed:.6g} fixed steps are needed "
            "(raise solver.max_steps or solver.dt0)"
        )
    return None


def _check_consistency(v: Mapping[str, Mapping[str, Any]]) -> None:
    """Apply every :data:`RULES` entry; raise ConfigError on the first refusal."""
    for rule in RULES:
        message = rule.check(v)
        if message:
            raise ConfigError(message)


def _resolve(sections: Mapping[str, Any]) -> dict[str, dict[str, Any]]:
    """Validate user sections and fill in defaults; return nested plain dicts."""
    for section, given in sections.items():
        if section not in SCHEMA:
            raise _unknown_section(section)
        if not isinstance(given, Mapping):
            raise ConfigError(
                f"section '{section}' must be a table of keys, got {type(given).__name__} {_short(given)!r}"
            )
        for name in given:
            if name not in SCHEMA[section]:
                raise _unknown_key(section, str(name))
    values: dict[str, dict[str, Any]] = {}
    for section, keys in SCHEMA.items():
        given = sections.get(section, {})
        values[section] = {
            name: _coerce(f"{section}.{name}", key, given.get(name, key.default))
            for name, key in keys.items()
        }
    _check_consistency(values)
    return values


# --------------------------------------------------------------------------
# Config


class Section(Mapping):
    """A read-only namespace of one section's resolved values."""

    __slots__ = ("_name", "_values")

    def __init__(self, name: str, values: Mapping[str, Any]):
        object.__setattr__(self, "_name", name)
        object.__setattr__(self, "_values", MappingProxyType(dict(values)))

    def __getattr__(self, name: str) -> Any:
        if name.startswith("_"):
            raise AttributeError(name)
        try:
            return self._values[name]
        except KeyError:
            raise AttributeError(str(_unknown_key(self._name, name))) from None

    def __setattr__(self, name: str, value: Any) -> None:
        raise AttributeError(f"{self._name} is read-only; use Config.replace")

    def __delattr__(self, name: str) -> None:
        raise AttributeError(f"{self._name} is read-only")

    def __getitem__(self, name: str) -> Any:
        return self._values[name]

    def __iter__(self) -> Iterator[str]:
        return iter(self._values)

    def __len__(self) -> int:
        return len(self._values)

    def __dir__(self):
        return list(self._values)

    def __repr__(self) -> str:
        body = ", ".join(f"{k}={v!r}" for k, v in self._values.items())
        return f"{self._name}({body})"

    def __reduce__(self):
        return (Section, (self._name, dict(self._values)))


class Config:
    """An immutable, validated E-sail configuration.

    ``Config(main_tether={"length": 100.0})``: each keyword is a section given
    as a dict; unspecified keys take their defaults. Raises ConfigError.
    """

    __slots__ = ("_sections",)

    def __init__(self, **sections: Mapping[str, Any]):
        values = _resolve(sections)
        object.__setattr__(
            self, "_sections",
            MappingProxyType({name: Section(name, v) for name, v in values.items()}),
        )

    def __getattr__(self, name: str) -> Section:
        if name.startswith("_"):
            raise AttributeError(name)
        try:
            return self._sections[name]
        except KeyError:
            raise AttributeError(str(_unknown_section(name))) from None

    def __setattr__(self, name: str, value: Any) -> None:
        raise AttributeError("Config is immutable; use replace() or with_overrides()")

    def __delattr__(self, name: str) -> None:
        raise AttributeError("Config is immutable")

    def __dir__(self):
        return [*SCHEMA, *(m for m in type(self).__dict__ if not m.startswith("_"))]

    def __getitem__(self, dotted: str) -> Any:
        """The value of a dotted key, e.g. ``cfg["main_tether.length"]``."""
        try:
            section, name = split_dotted(dotted)
        except ConfigError as err:
            raise KeyError(str(err)) from None
        return self._sections[section][name]

    def __contains__(self, dotted: object) -> bool:
        return isinstance(dotted, str) and dotted in _DOTTED

    def _items(self) -> tuple[tuple[str, Any], ...]:
        return tuple(
            (f"{s}.{k}", v) for s, sec in self._sections.items() for k, v in sec.items()
        )

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Config):
            return NotImplemented
        return self._items() == other._items()

    def __hash__(self) -> int:
        return hash(self._items())

    def __repr__(self) -> str:
        changed = self._changed()
        body = ", ".join(f"{s}={v!r}" for s, v in changed.items())
        return f"Config({body})"

    def __reduce__(self):
        return (_rebuild, (self._nested(),))

    def _changed(self) -> dict[str, dict[str, Any]]:
        """The values that differ from the defaults, by section."""
        changed: dict[str, dict[str, Any]] = {}
        for dotted, value in self._items():
            section, name = dotted.split(".")
            if value != SCHEMA[section][name].default:
                changed.setdefault(section, {})[name] = value
        return changed

    def _nested(self) -> dict[str, dict[str, Any]]:
        return {s: dict(sec) for s, sec in self._sections.items()}

    def replace(self, **changes: Any) -> Config:
        """A new validated Config with dotted keys and/or sections changed.

        ``cfg.replace(**{"main_tether.length": 5.0})`` or
        ``cfg.replace(main_tether={"length": 5.0})`` (merged into the section).
        """
        nested = self._nested()
        for name, value in changes.items():
            if "." in name:
                section, key = split_dotted(name)
                nested[section][key] = value
                continue
            if name not in SCHEMA:
                raise _unknown_section(name)
            if not isinstance(value, Mapping):
                raise ConfigError(
                    f"section '{name}' must be given as a dict, got {type(value).__name__} {_short(value)!r}"
                )
            nested[name].update(value)
        return Config(**nested)

    def with_overrides(self, overrides) -> Config:
        """A new Config from ``"section.key=value"`` strings (command-line style)."""
        changes: dict[str, Any] = {}
        for text in overrides:
            dotted, value = parse_override(text)
            changes[dotted] = value
        return self.replace(**changes)

    def to_dict(self) -> dict[str, dict[str, Any]]:
        """Nested plain dict of all values; unset optional keys (None) omitted."""
        out: dict[str, dict[str, Any]] = {}
        for section, sec in self._sections.items():
            kept = {k: v for k, v in sec.items() if v is not None}
            if kept:
                out[section] = kept
        return out

    def to_toml(self) -> str:
        """The resolved config as TOML text; ``load_config_text`` reads it back."""
        return tomli_w.dumps(self.to_dict())

    def warnings(self) -> list[str]:
        """Implausible but valid settings, as human-readable sentences."""
        notes = [_density_warning(self, "main_tether", "aluminium", 2700.0)]
        if self.aux_tether.enabled:
            notes.append(_density_warning(self, "aux_tether", "Kapton", 1420.0))
        ctl, dep, out = self.control, self.deployment, self.output
        if ctl.mode != "none" and ctl.gain_hub == 0:
            notes.append(f"control.mode = {ctl.mode!r} with control.gain_hub = 0: the hub applies no torque")
        if ctl.mode == "hub+remote" and ctl.gain_remote == 0:
            notes.append("control.mode = 'hub+remote' with control.gain_remote = 0: "
                         "the remote units apply no force")
        if dep.enabled and dep.speed > 0:
            end = dep.start + (dep.final_length - dep.initial_length) / dep.speed
            if end > out.duration:
                notes.append(f"deployment ends at t = {end:.6g} s, after output.duration = "
                             f"{out.duration:.6g} s: the tethers will not reach deployment.final_length")
        if dep.enabled:
            mt = self.main_tether
            nominal = dep.final_length / mt.elements
            if dep.initial_length < nominal:
                notes.append(f"deployment.initial_length = {dep.initial_length:g} m is shorter than one element "
                             f"(deployment.final_length / main_tether.elements = {nominal:g} m): the first root "
                             "element is stiffer than the others, which shortens the stable step")
            if mt.length != dep.final_length:
                notes.append(f"main_tether.length = {mt.length:g} m is not used with deployment: the tethers "
                             "grow from deployment.initial_length to deployment.final_length")
        ringing = _ringing(self)
        if self.solver.method == "rk4" and ringing:
            notes.append(f"solver.method = 'rk4' with {ringing}; RK4 damps undamped waves it steps over "
                         "(|R(iy)| < 1) and its error estimate does not see it (94 % of the root tension's "
                         "spread lost by hour 5 on a 10 m sail from unstretched tethers): use 'auto' or 'dopri8'")
        env = self.environment
        if env.wind_file is not None and env.wind_model != "series":
            notes.append(f"environment.wind_file is set but environment.wind_model = {env.wind_model!r}: "
                         "the file is not read")
        if env.wind_model == "synthetic" and env.wind_sample_interval > 0.25 * env.wind_correlation_time:
            notes.append(f"environment.wind_sample_interval = {env.wind_sample_interval:g} s is more than a quarter "
                         f"of environment.wind_correlation_time = {env.wind_correlation_time:g} s: the interpolated "
                         "series is smoother than its stated model")
        if self.voltage_control.mode != "constant" and self.voltage_control.margin == 0:
            notes.append(f"voltage_control.mode = {self.voltage_control.mode!r} with voltage_control.margin = 0: "
                         "the voltages are not modulated")
        if out.checkpoint_interval is not None and out.checkpoint_interval > out.duration:
            notes.append(f"output.checkpoint_interval = {out.checkpoint_interval:g} s is longer than "
                         f"output.duration = {out.duration:g} s: no checkpoint will be written")
        return [n for n in notes if n]


def _rebuild(nested: dict[str, dict[str, Any]]) -> Config:
    return Config(**nested)


_DENSITY_RANGE = (100.0, 25000.0)


def _density_warning(cfg: Config, section: str, material: str, rho: float) -> str:
    """A warning if a tether's implied material density is implausible, else ''."""
    sec = cfg._sections[section]
    area = math.pi * sec["radius"] * sec["radius"]  # inf, not OverflowError, for a huge radius
    density = sec["linear_density"] / area if area > 0 else math.inf  # radius**2 may underflow
    lo, hi = _DENSITY_RANGE
    if lo <= density <= hi:
        return ""
    return (
        f"{section}: implied material density linear_density / (pi radius^2) = "
        f"{density:.4g} kg/m^3 is outside [{lo:g}, {hi:g}] kg/m^3; {_article(material)} {material} tether "
        f"({rho:g} kg/m^3) of radius {sec['radius']:g} m would have "
        f"{section}.linear_density = {rho * area:.4g} kg/m"
    )


def _article(word: str) -> str:
    return "an" if word[:1].lower() in "aeiou" else "a"


# --------------------------------------------------------------------------
# Parsing override strings

_TRUE = {"true", "1", "yes", "on"}
_FALSE = {"false", "0", "no", "off"}


def parse_override(text: str) -> tuple[str, Any]:
    """``"section.key=value"`` -> ``("section.key", value)`` parsed by the key's kind."""
    dotted, eq, raw = text.partition("=")
    dotted, raw = dotted.strip(), raw.strip()
    if not eq or not dotted:
        raise ConfigError(f"bad override {text!r}: expected 'section.key=value'")
    section, name = split_dotted(dotted)
    return dotted, _parse_value(dotted, SCHEMA[section][name], raw)


def _parse_value(dotted: str, key: Key, raw: str) -> Any:
    """Parse the text of one override value by the key's kind."""
    if key.optional and raw.lower() in ("none", "null"):
        return None
    if key.kind is str:
        if len(raw) >= 2 and raw[0] == raw[-1] and raw[0] in "'\"":
            return raw[1:-1]
        return raw
    if key.kind is bool:
        word = raw.lower()
        if word in _TRUE or word in _FALSE:
            return word in _TRUE
        raise _bad(dotted, raw, "expected true/false, 1/0 or yes/no")
    try:
        return int(raw) if key.kind is int and _looks_int(raw) else float(raw)
    except ValueError:
        raise _bad(dotted, raw, f"expected {_kind_word(key)}") from None


def _looks_int(raw: str) -> bool:
    try:
        int(raw)
    except ValueError:
        return False
    return True


# --------------------------------------------------------------------------
# Loading


def load_config_text(text: str, source: str = "<string>") -> Config:
    """A Config from TOML text; TOML syntax errors become ConfigError."""
    try:
        data = tomllib.loads(text)
    except ValueError as err:  # TOMLDecodeError, or an integer too long to convert
        raise ConfigError(f"{source}: invalid TOML: {err}") from None
    return Config(**data)


def load_config(path: str | Path) -> Config:
    """A Config from a TOML file. Raises OSError if unreadable, else ConfigError."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError as err:
        raise ConfigError(f"{path}: not a UTF-8 TOML file ({err.reason} at byte {err.start})") from None
    return load_config_text(text, source=str(path))


def default_config() -> Config:
    """The paper's default case (Table 1)."""
    return Config()


# --------------------------------------------------------------------------
# Derived quantities


# --------------------------------------------------------------------------
# The integration method


def _ringing(cfg: Config) -> str | None:
    """Why the main tethers' undamped axial waves ring in this case (a phrase), or None.

    They ring from unstretched tethers (the start is far from the spinning
    equilibrium) and in a deployment (each node release, and the reels'
    abrupt stop). Only structural keys decide, so every member of a sweep
    gets the same answer.
    """
    if cfg.deployment.enabled:
        return "deployment.enabled = true: node releases and the reels' stop ring the tethers' axial waves"
    if cfg.initial.state == "unstretched":
        return "initial.state = 'unstretched': the tethers ring axially from a start away from the spinning equilibrium"
    return None


TOLERANCE = 1e-8
"""``solver.rtol`` and ``solver.atol`` when unset, where the tethers' axial waves do not ring."""

RINGING_TOLERANCE = 1e-11
"""``solver.rtol`` and ``solver.atol`` when unset, where they ring (:func:`_ringing`). The undamped waves
lose what the integrator damps at every step and drift in phase: on a 4-tether 10 m sail from
unstretched tethers, against Dopri8 at 1e-12, Dopri8 at 1e-8 lost 13 % of the root tension's spread
in the first hour and 49 % by 5 h; pointwise, Dopri8 at 1e-10 parted from 1e-12 by 1e-3 of the
tension's swing at 51 min and at 1e-11 only at 2.3 h, when the snapping tethers' chaos parts every
tolerance (docs/model.md section 4)."""


class SolverChoice(NamedTuple):
    """The method and tolerances a run integrates with, and why (a phrase for the summary and ``esail check``)."""

    method: str
    rtol: float
    atol: float
    reason: str


def solver_choice(cfg: Config) -> SolverChoice:
    """What ``solver.method = "auto"`` and unset tolerances mean for ``cfg`` (docs/model.md section 4).

    Method: ``solver.method`` itself unless ``"auto"``; then ``"dopri8"``
    where the main tethers' axial waves ring (:func:`_ringing`: RK4 damps
    undamped oscillations it steps over, ``|R(iy)| < 1``, unseen by its
    error estimate) or where the hub torque drives them (``control.mode =
    'hub'``: RK4 took 2.5-5x Dopri8's steps on the paper's four hub-control
    cases), else ``"rk4"`` (from the spinning equilibrium the axial waves
    are not excited, and RK4 at its stability limit is the fastest at the
    same accuracy). Tolerances: as given, else :data:`RINGING_TOLERANCE`
    where the waves ring and :data:`TOLERANCE` elsewhere. Only structural
    keys decide, so every member of a sweep integrates alike.
    """
    ringing = _ringing(cfg)
    method = cfg.solver.method
    if method != "auto":
        why = "as set by solver.method"
    elif ringing:
        method, why = "dopri8", f"chosen by 'auto': {ringing}, which RK4 would damp"
    elif cfg.control.mode == "hub":
        method, why = "dopri8", "chosen by 'auto': control.mode = 'hub' drives modes that RK4 resolves with 2.5-5x Dopri8's steps"
    else:
        method, why = "rk4", ("chosen by 'auto': from the spinning equilibrium the tethers' axial waves are not "
                              "excited, and RK4 at its stability limit is the fastest method at the same accuracy")
    unset = RINGING_TOLERANCE if ringing else TOLERANCE
    rtol = unset if cfg.solver.rtol is None else cfg.solver.rtol
    atol = unset if cfg.solver.atol is None else cfg.solver.atol
    if (cfg.solver.rtol is None or cfg.solver.atol is None) and cfg.solver.adaptive:
        why += f"; tolerances unset: {unset:g}" + (" where the axial waves ring" if ringing else "")
    return SolverChoice(method, rtol, atol, why)


# --------------------------------------------------------------------------
# The parameter table: what each key maps to, derived from SCHEMA

PARAM_KEYS: Mapping[str, tuple[str, float]] = MappingProxyType(
    {d: (key.param, key.factor) for d, key in iter_keys() if key.param}
)
"""Dotted key -> ``(Params field, factor)``: ``Params.field = factor * value`` (SI)."""

DIFFERENTIABLE_KEYS: Mapping[str, tuple[str, float]] = MappingProxyType(
    {d: (key.param, key.factor) for d, key in iter_keys() if key.param and key.kind is float and key.differentiable}
)
"""The continuous keys a gradient may be taken with respect to (a subset of :data:`PARAM_KEYS`)."""

STRUCTURAL_KEYS: frozenset[str] = frozenset(d for d, key in iter_keys() if key.structural)
"""Keys that change array shapes, compiled code paths or the saved times."""

CONFIGURATION_OFFSET: Mapping[str, float] = MappingProxyType({"I": -0.5, "II": 0.0, "III": 0.5})
"""Spin-plane offset of each hub configuration, in hub heights along Xb."""


def aux_chord(hub_radius, main_length, count: int):
    """Remote-unit to remote-unit chord (m): ``2 (r + L) sin(pi / m)``; floats or traced arrays."""
    return 2.0 * (hub_radius + main_length) * math.sin(math.pi / count)


@dataclass(frozen=True)
class Derivation:
    """Which Params fields a config leaves to be derived from others (static, hashable).

    ``aux_chord``: ``aux_length`` is the chord of ``hub_radius`` and
    ``main_length`` (``aux_tether.length`` unset); ``offset_factor``:
    ``spin_plane_offset = offset_factor * hub_height`` (``attitude.spin_plane_offset``
    unset), None when the offset is given; ``commanded_from_attitude``:
    ``commanded_sail_angle = |sail_angle|`` (``voltage_control.sail_angle_deg``
    unset); ``max_voltage_nominal``: ``max_voltage = voltage``
    (``voltage_control.max_voltage`` unset).
    """

    count: int
    aux_chord: bool
    offset_factor: float | None
    commanded_from_attitude: bool = True
    max_voltage_nominal: bool = True

    @classmethod
    def of(cls, cfg: Config) -> Derivation:
        """The derivation a config implies."""
        given = cfg.attitude.spin_plane_offset is not None
        factor = None if given else CONFIGURATION_OFFSET[cfg.attitude.configuration]
        vc = cfg.voltage_control
        return cls(cfg.main_tether.count, cfg.aux_tether.length is None, factor,
                   vc.sail_angle_deg is None, vc.max_voltage is None)

    def apply(self, fields: Mapping[str, Any], changed=None) -> dict[str, Any]:
        """``fields`` (Params field -> float or array) with the derived fields recomputed.

        With ``changed`` (a set of field names), a derived field is recomputed
        only when one of its inputs changed and it was not set itself, so a
        value given explicitly wins. Differentiable: the chain rule follows.
        """
        out = dict(fields)
        touched = (lambda *names: True) if changed is None else (lambda *names: any(n in changed for n in names))
        fixed = set() if changed is None else set(changed)
        if self.aux_chord and "aux_length" not in fixed and touched("hub_radius", "main_length"):
            out["aux_length"] = aux_chord(out["hub_radius"], out["main_length"], self.count)
        if self.offset_factor is not None and "spin_plane_offset" not in fixed and touched("hub_height"):
            out["spin_plane_offset"] = self.offset_factor * out["hub_height"]
        if self.commanded_from_attitude and "commanded_sail_angle" not in fixed and touched("sail_angle"):
            out["commanded_sail_angle"] = abs(out["sail_angle"])
        if self.max_voltage_nominal and "max_voltage" not in fixed and touched("voltage"):
            out["max_voltage"] = out["voltage"]
        return out


def param_values(cfg: Config) -> dict[str, float]:
    """Every Params field (SI floats) of a config, from :data:`PARAM_KEYS` and the :class:`Derivation`.

    Booleans become 1.0 / 0.0; an unset ``control.stop`` is ``inf``.
    """
    values = {}
    for dotted, (field, factor) in PARAM_KEYS.items():
        raw = cfg[dotted]
        values[field] = math.inf if raw is None else factor * float(raw)
    return Derivation.of(cfg).apply(values)


def spin_plane_offset(cfg: Config) -> float:
    """Spin-plane position along Xb from the hub centre (m).

    ``attitude.spin_plane_offset`` if set, else by configuration:
    I: -height/2, II: 0, III: +height/2.
    """
    return param_values(cfg)["spin_plane_offset"]


def aux_length(cfg: Config) -> float:
    """Unstretched auxiliary tether length (m): given, or the chord 2 (r + L) sin(pi/m)."""
    return param_values(cfg)["aux_length"]
