"""Rules across keys: the combinations refused together, and the valid but implausible ones warned about.

A refusal (:data:`RULES`) and a warning (:data:`WARNINGS`) are each a
:class:`Rule`: the keys it reads, a sentence for the configuration
reference, and a check of the resolved values (``v[section][key]``) that
returns the message or ``None``. :func:`resolve` validates user sections
against the schema and the refusals.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

from .schema import FAULT_KEYS, SCHEMA, ConfigError
from .values import coerce, short, suggest, unknown_key, unknown_section


@dataclass(frozen=True)
class Rule:
    """A cross-key check: valid values that are refused, or warned about, together.

    ``check(values)`` returns the message (naming the keys, their
    values and what is required) or ``None``; ``doc`` says the rule in words
    for the configuration reference.
    """

    keys: tuple[str, ...]
    doc: str
    check: Callable[[Mapping[str, Mapping[str, Any]]], str | None]


RULES: list[Rule] = []
"""The refusals: combinations of valid values that :func:`resolve` refuses (a ConfigError)."""

WARNINGS: list[Rule] = []
"""The warnings: valid but implausible settings (``Config.warnings()``, ``esail check``, a run's attrs)."""


def _registered(registry: list[Rule], keys: tuple[str, ...], doc: str):
    def register(check):
        registry.append(Rule(keys, doc, check))
        return check

    return register


def _rule(*keys: str, doc: str):
    """Register the decorated function as a refusal over ``keys``."""
    return _registered(RULES, keys, doc)


def _warning(*keys: str, doc: str):
    """Register the decorated function as a warning over ``keys``."""
    return _registered(WARNINGS, keys, doc)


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


@_rule("fault", "main_tether.count", "main_tether.elements", "main_tether.length", "main_tether.mass_matrix",
       "output.duration", "deployment.enabled", "solver.method", "control.mode",
       doc="Each fault happens before output.duration, on a tether and element that exist (a distance within "
           "main_tether.length); one cut per tether and one fault of a kind per tether or remote unit; no faults "
           "with deployment; a cut needs an explicit method (not ros34pw2/ros34pw3) and, inside an element, the "
           "consistent mass matrix; a stuck thruster without a force needs control.mode = 'hub+remote'.")
def _faults(v):
    mt, seen = v["main_tether"], {}
    for i, f in enumerate(v["fault"]):
        name, kind = f"fault.{i}", f["kind"]
        if v["deployment"]["enabled"]:
            return f"{name} (kind = {kind!r}) with deployment.enabled = true: faults during a deployment are not supported"
        if f["time"] >= v["output"]["duration"]:
            return (f"{name}.time = {f['time']!r} with output.duration = {v['output']['duration']!r}: "
                    "the fault happens after the run ends (time must be < output.duration)")
        if f["tether"] >= mt["count"]:
            return (f"{name}.tether = {f['tether']!r}: main_tether.count = {mt['count']}, so tether must be in "
                    f"[0, {mt['count'] - 1}]")
        earlier = seen.setdefault((kind, f["tether"]), i)
        if earlier != i:
            what = "a tether is cut once" if kind == "cut" else "one fault of a kind per tether"
            return f"{name} repeats fault.{earlier} (kind = {kind!r}, tether = {f['tether']}): {what}"
        if kind == "cut":
            if f["distance"] is not None and f["distance"] > mt["length"]:
                return (f"{name}.distance = {f['distance']!r}: beyond the tether's end (must be <= "
                        f"main_tether.length = {mt['length']!r})")
            if f["distance"] is None and f["element"] >= mt["elements"]:
                return (f"{name}.element = {f['element']!r}: main_tether.elements = {mt['elements']}, so element "
                        f"must be in [0, {mt['elements'] - 1}]")
            if v["solver"]["method"] in ("ros34pw2", "ros34pw3"):
                return (f"{name} (a cut) with solver.method = {v['solver']['method']!r}: the Rosenbrock-W "
                        "methods' condensed solve assumes uncut tethers (use 'auto' or an explicit method)")
            at_node = cut_place(f, mt["length"], mt["elements"])[1] == 1.0
            if mt["mass_matrix"] == "lumped" and not at_node:
                return (f"{name} cuts inside an element with main_tether.mass_matrix = 'lumped': splitting a "
                        "lumped element does not conserve angular momentum (cut at a node, fraction = 1, or use "
                        "the consistent mass matrix)")
        if kind == "stuck_thruster" and f["force"] is None and v["control"]["mode"] != "hub+remote":
            return (f"{name} (a stuck thruster frozen at its control force) with control.mode = "
                    f"{v['control']['mode']!r}: the remote units' thrusters are not used (set {name}.force)")
    return None


def cut_place(fault: Mapping[str, Any], length: float, elements: int) -> tuple[int, float]:
    """Where a cut fault severs its tether: ``(element, fraction)``, 0-based, the fraction in (0, 1].

    From ``distance`` (m from the anchor, unstretched) when given, else the
    fault's ``element`` and ``fraction``; a cut within 1e-9 of an element's
    length from a node is at that node (fraction 1 of the element inside).
    """
    if fault["distance"] is None:
        element, fraction = fault["element"], fault["fraction"]
    else:
        place = fault["distance"] / (length / elements)
        element = min(max(math.ceil(place - 1e-9) - 1, 0), elements - 1)
        fraction = place - element
    return element, (1.0 if fraction > 1.0 - 1e-9 else min(fraction, 1.0))


def check_consistency(v: Mapping[str, Mapping[str, Any]]) -> None:
    """Apply every :data:`RULES` entry; raise ConfigError on the first refusal."""
    for rule in RULES:
        message = rule.check(v)
        if message:
            raise ConfigError(message)


FAULT_COMMON = frozenset({"kind", "time", "tether"})
"""The keys every kind of fault has."""

FAULT_APPLIES = {"cut": frozenset({"element", "fraction", "distance"}), "stuck_thruster": frozenset({"force"}),
                 "voltage_loss": frozenset({"voltage"})}
"""The keys of each kind of fault beyond :data:`FAULT_COMMON`."""


def fault_keys_given(fault: Mapping[str, Any]) -> dict[str, Any]:
    """The keys of a resolved fault that mean something for its kind (``distance`` or ``element`` and
    ``fraction`` for a cut; unset optional keys left out): what writing it back needs."""
    keys = FAULT_COMMON | FAULT_APPLIES[fault["kind"]]
    if fault["kind"] == "cut":
        keys = keys - ({"element", "fraction"} if fault["distance"] is not None else {"distance"})
    return {k: v for k, v in fault.items() if k in keys and v is not None}


def _resolve_faults(given: Any) -> list[dict[str, Any]]:
    """The ``[[fault]]`` list validated key by key (``fault.<i>.<key>`` in messages), defaults filled in."""
    if isinstance(given, Mapping) or not isinstance(given, (list, tuple)):
        raise ConfigError(f"fault must be a list of tables ([[fault]] in TOML, a list of dicts in Python), "
                          f"got {type(given).__name__} {short(given)!r}")
    out = []
    for i, entry in enumerate(given):
        if not isinstance(entry, Mapping):
            raise ConfigError(f"fault.{i} must be a table of keys, got {type(entry).__name__} {short(entry)!r}")
        for name in entry:
            if name not in FAULT_KEYS:
                hint = suggest(str(name), FAULT_KEYS, prefix=f"fault.{i}.")
                raise ConfigError(f"unknown key 'fault.{i}.{name}'{hint or '; keys of [[fault]] are ' + ', '.join(FAULT_KEYS)}")
        kind = coerce(f"fault.{i}.kind", FAULT_KEYS["kind"], entry.get("kind", FAULT_KEYS["kind"].default))
        for name in entry:
            if name not in FAULT_COMMON | FAULT_APPLIES[kind]:
                raise ConfigError(f"fault.{i}.{name} does not apply to kind = {kind!r} (its keys are "
                                  f"{', '.join(sorted(FAULT_COMMON | FAULT_APPLIES[kind]))})")
        if "distance" in entry and ("element" in entry or "fraction" in entry):
            raise ConfigError(f"fault.{i}: give distance, or element and fraction, not both")
        out.append({name: coerce(f"fault.{i}.{name}", key, entry.get(name, key.default))
                    for name, key in FAULT_KEYS.items()})
    return out


def resolve(sections: Mapping[str, Any]) -> dict[str, Any]:
    """Validate user sections and fill in defaults; return nested plain dicts (``fault``: a list of them)."""
    for section, given in sections.items():
        if section == "fault":
            continue
        if section not in SCHEMA:
            raise unknown_section(section)
        if not isinstance(given, Mapping):
            raise ConfigError(
                f"section '{section}' must be a table of keys, got {type(given).__name__} {short(given)!r}"
            )
        for name in given:
            if name not in SCHEMA[section]:
                raise unknown_key(section, str(name))
    values: dict[str, dict[str, Any]] = {}
    for section, keys in SCHEMA.items():
        given = sections.get(section, {})
        values[section] = {
            name: coerce(f"{section}.{name}", key, given.get(name, key.default))
            for name, key in keys.items()
        }
    values["fault"] = _resolve_faults(sections.get("fault", ()))
    check_consistency(values)
    return values



# --------------------------------------------------------------------------
# Warnings


def ringing(v: Mapping[str, Mapping[str, Any]]) -> str | None:
    """Why the main tethers' undamped axial waves ring in this case (a phrase), or None.

    They ring from unstretched tethers (the start is far from the spinning
    equilibrium) and in a deployment (each node release, and the reels'
    abrupt stop). Only structural keys decide, so every member of a sweep
    gets the same answer.
    """
    if v["deployment"]["enabled"]:
        return "deployment.enabled = true: node releases and the reels' stop ring the tethers' axial waves"
    if v["initial"]["state"] == "unstretched":
        return "initial.state = 'unstretched': the tethers ring axially from a start away from the spinning equilibrium"
    if any(f["kind"] == "cut" for f in v["fault"]):
        return "a cut: the tension released at the cut rings the tethers' axial waves"
    return None


DENSITY_RANGE = (100.0, 25000.0)
"""Plausible material densities of a tether (kg/m^3): ``linear_density / (pi radius^2)``."""


def _density(v, section: str, material: str, rho: float) -> str | None:
    sec = v[section]
    area = math.pi * sec["radius"] * sec["radius"]  # inf, not OverflowError, for a huge radius
    density = sec["linear_density"] / area if area > 0 else math.inf  # radius**2 may underflow
    lo, hi = DENSITY_RANGE
    if lo <= density <= hi:
        return None
    article = "an" if material[:1].lower() in "aeiou" else "a"
    return (
        f"{section}: implied material density linear_density / (pi radius^2) = "
        f"{density:.4g} kg/m^3 is outside [{lo:g}, {hi:g}] kg/m^3; {article} {material} tether "
        f"({rho:g} kg/m^3) of radius {sec['radius']:g} m would have "
        f"{section}.linear_density = {rho * area:.4g} kg/m"
    )


@_warning("main_tether.linear_density", "main_tether.radius",
          doc="The main tethers' implied material density is outside 100-25000 kg/m^3.")
def _main_density(v):
    return _density(v, "main_tether", "aluminium", 2700.0)


@_warning("aux_tether.linear_density", "aux_tether.radius", "aux_tether.enabled",
          doc="The auxiliary tethers' implied material density is outside 100-25000 kg/m^3 (the paper's "
              "Table 1 auxiliary tether is one: 2.705e-4 kg/m at radius 2.462e-5 m is ~142,000 kg/m^3).")
def _aux_density(v):
    return _density(v, "aux_tether", "Kapton", 1420.0) if v["aux_tether"]["enabled"] else None


@_warning("control.mode", "control.gain_hub", doc="Control enabled with control.gain_hub = 0.")
def _no_hub_gain(v):
    ctl = v["control"]
    if ctl["mode"] != "none" and ctl["gain_hub"] == 0:
        return f"control.mode = {ctl['mode']!r} with control.gain_hub = 0: the hub applies no torque"
    return None


@_warning("control.mode", "control.gain_remote", doc="control.mode = 'hub+remote' with control.gain_remote = 0.")
def _no_remote_gain(v):
    ctl = v["control"]
    if ctl["mode"] == "hub+remote" and ctl["gain_remote"] == 0:
        return "control.mode = 'hub+remote' with control.gain_remote = 0: the remote units apply no force"
    return None


@_warning("deployment.start", "deployment.speed", "deployment.initial_length", "deployment.final_length",
          "output.duration", doc="A deployment that cannot finish within the run.")
def _deployment_unfinished(v):
    dep, out = v["deployment"], v["output"]
    if dep["enabled"] and dep["speed"] > 0:
        end = dep["start"] + (dep["final_length"] - dep["initial_length"]) / dep["speed"]
        if end > out["duration"]:
            return (f"deployment ends at t = {end:.6g} s, after output.duration = {out['duration']:.6g} s: "
                    "the tethers will not reach deployment.final_length")
    return None


@_warning("deployment.initial_length", "deployment.final_length", "main_tether.elements",
          doc="A deployment starting shorter than one element (a stiffer first element, a shorter stable step).")
def _deployment_short_start(v):
    dep, mt = v["deployment"], v["main_tether"]
    nominal = dep["final_length"] / mt["elements"]
    if dep["enabled"] and dep["initial_length"] < nominal:
        return (f"deployment.initial_length = {dep['initial_length']:g} m is shorter than one element "
                f"(deployment.final_length / main_tether.elements = {nominal:g} m): the first root "
                "element is stiffer than the others, which shortens the stable step")
    return None


@_warning("main_tether.length", "deployment.final_length", doc="main_tether.length set but unused with deployment.")
def _deployment_length_unused(v):
    dep, mt = v["deployment"], v["main_tether"]
    if dep["enabled"] and mt["length"] != dep["final_length"]:
        return (f"main_tether.length = {mt['length']:g} m is not used with deployment: the tethers "
                "grow from deployment.initial_length to deployment.final_length")
    return None


@_warning("solver.method", "initial.state", "deployment.enabled",
          doc="solver.method = 'rk4' where the tethers' axial waves ring (it damps them unseen).")
def _rk4_ringing(v):
    why = ringing(v)
    if v["solver"]["method"] == "rk4" and why:
        return (f"solver.method = 'rk4' with {why}; RK4 damps undamped waves it steps over "
                "(|R(iy)| < 1) and its error estimate does not see it (94 % of the root tension's "
                "spread lost by hour 5 on a 10 m sail from unstretched tethers): use 'auto' or 'dopri8'")
    return None


@_warning("environment.wind_file", "environment.wind_model", doc="A wind file that is not read.")
def _wind_file_unused(v):
    env = v["environment"]
    if env["wind_file"] is not None and env["wind_model"] != "series":
        return (f"environment.wind_file is set but environment.wind_model = {env['wind_model']!r}: "
                "the file is not read")
    return None


@_warning("environment.wind_sample_interval", "environment.wind_correlation_time",
          doc="A synthetic wind sampled coarser than a quarter of its correlation time.")
def _wind_sampling(v):
    env = v["environment"]
    if env["wind_model"] == "synthetic" and env["wind_sample_interval"] > 0.25 * env["wind_correlation_time"]:
        return (f"environment.wind_sample_interval = {env['wind_sample_interval']:g} s is more than a quarter "
                f"of environment.wind_correlation_time = {env['wind_correlation_time']:g} s: the interpolated "
                "series is smoother than its stated model")
    return None


@_warning("voltage_control.mode", "voltage_control.margin", doc="Voltage control with a zero margin.")
def _no_voltage_margin(v):
    vc = v["voltage_control"]
    if vc["mode"] != "constant" and vc["margin"] == 0:
        return f"voltage_control.mode = {vc['mode']!r} with voltage_control.margin = 0: the voltages are not modulated"
    return None


@_warning("output.checkpoint_interval", "output.duration", doc="A checkpoint interval longer than the run.")
def _checkpoint_never(v):
    out = v["output"]
    if out["checkpoint_interval"] is not None and out["checkpoint_interval"] > out["duration"]:
        return (f"output.checkpoint_interval = {out['checkpoint_interval']:g} s is longer than "
                f"output.duration = {out['duration']:g} s: no checkpoint will be written")
    return None


SHORT_PIECE = 0.1
"""A cut leaving a piece of an element shorter than this share of it is warned about (its axial mode is
``1 / share`` times faster than the element's, and an explicit step shrinks as much)."""


@_warning("fault", "main_tether.length", "main_tether.elements",
          doc="A cut that leaves a piece shorter than a tenth of an element (a stiff piece that shortens an "
              "explicit step as much).")
def _short_piece(v):
    mt = v["main_tether"]
    for i, f in enumerate(v["fault"]):
        if f["kind"] != "cut":
            continue
        _, fraction = cut_place(f, mt["length"], mt["elements"])
        piece = min(fraction, 1.0 - fraction) if fraction < 1.0 else 1.0
        if piece < SHORT_PIECE:
            size = piece * mt["length"] / mt["elements"]
            return (f"fault.{i} cuts {size:.3g} m from a node: a piece that short is {1 / piece:.0f} times "
                    "stiffer than an element, and an explicit step shrinks as much (cut at the node, "
                    "fraction = 1, if its place does not matter)")
    return None


def warnings_of(v: Mapping[str, Mapping[str, Any]]) -> list[str]:
    """The message of every :data:`WARNINGS` entry that applies to resolved values ``v``, in order."""
    return [message for rule in WARNINGS if (message := rule.check(v))]
