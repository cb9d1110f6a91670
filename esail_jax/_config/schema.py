"""The configuration schema: every key of every section, declared once.

Each :class:`Key` carries its default (the paper's Table 1), kind, units,
one-line doc, allowed range, and what it maps to: the ``Params`` field it
sets (``param``, SI value ``factor * value``) and whether it changes the
compiled code (``structural``). ``docs/config.md`` is generated from
:data:`SCHEMA` and :data:`SECTION_DOCS` (``python -m esail_jax._io.docs``).
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any

from .._model.constants import AU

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
RK4 of ``esail_jax._solvers.rk4``, and the linearly implicit Rosenbrock-W methods of ``esail_jax._solvers.rosenbrock``
(``esail_jax._solvers.integrate.SOLVERS`` holds the classes)."""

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
        "fault": "Faults in flight, each a [[fault]] table (repeatable): a main tether cut, a remote unit's thruster stuck, a tether's voltage lost, from a time on (docs/faults.md).",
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
        "rtol": _f(None, "1", "Relative tolerance of the step-size controller; unset: 5e-8; 1e-8 under hub-torque control (control.mode = 'hub'); 1e-11 where the tethers' axial waves ring (a deployment, an unstretched start), which looser tolerances damp (docs/model.md section 4, docs/accuracy.md).", optional=True, lo=0.0, lo_open=True, hi=1.0, hi_open=True),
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
        "save_shape": _b(False, "Whether to save every node's position at the saved times (main and aux tethers, cut ends; hub frame and inertial axes) for `esail plot --shape` and `esail animate`; `esail check` states their size.", structural=True),
        "progress": _b(True, "Whether to show a progress bar."),
        "checkpoint_interval": _f(None, "s", "Simulated time between checkpoints; unset: no checkpoints.", optional=True, **_POS),
    },
}

FAULT_KINDS = ("cut", "stuck_thruster", "voltage_loss")
"""The kinds of ``[[fault]]``: a main tether severed, a remote unit's thruster frozen, a tether's voltage lost."""

FAULT_KEYS: Mapping[str, Key] = MappingProxyType({
    "kind": _s("cut", "What fails: 'cut' severs main tether `tether` (the outer part keeps its remote unit and the aux tethers, and loses the voltage); 'stuck_thruster' freezes remote unit `tether`'s control force; 'voltage_loss' sets tether `tether`'s voltage to `voltage`.", FAULT_KINDS),
    "time": _f(3600.0, "s", "When the fault happens.", **_POS),
    "tether": _i(0, "1", "Which main tether (or its remote unit), 0-based as the results' tether index.", lo=0, hi=63),
    "element": _i(0, "1", "cut: the severed element, 0-based from the hub (the root element is 0).", lo=0, hi=399),
    "fraction": _f(0.5, "1", "cut: where along the element, from its hub end; 1 cuts at its outer node.", lo=0.0, lo_open=True, hi=1.0),
    "distance": _f(None, "m", "cut: where, as the unstretched distance from the anchor; overrides element and fraction.", optional=True, **_POS),
    "force": _f(None, "N", "stuck_thruster: the force it is stuck at, along the spin direction; unset: the control force at `time`.", optional=True),
    "voltage": _f(0.0, "V", "voltage_loss: the tether's voltage from `time` on.", **_NONNEG),
})
"""The keys of one ``[[fault]]`` table (named ``fault.<i>.<key>``, ``i`` its 0-based place in the list)."""

FAULT_SWEEPABLE = frozenset({"time", "tether", "element", "fraction", "distance", "force", "voltage"})
"""The keys of a fault a sweep may vary (traced: a new value never recompiles); ``kind`` is structural."""

SCHEMA: Mapping[str, Mapping[str, Key]] = MappingProxyType(
    {name: MappingProxyType(keys) for name, keys in _SCHEMA.items()}
)

DOTTED_KEYS: tuple[str, ...] = tuple(f"{s}.{k}" for s, keys in SCHEMA.items() for k in keys)


def iter_keys() -> Iterator[tuple[str, Key]]:
    """Yield ``(dotted_key, Key)`` for every key, in schema order."""
    for section, keys in SCHEMA.items():
        for name, key in keys.items():
            yield f"{section}.{name}", key
