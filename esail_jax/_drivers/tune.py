"""Gradient-based tuning of continuous parameters with optax.

``es.tune(cfg, params=[...], objective=..., optimizer="adam"|"lbfgs")``
differentiates an objective of a run's observables through the whole
simulation (:mod:`esail_jax._drivers.gradients`, checkpointed reverse mode) and takes
``steps`` optimizer steps; each step (objective, gradient and optimizer
update, line search included for L-BFGS) is ONE jitted call, compiled once.

Parameters are optimised in scaled coordinates ``x`` (0 at the start):
a key whose value must be positive and starts positive (gains, moduli,
densities, lengths, masses) is ``v0 exp(x)`` -- it stays positive and the
learning rate is a relative step; such a key with an upper bound too
(``voltage_control.margin``, the wind's ``sigma``s) is the logistic
``lo + (hi - lo) sigmoid(x + logit((v0 - lo) / (hi - lo)))``, which stays
inside its range; any other key is ``v0 + s x`` with
``s = |v0|``, or 1 in the key's units when ``v0 = 0``
(``attitude.spin_plane_offset``: the hub height).

Built-in objectives (:data:`OBJECTIVES`), each ``f(obs, ts, params) -> scalar``:

* ``"spin_rate"``: ``1/(T g0^2) int (e_t^2 + e_c^2)/2 dt + w_u/T int u^2 dt``
  with ``e_t = w_t - w_des`` (sail), ``e_c = w_c - w_des`` (hub),
  ``g0 = w_des - w_t(0)`` the initial gap, and the normalised control effort
  ``u^2 = (tau_c/tau_max)^2 + mean_i (F_i/F_max)^2``, weight
  ``effort_weight`` (default 0.05). Time integrals by the trapezoid rule
  over the saved times.
* ``"nutation"``: RMS of the transverse hub rates, ``sqrt(1/T int (w_by^2 +
  w_bz^2) dt)`` in mrad/s (tunes ``control.gain_nutation``).
* ``"sail_angle"``: RMS sail-angle error in degrees, ``sqrt(1/T int (alpha -
  alpha_c)^2 dt)`` with ``alpha_c`` = ``voltage_control.sail_angle_deg``
  (tunes the voltage law's gain and margin).

A custom objective is any callable with that signature (``params`` is the
:class:`~esail_jax._model.system.Params` of the run).
"""

from __future__ import annotations

import csv
import dataclasses
import functools
import inspect
import math
from collections.abc import Callable, Sequence
from pathlib import Path

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optax

from .. import config as config_mod
from ..config import Config, ConfigError
from .._io.files import write_text_atomically
from .gradients import observables_fn, warn_slack
from .._model.model import model_from_config
from .._runtime.signals import Watch, signals_caught, stop_requested

__all__ = ["OBJECTIVES", "TuneResult", "nutation", "sail_angle_tracking", "spin_rate_tracking", "tune"]


def _integral(y, ts):
    """Trapezoid rule of ``y`` (time,) over ``ts``."""
    return jnp.sum(0.5 * (y[1:] + y[:-1]) * (ts[1:] - ts[:-1]))


def spin_rate_tracking(obs, ts, params, *, effort_weight=0.05):
    """Time-integrated squared spin-rate error (normalised) plus a control-effort penalty."""
    span = ts[-1] - ts[0]
    w_des = params.desired_spin_rate
    gap0 = jax.lax.stop_gradient(w_des - obs["spin_rate"][0])
    gap0 = jnp.where(jnp.abs(gap0) > 0, gap0, 1.0)
    err = 0.5 * ((obs["spin_rate"] - w_des) ** 2 + (obs["hub_spin_rate"] - w_des) ** 2)
    effort = (obs["control_torque"] / params.max_torque) ** 2 + jnp.mean(
        (obs["control_force"] / params.max_force) ** 2, axis=1
    )
    return _integral(err, ts) / (span * gap0**2) + effort_weight * _integral(effort, ts) / span


def nutation(obs, ts, params):
    """RMS of the transverse hub angular rates ``w_by``, ``w_bz`` (mrad/s)."""
    span = ts[-1] - ts[0]
    w = obs["hub_omega_b"]
    return 1e3 * jnp.sqrt(_integral(w[:, 1] ** 2 + w[:, 2] ** 2, ts) / span)


def sail_angle_tracking(obs, ts, params):
    """RMS error (deg) of the sail angle against the commanded one over the run."""
    span = ts[-1] - ts[0]
    err = jnp.degrees(obs["sail_angle"] - params.commanded_sail_angle)
    return jnp.sqrt(_integral(err**2, ts) / span)


OBJECTIVES: dict[str, Callable] = {"spin_rate": spin_rate_tracking, "nutation": nutation,
                                   "sail_angle": sail_angle_tracking}


@dataclasses.dataclass(frozen=True)
class TuneResult:
    """What :func:`tune` found.

    ``config``: the tuned Config, at the iterate with the lowest finite loss;
    ``params``: its values by key; ``history``: loss at each iterate
    (``steps + 1`` entries: the start and after every step; fewer when the
    run stopped early); ``values``: the iterates (one row per loss, one
    column per key); ``keys``, ``objective``, ``optimizer``;
    ``interrupted``: the signal that stopped the tuning (``None``: it ran to the end);
    ``slack_crossings``, ``first_slack_crossing``: per iterate, how many
    times an element went slack or taut in its run and when first (s;
    ``inf``: never). With the hard tension switch a non-zero count makes that
    iterate's gradient unreliable, and :func:`tune` warns
    (:class:`~esail_jax._drivers.gradients.SlackCrossingWarning`).
    """

    config: Config
    keys: tuple[str, ...]
    params: dict
    history: np.ndarray
    values: np.ndarray
    objective: str
    optimizer: str
    slack_crossings: np.ndarray
    first_slack_crossing: np.ndarray
    interrupted: str | None = None

    @property
    def best_params(self) -> dict:
        """The iterate with the lowest finite loss (Adam with a constant rate may end past it): ``params``."""
        return dict(zip(self.keys, (float(v) for v in self.values[_best(self.history)])))

    @property
    def best_loss(self) -> float:
        return float(self.history[_best(self.history)])

    @property
    def initial_loss(self) -> float:
        return float(self.history[0])

    @property
    def final_loss(self) -> float:
        return float(self.history[-1])

    def write(self, toml_path, history_path=None) -> tuple[Path, Path]:
        """Write the tuned config as TOML and the loss history as CSV (atomically).

        ``history_path`` defaults to ``TUNED.history.csv`` beside the TOML.
        """
        toml_path = Path(toml_path)
        history_path = Path(history_path) if history_path else toml_path.with_suffix(".history.csv")
        header = (
            f"# tuned by esail_jax (es.tune): objective {self.objective}, optimizer {self.optimizer}, "
            f"{len(self.history) - 1} steps, loss {self.initial_loss:.6g} -> best {self.best_loss:.6g}"
            f"{f', interrupted by {self.interrupted}' if self.interrupted else ''}\n"
        )
        write_text_atomically(toml_path, header + self.config.to_toml())
        rows = [["step", "loss", "slack_crossings", "first_slack_crossing", *self.keys]]
        for i, (loss, count, first, vals) in enumerate(
                zip(self.history, self.slack_crossings, self.first_slack_crossing, self.values)):
            rows.append([str(i), repr(float(loss)), str(int(count)), repr(float(first)),
                         *(repr(float(v)) for v in vals)])
        write_text_atomically(history_path, "".join(",".join(r) + "\n" for r in rows))
        return toml_path, history_path


def _best(history) -> int:
    """Index of the lowest finite loss (0 when none is finite: the start)."""
    losses = np.where(np.isfinite(history), history, np.inf)
    return int(np.argmin(losses)) if np.isfinite(losses).any() else 0


def read_history(path) -> dict[str, np.ndarray]:
    """A loss history CSV as ``{column: array}``."""
    with open(path, newline="", encoding="utf-8") as fh:
        rows = list(csv.reader(fh))
    return {name: np.array([float(r[i]) for r in rows[1:]]) for i, name in enumerate(rows[0])}


def _scales(cfg: Config, keys: Sequence[str], base: dict) -> tuple[tuple[str, float, float, float], ...]:
    """Per key: (parametrisation ``"log"``, ``"bounded"`` or ``"linear"``, scale, lo, hi), in the key's units."""
    out = []
    for key in keys:
        v0 = float(base[key])
        section, name = key.split(".")
        spec = config_mod.SCHEMA[section][name]
        positive = spec.lo is not None and spec.lo >= 0.0
        if positive and v0 > 0 and spec.hi is not None and v0 < spec.hi:
            out.append(("bounded", 1.0, spec.lo, spec.hi))
        elif positive and v0 > 0:
            out.append(("log", 1.0, 0.0, 0.0))
        elif key == "attitude.spin_plane_offset" and v0 == 0:
            out.append(("linear", float(cfg.hub.height), 0.0, 0.0))
        else:
            out.append(("linear", abs(v0) if v0 != 0 else 1.0, 0.0, 0.0))
    return tuple(out)


class _Problem(eqx.Module):
    """The loss of scaled coordinates ``x`` (a dict key -> scalar)."""

    f: eqx.Module
    base: dict
    scales: tuple = eqx.field(static=True)
    objective: Callable = eqx.field(static=True)

    def values(self, x):
        out = {}
        for (key, v0), (kind, scale, lo, hi) in zip(self.base.items(), self.scales):
            if kind == "log":
                out[key] = v0 * jnp.exp(x[key])
            elif kind == "bounded":  # a logistic through v0 at x = 0, inside (lo, hi)
                offset = jnp.log((v0 - lo) / (hi - v0))
                out[key] = lo + (hi - lo) * jax.nn.sigmoid(x[key] + offset)
            else:
                out[key] = v0 + scale * x[key]
        return out

    def with_crossings(self, x):
        """``(loss, (crossings, first crossing))``: the loss and the run's slack/taut transitions."""
        values = self.values(x)
        sol = self.f.solve(values)
        obs, result = sol.observables, sol.result
        loss = self.objective(obs, self.f.ts, self.f.params_for(values))
        return jnp.where(result == diffrax.RESULTS.successful, loss, jnp.nan), (sol.crossings, sol.first_crossing)

    def __call__(self, x):
        return self.with_crossings(x)[0]


@eqx.filter_jit
def _adam_like_step(problem, opt, x, state):
    (loss, crossings), grad = jax.value_and_grad(problem.with_crossings, has_aux=True)(x)
    updates, state = opt.update(grad, state, x)
    return optax.apply_updates(x, updates), state, loss, crossings


@eqx.filter_jit
def _lbfgs_step(problem, opt, x, state):
    loss, grad = optax.value_and_grad_from_state(problem)(x, state=state)
    crossings = problem.with_crossings(x)[1]  # one more primal solve: optax's line search keeps no aux
    updates, state = opt.update(grad, state, x, value=loss, grad=grad, value_fn=problem)
    return optax.apply_updates(x, updates), state, loss, crossings


@functools.lru_cache(maxsize=None)
def _optimizer(name: str, learning_rate: float):
    """One optax transformation per (name, rate): repeated tunes reuse the compiled step."""
    if name == "lbfgs":
        return optax.lbfgs()
    return (optax.adam if name == "adam" else optax.sgd)(learning_rate)


@functools.lru_cache(maxsize=None)
def _objective(name: str, kwargs: tuple):
    fn = OBJECTIVES[name]
    return functools.partial(fn, **dict(kwargs)) if kwargs else fn


def tune(
    cfg: Config,
    params: Sequence[str],
    objective: str | Callable = "spin_rate",
    optimizer: str = "adam",
    steps: int = 20,
    learning_rate: float = 0.05,
    *,
    objective_kwargs: dict | None = None,
    max_steps: int | None = None,
    callback: Callable[[int, float, dict], None] | None = None,
    handle_signals: bool = False,
) -> TuneResult:
    """Tune continuous config keys to minimise an objective of a run.

    Arguments:
        cfg: the run to tune (its ``output`` grid is the objective's time grid;
            use the smooth tension/saturation variants for clean gradients).
        params: dotted config keys to tune (see
            :data:`esail_jax.config.DIFFERENTIABLE_KEYS`).
        objective: a name in :data:`OBJECTIVES` or ``f(obs, ts, params) -> scalar``.
        optimizer: ``"adam"``, ``"sgd"`` or ``"lbfgs"`` (zoom line search;
            ``learning_rate`` unused).
        steps: optimizer steps.
        learning_rate: step in the scaled coordinates (a relative change for
            log-parametrised keys).
        objective_kwargs: extra keyword arguments of a built-in objective
            (e.g. ``{"effort_weight": 0.1}``).
        max_steps: solver step bound (sets the reverse-mode checkpoints).
        callback: called as ``callback(step, loss, values)`` after each step.
        handle_signals: turn SIGINT/SIGTERM into a clean stop: the running
            gradient solve ends within 128 steps, its iterate is dropped, and
            the result holds the iterates completed so far (``interrupted``
            names the signal).

    Returns:
        A :class:`TuneResult` (tuned Config, loss history, iterates).

    Raises:
        ConfigError: unknown keys, objective or optimizer, bad step count or
        learning rate (before any compilation).
    """
    if isinstance(params, str):
        params = [p.strip() for p in params.split(",") if p.strip()]
    keys = config_mod.differentiable_keys(params, "params", noun="tunable continuous parameter")
    if isinstance(objective, str):
        if objective not in OBJECTIVES:
            hint = config_mod.suggest(objective, OBJECTIVES)
            raise ConfigError(f"objective '{objective}' is unknown{hint}; built-in objectives: {', '.join(OBJECTIVES)}")
        taken = [p.name for p in inspect.signature(OBJECTIVES[objective]).parameters.values()
                 if p.kind is p.KEYWORD_ONLY]
        unknown = [k for k in (objective_kwargs or {}) if k not in taken]
        if unknown:
            raise ConfigError(f"objective_kwargs: {', '.join(unknown)} is not an option of objective '{objective}' "
                              f"(its options: {', '.join(taken) or 'none'})")
        name = objective
        fn = _objective(objective, tuple(sorted((objective_kwargs or {}).items())))
    elif callable(objective):
        name, fn = getattr(objective, "__name__", "custom"), objective
    else:
        raise ConfigError(f"objective must be a name or a callable, got {type(objective).__name__}")
    if optimizer not in ("adam", "sgd", "lbfgs"):
        hint = config_mod.suggest(optimizer, ("adam", "sgd", "lbfgs"))
        raise ConfigError(f"optimizer '{optimizer}' is unknown{hint}; use adam, sgd or lbfgs")
    if isinstance(steps, bool) or not isinstance(steps, int) or steps < 1:
        raise ConfigError(f"steps = {steps!r}: must be an integer >= 1")
    if not (isinstance(learning_rate, (int, float)) and math.isfinite(learning_rate) and learning_rate > 0):
        raise ConfigError(f"learning_rate = {learning_rate!r}: must be a finite number > 0")

    # Always watched, so that the API and the CLI (which handles signals) share one compile;
    # the watch costs one host call per WATCH_EVERY solver steps.
    options = dataclasses.replace(model_from_config(cfg).options, interruptible=True)
    f = observables_fn(cfg, wrt=keys, adjoint="checkpoint", max_steps=max_steps, options=options)
    problem = _Problem(f=f, base=f.values0, scales=_scales(cfg, keys, f.values0), objective=fn)
    x = {k: jnp.zeros((), jnp.float64) for k in keys}
    opt = _optimizer(optimizer, float(learning_rate))
    step_fn = _lbfgs_step if optimizer == "lbfgs" else _adam_like_step
    state = opt.init(x)
    losses, iterates, crossings = [], [], []
    with signals_caught(handle_signals):
        for i in range(steps + 1):
            values = [float(v) for v in problem.values(x).values()]
            x_new, state_new, loss, (count, first) = step_fn(problem, opt, x, state)
            if stop_requested():  # the solve behind this loss stopped early (a stop set earlier ends it at once)
                break
            iterates.append(values)
            losses.append(float(loss))
            crossings.append((int(count), float(first)))
            if i == steps or not math.isfinite(losses[-1]):
                break
            x, state = x_new, state_new
            if callback is not None:
                callback(i, losses[-1], dict(zip(keys, iterates[-1])))
        interrupted = (Watch.signal or "a signal") if Watch.stop.is_set() else None
    if not iterates:  # stopped during the first solve: the start, not evaluated
        iterates, losses, crossings = [values], [math.nan], [(0, math.inf)]
    tuned = dict(zip(keys, iterates[_best(losses)]))
    new_cfg = cfg.replace(**{k: _in_range(k, v) for k, v in tuned.items()})
    counts, firsts = (np.asarray(c) for c in zip(*crossings))
    warn_slack(f.structure, counts.max(), firsts.min(), stacklevel=2)
    return TuneResult(
        config=new_cfg, keys=keys, params=tuned, history=np.asarray(losses),
        values=np.asarray(iterates), objective=name, optimizer=optimizer, interrupted=interrupted,
        slack_crossings=counts, first_slack_crossing=firsts,
    )


def _in_range(key: str, value: float) -> float:
    """``value`` clipped into the key's schema range (so the tuned config validates)."""
    section, name = key.split(".")
    spec = config_mod.SCHEMA[section][name]
    if spec.lo is not None and value < spec.lo:
        value = spec.lo
    if spec.hi is not None and value > spec.hi:
        value = spec.hi
    return float(value)


