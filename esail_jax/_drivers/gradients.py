"""Differentiable runs: a pure function from continuous parameters to observables.

The E-sail model splits into a static :class:`~esail_jax._model.system.Structure`
(counts, element numbers, switches) and traced
:class:`~esail_jax._model.system.Params` (every physical number and gain). This
module exposes that split as a pure function::

    f = es.observables_fn(cfg, wrt=["control.gain_hub", "attitude.sail_angle_deg"])
    obs = f(f.values0)                          # dict name -> (time, ...) arrays
    g = jax.grad(lambda v: f(v)["spin_rate"][-1])(f.values0)

``f`` is an :class:`ObservablesFn` (an ``equinox.Module``): its base
parameters, integrator controls and saved times are array leaves, its
structure and options static, so ``jax.jit``, ``jax.grad``, ``jax.vmap`` and
``jax.jacfwd`` all apply and one compilation serves every parameter value
(and every config with the same structure). ``values`` is a dict mapping
each ``wrt`` name to a float64 scalar.

**Names.** ``wrt`` takes dotted config keys (:data:`esail_jax.config.DIFFERENTIABLE_KEYS`) or
:class:`~esail_jax._model.system.Params` field names. A config key is mapped to the
parameters it sets, with the chain rule: ``attitude.sail_angle_deg`` (deg)
sets ``Params.sail_angle`` (rad), so its derivative is per degree;
``main_tether.length`` also moves the auxiliary chord ``2 (r + L) sin(pi/m)``
when ``aux_tether.length`` is unset; ``hub.height`` moves the spin plane of
configurations I and III (``-/+ H/2``) when ``attitude.spin_plane_offset``
is unset; ``attitude.spin_plane_offset`` is the offset in metres whichever
configuration the config names.

**Adjoint.** ``adjoint="checkpoint"`` (default) is diffrax's
``RecursiveCheckpointAdjoint`` for reverse mode (``jax.grad``,
``jax.jacrev``); it does not support ``jax.jvp``. ``adjoint="forward"`` is
``diffrax.ForwardMode`` for ``jax.jvp`` / ``jax.jacfwd`` (cheaper with few
parameters); ``"direct"`` supports both at a higher cost. The number of
checkpoints of the reverse mode is set by diffrax from ``solver.max_steps``:
``c = floor(sqrt(2 max_steps))`` (about 4470 for the default 1e7), allocated
up front, so the memory of a gradient is ``c`` times one solver state,
independent of the horizon; runs of up to ``c`` steps then store every step
(no recomputation) and longer ones recompute with the online binomial
scheme. Pass ``max_steps`` to trade memory for time.

**Switches.** Gradients are those of the discretised solution
(discretise-then-optimise). The hard tension switch ``max(eps, 0)`` and the
clipped saturation have kinks: derivatives exist almost everywhere but jump
when an element goes slack or a controller saturates; use
``solver.tension_model = "smooth"`` and ``control.saturation = "smooth"``
for gradients meant for optimisation (docs/gradients.md).

:func:`sensitivity` returns the Jacobian of chosen observables at chosen
times with respect to chosen parameters.
"""

from __future__ import annotations

import dataclasses
import math
import warnings
from collections.abc import Mapping, Sequence

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .. import config as config_mod
from .._runtime import precision
from ..config import Config, ConfigError
from .._solvers.integrate import ADJOINTS, Controls, Solution, SolverOptions
from .._model.model import Model, model_from_config
from .._io.variables import DIMS
from .simulate import solve
from .._model.system import Params, Structure

__all__ = [
    "ObservablesFn",
    "Sensitivity",
    "SlackCrossingWarning",
    "observables_fn",
    "parse_observable",
    "select",
    "sensitivity",
]


_PARAM_FIELDS = tuple(f.name for f in dataclasses.fields(Params))
_COMPONENTS = {"axis": "xyz", "axis_inertial": "xyz"}
_ADJOINTS = tuple(ADJOINTS)


class ObservablesFn(eqx.Module):
    """``values -> observables``: a pure, jit/grad/vmap/jacfwd-able run of one model.

    Call with a dict ``{name: scalar}`` over :attr:`names` (missing names keep
    their base value). Returns the dict of saved observables, each
    ``(len(ts), ...)`` (docs/model.md section 9, :data:`esail_jax._io.variables.DIMS`).
    """

    model: Model
    names: tuple[str, ...] = eqx.field(static=True)
    derivation: config_mod.Derivation | None = eqx.field(static=True)  # fields derived from others
    base: dict  # name -> float64 scalar, the config's values

    @property
    def structure(self) -> Structure:
        return self.model.structure

    @property
    def options(self) -> SolverOptions:
        return self.model.options

    @property
    def params(self) -> Params:
        return self.model.params

    @property
    def controls(self) -> Controls:
        return self.model.controls

    @property
    def ts(self) -> jax.Array:
        return self.model.ts

    @property
    def values0(self) -> dict:
        """The base values of :attr:`names` (a fresh dict of float64 scalars)."""
        return dict(self.base)

    def params_for(self, values: Mapping[str, jax.Array]) -> Params:
        """The :class:`Params` with ``values`` applied (chain rule of derived parameters)."""
        unknown = set(values) - set(self.names)
        if unknown:
            raise KeyError(f"not a parameter of this function: {', '.join(sorted(unknown))}")
        updates = {}
        for name in self.names:
            if name in values:
                field, factor = config_mod.DIFFERENTIABLE_KEYS.get(name, (name, 1.0))
                v = jnp.asarray(values[name], jnp.float64)
                updates[field] = v * factor if factor != 1.0 else v
        if not updates:
            return self.params
        if self.derivation is not None:
            current = {f: getattr(self.params, f) for f in _PARAM_FIELDS}
            derived = self.derivation.apply({**current, **updates}, changed=set(updates))
            updates.update({f: v for f, v in derived.items() if v is not current[f]})
        fields = list(updates)
        return eqx.tree_at(lambda q: [getattr(q, f) for f in fields], self.params, [updates[f] for f in fields])

    def solve(self, values: Mapping[str, jax.Array]) -> Solution:
        """The full :func:`esail_jax._drivers.simulate.solve` :class:`~esail_jax._solvers.integrate.Solution` for ``values``.

        Its ``crossings`` and ``first_crossing`` count the elements' slack/taut
        transitions (:func:`slack_message` says what they mean for a derivative).
        """
        model = eqx.tree_at(lambda m: m.params, self.model, self.params_for(values))
        return solve(model)

    def __call__(self, values: Mapping[str, jax.Array]) -> dict:
        return self.solve(values).observables


def observables_fn(
    model,
    options: SolverOptions | None = None,
    ts=None,
    wrt: Sequence[str] = (),
    *,
    params: Params | None = None,
    controls: Controls | None = None,
    adjoint: str = "checkpoint",
    duration: float | None = None,
    max_steps: int | None = None,
) -> ObservablesFn:
    """A pure function ``values -> observables`` of one model.

    Arguments:
        model: a :class:`~esail_jax.Config`, or a
            :class:`~esail_jax._model.system.Structure` (then ``params`` and
            ``controls`` give the rest, defaults ``Params()`` and a run of
            ``max(ts)`` s at the default config's first step and tolerances,
            ``Controls.defaults``, and ``wrt`` names Params fields).
        options: static :class:`SolverOptions` (default: the config's).
        ts: saved times (s); default the config's ``output`` grid.
        wrt: parameter names: dotted config keys (:data:`esail_jax.config.DIFFERENTIABLE_KEYS`,
            chain rule applied) or Params field names.
        adjoint: ``"checkpoint"`` (reverse mode), ``"forward"`` (jvp/jacfwd)
            or ``"direct"`` (both, slower); overrides ``options.adjoint``.
        duration: integrate to this time (s); default the config's
            ``output.duration``, or ``max(ts)`` when ``ts`` is given.
        max_steps: override ``solver.max_steps`` (sets the number of
            reverse-mode checkpoints, see the module docstring).

    Returns:
        An :class:`ObservablesFn`; ``f.values0`` holds the base values.

    Raises:
        ConfigError: an unknown or non-continuous parameter name, bad adjoint.
    """
    if adjoint not in _ADJOINTS:
        raise ConfigError(f"adjoint = {adjoint!r}: must be one of {', '.join(map(repr, _ADJOINTS))}")
    precision.require()
    names = config_mod.differentiable_keys(wrt, "wrt", fields=_PARAM_FIELDS)
    if isinstance(model, Config):
        cfg = model
        built = model_from_config(cfg)
        derivation = config_mod.Derivation.of(cfg)
        params = built.params if params is None else params
        controls = built.controls if controls is None else controls
        options = built.options if options is None else options
        structure = built.structure
        if ts is None:
            ts = built.ts
        elif duration is None:
            duration = float(np.max(np.asarray(ts)))
    elif isinstance(model, Structure):
        cfg, structure, derivation = None, model, None
        bad = [n for n in names if n not in _PARAM_FIELDS]
        if bad:
            raise ConfigError(f"wrt: with a Structure name Params fields, not config keys ({', '.join(bad)})")
        if ts is None:
            raise ConfigError("ts: give the saved times when the model is a Structure")
        params = Params() if params is None else params
        options = SolverOptions() if options is None else options
        if controls is None:
            end = float(np.max(np.asarray(ts))) if duration is None else duration
            controls = Controls.defaults(end)
    else:
        raise TypeError(f"model must be a Config or a Structure, got {type(model).__name__}")
    if duration is not None:
        controls = eqx.tree_at(lambda c: c.duration, controls, jnp.asarray(duration, jnp.float64))
    options = dataclasses.replace(options, adjoint=adjoint, count_slack=True)
    if max_steps is not None:
        options = dataclasses.replace(options, max_steps=int(max_steps))
    base = {}
    for name in names:
        field, factor = config_mod.DIFFERENTIABLE_KEYS.get(name, (name, 1.0))
        value = getattr(params, field) / factor
        if cfg is not None and name in config_mod.DIFFERENTIABLE_KEYS and cfg[name] is not None:
            value = float(cfg[name])
        base[name] = jnp.asarray(value, jnp.float64)
    model = Model(structure=structure, options=options, params=params, controls=controls,
                  ts=jnp.asarray(ts, jnp.float64))
    return ObservablesFn(model=model, names=names, derivation=derivation, base=base)


# --------------------------------------------------------------------------
# Observable selection


def parse_observable(text: str) -> tuple[str, int | None]:
    """``"hub_omega_b.y"`` -> ``("hub_omega_b", 1)``; ``"spin_rate"`` -> ``("spin_rate", None)``.

    Components: ``x``/``y``/``z`` for axis dimensions, an integer (0-based)
    for the tether, aux and residual dimensions. Raises ConfigError.
    """
    name, dot, comp = text.strip().partition(".")
    if name not in DIMS:
        hint = config_mod.suggest(name, DIMS)
        raise ConfigError(f"unknown observable '{name}'{hint}")
    dims = DIMS[name]
    if not dot:
        if dims:
            raise ConfigError(
                f"observable '{name}' has dimension {dims[0]}: name a component, e.g. "
                f"'{name}.{_COMPONENTS.get(dims[0], '0')[0]}'"
            )
        return name, None
    if not dims:
        raise ConfigError(f"observable '{name}' is a scalar: it has no component '{comp}'")
    if len(dims) > 1:
        raise ConfigError(f"observable '{name}' has dimensions {dims}: only one-dimensional observables take a component")
    letters = _COMPONENTS.get(dims[0])
    if letters is not None:
        if comp not in letters:
            raise ConfigError(f"observable '{name}': component '{comp}' must be one of x, y, z")
        return name, letters.index(comp)
    try:
        index = int(comp)
    except ValueError:
        raise ConfigError(f"observable '{name}': component '{comp}' must be an integer index ({dims[0]})") from None
    if index < 0:
        raise ConfigError(f"observable '{name}': component {index} must be >= 0")
    return name, index


def select(obs: Mapping[str, jax.Array], name: str, index: int | None) -> jax.Array:
    """The time series (time,) of one observable component."""
    x = obs[name]
    return x if index is None else x[:, index]


# --------------------------------------------------------------------------
# Sensitivity


class SlackCrossingWarning(UserWarning):
    """A derivative was taken through a run in which tether elements went slack or taut."""


def slack_message(crossings: int, first: float, smooth_tension: bool = False) -> str | None:
    """What a user should know about a derivative through ``crossings`` slack/taut transitions, or None.

    With the hard tension switch ``max(eps, 0)`` the vector field has a kink
    where an element goes slack or taut: the derivative of the discrete
    solution exists between transitions but misses the jump of the
    sensitivities at each one, and can be off by tens of per cent
    (docs/gradients.md). The smooth ramp has no kink: no message.
    """
    if crossings <= 0 or smooth_tension:
        return None
    return (
        f"the differentiated run crosses {crossings} slack/taut transitions of tether elements "
        f"(the first by t = {first:.6g} s); derivatives through the hard tension switch miss the jump at "
        "each one and may be far off. Start from initial.state = \"equilibrium\", set "
        "solver.tension_model = \"smooth\", or end the horizon before the first transition"
    )


def warn_slack(structure: Structure, crossings, first, stacklevel: int = 3) -> None:
    """Issue a :class:`SlackCrossingWarning` when :func:`slack_message` has something to say."""
    message = slack_message(int(crossings), float(first), structure.smooth_tension)
    if message is not None:
        warnings.warn(message, SlackCrossingWarning, stacklevel=stacklevel)


@dataclasses.dataclass(frozen=True)
class Sensitivity:
    """Jacobian of observables at times with respect to parameters.

    ``jacobian[i, j, k] = d of[i](at[j]) / d wrt[k]`` (units of the
    observable per unit of the parameter as the config states it, e.g. per
    degree for ``attitude.sail_angle_deg``); ``value[i, j]`` the observable,
    ``params[k]`` the parameter's value. ``slack_crossings``: how many times
    an element went slack or taut between accepted steps of the run;
    ``first_slack_crossing`` (s): the end of the first step where one did
    (``None`` if none). A non-zero count with the hard tension switch makes
    the derivatives unreliable (:func:`slack_message`).
    """

    of: tuple[str, ...]
    at: tuple[float, ...]
    wrt: tuple[str, ...]
    jacobian: np.ndarray
    value: np.ndarray
    params: np.ndarray
    slack_crossings: int = 0
    first_slack_crossing: float | None = None

    def normalized(self) -> np.ndarray:
        """``d ln obs / d ln p = (p / obs) d obs / d p`` (NaN where obs is 0)."""
        with np.errstate(divide="ignore", invalid="ignore"):
            return self.jacobian * self.params[None, None, :] / self.value[:, :, None]

    def to_dict(self) -> dict:
        """``{"of@t": {"section.key": value}}``; for one observable at one time ``{"section.key": value}``."""
        rows = {}
        for i, of in enumerate(self.of):
            for j, t in enumerate(self.at):
                rows[f"{of}@{t:g}"] = {w: float(self.jacobian[i, j, k]) for k, w in enumerate(self.wrt)}
        if len(rows) == 1:
            return next(iter(rows.values()))
        return rows


def _checked_times(at) -> tuple[float, ...]:
    times = (at,) if isinstance(at, (int, float)) else tuple(at)
    if not times:
        raise ConfigError("at: give at least one time")
    out = []
    for t in times:
        if isinstance(t, bool) or not isinstance(t, (int, float, np.floating, np.integer)) or not math.isfinite(t):
            raise ConfigError(f"at = {t!r}: must be a finite number of seconds")
        if t < 0:
            raise ConfigError(f"at = {t!r}: must be >= 0 s")
        out.append(float(t))
    return tuple(out)


def _readout_fn(f: ObservablesFn, selected, index):
    """``values -> (readout, (readout, crossings))``: the selected observables (n_of, n_at) twice, for ``has_aux``."""

    def readout(values):
        sol = f.solve(values)
        rows = jnp.stack([select(sol.observables, name, comp)[index] for name, comp in selected])
        return rows, (rows, (sol.crossings, sol.first_crossing))

    return readout


@eqx.filter_jit
def _jac_reverse(f, selected, index, values):
    jac, (value, crossings) = jax.jacrev(_readout_fn(f, selected, index), has_aux=True)(values)
    return value, crossings, jac


@eqx.filter_jit
def _jac_forward(f, selected, index, values):
    jac, (value, crossings) = jax.jacfwd(_readout_fn(f, selected, index), has_aux=True)(values)
    return value, crossings, jac


def sensitivity(
    cfg: Config,
    of: Sequence[str] | str,
    at: Sequence[float] | float,
    wrt: Sequence[str] | str,
    *,
    mode: str = "reverse",
    max_steps: int | None = None,
) -> Sensitivity:
    """The Jacobian of observables at chosen times with respect to chosen parameters.

    Arguments:
        cfg: the run (its ``output.duration`` is replaced by ``max(at)`` and
            its save grid by the times ``at``).
        of: observable names, ``name`` or ``name.component`` (``x``/``y``/``z``
            or a 0-based tether index), e.g. ``"hub_omega_b.y"``.
        at: times (s).
        wrt: dotted config keys (:data:`esail_jax.config.DIFFERENTIABLE_KEYS`) or Params fields.
        mode: ``"reverse"`` (checkpointed adjoint, one backward pass per
            observable and time) or ``"forward"`` (one tangent per parameter).

    Returns:
        A :class:`Sensitivity`. When the run crosses slack/taut transitions
        with the hard tension switch, a :class:`SlackCrossingWarning` says so
        (its count and first time are in the result).

    Raises:
        ConfigError: bad names, times or mode (before any compilation).
    """
    if mode not in ("reverse", "forward"):
        raise ConfigError(f"mode = {mode!r}: must be 'reverse' or 'forward'")
    of = (of,) if isinstance(of, str) else tuple(of)
    if not of:
        raise ConfigError("of: name at least one observable")
    selected = tuple(parse_observable(o) for o in of)
    times = _checked_times(at)
    names = config_mod.differentiable_keys(wrt, "wrt", fields=_PARAM_FIELDS)
    for (name, comp), text in zip(selected, of):
        dims = DIMS[name]
        if comp is not None and dims[0] in ("tether",) and comp >= cfg.main_tether.count:
            raise ConfigError(f"observable '{text}': tether index must be < main_tether.count = {cfg.main_tether.count}")
    grid = np.unique(np.asarray((0.0,) + times))
    index = jnp.asarray([int(np.searchsorted(grid, t)) for t in times])
    duration = float(grid[-1]) if grid[-1] > 0 else 1e-9
    f = observables_fn(
        cfg, ts=grid, wrt=names, duration=duration,
        adjoint="checkpoint" if mode == "reverse" else "forward", max_steps=max_steps,
    )
    values = f.values0
    run = _jac_reverse if mode == "reverse" else _jac_forward
    value, (count, first), jac = run(f, selected, index, values)
    jacobian = np.stack([np.asarray(jac[n]) for n in names], axis=-1)
    warn_slack(f.structure, count, first)
    return Sensitivity(
        of=tuple(of), at=times, wrt=names, jacobian=jacobian, value=np.asarray(value),
        params=np.asarray([float(values[n]) for n in names]),
        slack_crossings=int(count), first_slack_crossing=float(first) if int(count) > 0 else None,
    )
