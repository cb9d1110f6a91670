"""What a config means for the model and the integrator: the parameter table, derived fields, the method.

The parameter table (:data:`PARAM_KEYS`, :data:`DIFFERENTIABLE_KEYS`,
:data:`STRUCTURAL_KEYS`) follows from the schema's declarations; a
:class:`Derivation` recomputes the fields a config leaves derived;
:func:`solver_choice` resolves ``solver.method = "auto"`` and unset
tolerances; :func:`differentiable_keys` is the one check of the keys a
gradient or a tuning names.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any, NamedTuple

from .container import Config
from .rules import cut_place, ringing
from .schema import FAULT_SWEEPABLE, ConfigError, iter_keys
from .values import fault_name, split_dotted, suggest

TOLERANCE = 5e-8
"""``solver.rtol`` and ``solver.atol`` when unset, where the tethers' axial waves do not ring and the hub's
torque does not drive them: the loosest on a half-decade grid at which every such case of the accuracy
matrix holds the accuracy contract at least 2x inside (docs/accuracy.md)."""

HUB_CONTROL_TOLERANCE = 1e-8
"""``solver.rtol`` and ``solver.atol`` when unset under hub-torque control (``control.mode = 'hub'``), where the
tethers do not ring: the short hub-control sails part from any reference at a chaos horizon, and a looser
tolerance would part from it before (docs/accuracy.md)."""

RINGING_TOLERANCE = 1e-11
"""``solver.rtol`` and ``solver.atol`` when unset, where they ring (:func:`~.rules.ringing`): the undamped
waves keep what the integrator damps at every step and drift in phase, so they need a tighter tolerance
(docs/model.md section 4 has the measurements behind the value)."""


class SolverChoice(NamedTuple):
    """The method and tolerances a run integrates with, and why (a phrase for the summary and ``esail check``)."""

    method: str
    rtol: float
    atol: float
    reason: str


def solver_choice(cfg: Config) -> SolverChoice:
    """What ``solver.method = "auto"`` and unset tolerances mean for ``cfg`` (docs/model.md section 4).

    Method: ``solver.method`` itself unless ``"auto"``; then ``"dopri8"``
    where the main tethers' axial waves ring (:func:`~.rules.ringing`: RK4 damps
    undamped oscillations it steps over, ``|R(iy)| < 1``, unseen by its
    error estimate) or where the hub torque drives them (``control.mode =
    'hub'``: RK4 took 2.5-5x Dopri8's steps on the paper's four hub-control
    cases), else ``"rk4"`` (from the spinning equilibrium the axial waves
    are not excited, and RK4 at its stability limit is the fastest at the
    same accuracy). Tolerances: as given, else :data:`RINGING_TOLERANCE`
    where the waves ring, :data:`HUB_CONTROL_TOLERANCE` under hub-torque
    control and :data:`TOLERANCE` elsewhere. Only structural
    keys decide, so every member of a sweep integrates alike.
    """
    why_ringing = ringing(cfg.sections())
    method = cfg.solver.method
    if method != "auto":
        why = "as set by solver.method"
    elif why_ringing:
        method, why = "dopri8", f"chosen by 'auto': {why_ringing}, which RK4 would damp"
    elif cfg.control.mode == "hub":
        method, why = "dopri8", "chosen by 'auto': control.mode = 'hub' drives modes that RK4 resolves with 2.5-5x Dopri8's steps"
    else:
        method, why = "rk4", ("chosen by 'auto': from the spinning equilibrium the tethers' axial waves are not "
                              "excited, and RK4 at its stability limit is the fastest method at the same accuracy")
    if why_ringing:
        unset, where = RINGING_TOLERANCE, " where the axial waves ring"
    elif cfg.control.mode == "hub":
        unset, where = HUB_CONTROL_TOLERANCE, " under hub-torque control"
    else:
        unset, where = TOLERANCE, ""
    rtol = unset if cfg.solver.rtol is None else cfg.solver.rtol
    atol = unset if cfg.solver.atol is None else cfg.solver.atol
    if (cfg.solver.rtol is None or cfg.solver.atol is None) and cfg.solver.adaptive:
        why += f"; tolerances unset: {unset:g}{where}"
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
    values.update(fault_values(cfg))
    return Derivation.of(cfg).apply(values)


def fault_values(cfg: Config) -> dict[str, tuple[float, ...]]:
    """The Params fields of the faults, one entry per ``[[fault]]`` in order (SI).

    ``fault_time`` s; ``fault_tether``; ``fault_element`` and ``fault_fraction``
    where a cut severs its tether (:func:`~.rules.cut_place`; 0 and 1 for
    the other kinds); ``fault_value`` a stuck thruster's force (N) or a lost
    voltage (V); ``fault_given`` 1 where that value is given, 0 where a stuck
    thruster keeps its control force at the fault's time.
    """
    mt, rows = cfg.main_tether, []
    for f in cfg.fault:
        element, fraction = cut_place(f, mt.length, mt.elements) if f.kind == "cut" else (0, 1.0)
        value = {"stuck_thruster": f.force, "voltage_loss": f.voltage}.get(f.kind)
        rows.append((f.time, f.tether, element, fraction, 0.0 if value is None else value,
                     0.0 if value is None else 1.0))
    return {name: tuple(float(r[i]) for r in rows) for i, name in enumerate(FAULT_FIELDS)}


FAULT_FIELDS = ("fault_time", "fault_tether", "fault_element", "fault_fraction", "fault_value", "fault_given")
"""The Params fields of the faults (:func:`fault_values`), each one entry per ``[[fault]]``."""


def describe_faults(cfg: Config) -> list[str]:
    """One sentence per ``[[fault]]``: what fails, where and when (for ``esail check`` and a run's attrs)."""
    mt, out = cfg.main_tether, []
    for i, f in enumerate(cfg.fault):
        when = f"at t = {f.time:g} s"
        if f.kind == "cut":
            element, fraction = cut_place(f, mt.length, mt.elements)
            where = "its outer node" if fraction == 1.0 else f"fraction {fraction:.6g} of it"
            distance = (element + fraction) * mt.length / mt.elements
            rest = ("stays joined to the aux ring" if cfg.aux_tether.enabled else "is free (no aux ring)")
            text = (f"main tether {f.tether} cut {distance:g} m from its anchor (element {element}, {where}) {when}; "
                    f"the outer part, with its remote unit, loses the voltage and {rest}")
        elif f.kind == "stuck_thruster":
            force = "its control force at that time" if f.force is None else f"{f.force:g} N"
            text = f"remote unit {f.tether}'s thruster stuck at {force} {when}"
        else:
            text = f"main tether {f.tether}'s voltage set to {f.voltage:g} V {when}"
        out.append(f"fault {i}: {text}")
    return out


def spin_plane_offset(cfg: Config) -> float:
    """Spin-plane position along Xb from the hub centre (m).

    ``attitude.spin_plane_offset`` if set, else by configuration:
    I: -height/2, II: 0, III: +height/2.
    """
    return param_values(cfg)["spin_plane_offset"]


def aux_length(cfg: Config) -> float:
    """Unstretched auxiliary tether length (m): given, or the chord 2 (r + L) sin(pi/m)."""
    return param_values(cfg)["aux_length"]


# --------------------------------------------------------------------------
# The keys a gradient, a tuning or a sweep may name


def differentiable_keys(names, role: str, *, fields: Sequence[str] = (),
                        noun: str = "continuous parameter") -> tuple[str, ...]:
    """``names`` (one name or a sequence) checked as parameters a derivative is taken with respect to.

    Each must be a key of :data:`DIFFERENTIABLE_KEYS` or one of ``fields``
    (``Params`` field names, where the caller accepts them). The
    ConfigError starts with ``role`` (the argument or option that named
    them) and says what is allowed: the nearest name for a typo, the
    differentiable keys for a valid key that is not one (``noun`` says
    what it is not), a name given twice.
    """
    names = (names,) if isinstance(names, str) else tuple(names)
    if not names:
        raise ConfigError(f"{role}: name at least one parameter")
    for name in names:
        if name in DIFFERENTIABLE_KEYS or name in fields:
            continue
        if "." in name:
            try:
                split_dotted(name)
            except ConfigError as err:
                raise ConfigError(f"{role}: {err}") from None
            raise ConfigError(f"{role}: '{name}' is not a {noun}; differentiable keys are "
                              + ", ".join(DIFFERENTIABLE_KEYS))
        hint = suggest(name, [*DIFFERENTIABLE_KEYS, *fields])
        raise ConfigError(f"{role}: unknown parameter '{name}'{hint}")
    if len(set(names)) != len(names):
        raise ConfigError(f"{role}: a parameter is named twice in {', '.join(names)}")
    return names


SHARED_STEP_KEYS: frozenset[str] = frozenset({"solver.rtol", "solver.atol", "solver.dt0"})
"""Keys the members of a shared-step sweep block cannot differ in: they share one step-size controller."""


def varied_key(key: str, *, shared_step: bool) -> str:
    """``key`` checked as one a sweep may vary: a known, non-structural key (and not a step-control key
    when the members share their steps). ConfigError otherwise, naming the key and why."""
    try:
        fault = fault_name(key)
        if fault is None:
            split_dotted(key)
    except ConfigError as err:
        raise ConfigError(f"sweep key: {err}") from None
    if fault is not None:
        if fault[1] not in FAULT_SWEEPABLE:
            raise ConfigError(f"sweep key {key} is structural (a fault's kind selects compiled code): run one "
                              "sweep per kind")
        if shared_step:
            raise ConfigError(f"sweep key {key}: a fault splits each member's run at its own time, which the "
                              "members of a mode='shared' block cannot share; vary it with mode='independent'")
        return key
    if key in STRUCTURAL_KEYS:
        raise ConfigError(
            f"sweep key {key} is structural (it changes array shapes, the compiled code or the saved "
            "times), so it cannot vary within one compiled sweep: run one sweep per value"
        )
    if shared_step and key in SHARED_STEP_KEYS:
        raise ConfigError(
            f"sweep key {key}: the members of a mode='shared' block share one step-size controller; "
            "vary it with mode='independent'"
        )
    return key
