"""Planning a sweep: every member validated and built on the host, nothing compiled."""

from __future__ import annotations

import builtins
import dataclasses
import itertools
from collections.abc import Mapping, Sequence

import jax
import numpy as np

from ... import config as config_mod
from ..._model.model import model_from_config
from ..._model.system import Params
from ..._solvers.integrate import Controls
from ...config import Config, ConfigError

__all__ = ["MODES", "SweepPlan", "plan_sweep", "stack", "take"]

MODES = ("shared", "independent")


@dataclasses.dataclass(frozen=True)
class SweepPlan:
    """Every member of a sweep, validated; built by :func:`plan_sweep`."""

    base: Config
    keys: tuple[str, ...]
    values: tuple[tuple, ...]  # values[i][k]: member i's value of keys[k]
    zip: bool
    mode: str
    configs: tuple[Config, ...]
    structure: object
    options: object
    params: Params  # stacked: every leaf (members,)
    controls: Controls  # stacked: every leaf (members,)
    ts: np.ndarray

    @property
    def size(self) -> int:
        return len(self.configs)


def _as_values(key: str, values) -> list:
    if isinstance(values, (str, bytes)) or not isinstance(values, (Sequence, np.ndarray)):
        raise ConfigError(f"sweep key {key}: expected a list of values, got {type(values).__name__} {values!r}")
    values = [v.item() if isinstance(v, np.generic) else v for v in values]
    if not values:
        raise ConfigError(f"sweep key {key}: the list of values is empty")
    return values


def plan_sweep(cfg: Config, vary: Mapping[str, Sequence], *, zip: bool = False, mode: str = "shared") -> SweepPlan:
    """Validate a sweep and build every member, without compiling anything.

    Arguments:
        cfg: the base :class:`esail_jax.Config`.
        vary: dotted config key -> list of values.
        zip: pair the lists element by element (equal lengths) instead of
            taking their Cartesian product (first key slowest).
        mode: ``"shared"`` or ``"independent"`` (see :func:`esail_jax._drivers.sweep.driver.sweep`).

    Raises:
        ConfigError: an unknown or structural key, an empty or mismatched
            list, or a member whose Config is refused (the message names the
            key, the value and the allowed range, and the member).
    """
    if mode not in MODES:
        raise ConfigError(f"sweep mode {mode!r}: must be one of {', '.join(map(repr, MODES))}")
    if not isinstance(vary, Mapping) or not vary:
        raise ConfigError("sweep: vary must map at least one 'section.key' to a list of values")
    keys = tuple(vary)
    if mode == "shared" and cfg.fault:
        raise ConfigError(f"sweep of a configuration with {len(cfg.fault)} [[fault]] table(s) in mode='shared': "
                          "a fault splits each member's run at its time, which members sharing one step size "
                          "cannot do; use mode='independent'")
    lists = []
    for key in keys:
        config_mod.varied_key(key, shared_step=mode == "shared")
        lists.append(_as_values(key, vary[key]))
    if zip:
        lengths = {k: len(v) for k, v in builtins.zip(keys, lists)}
        if len(set(lengths.values())) > 1:
            detail = ", ".join(f"{k} has {n}" for k, n in lengths.items())
            raise ConfigError(f"sweep with zip=True needs equally long value lists: {detail}")
        rows = list(builtins.zip(*lists))
    else:
        rows = list(itertools.product(*lists))
    configs, models = [], []
    for i, row in enumerate(rows):
        changes = dict(builtins.zip(keys, row))
        try:
            member = cfg.replace(**changes)
        except ConfigError as err:
            where = ", ".join(f"{k}={v!r}" for k, v in changes.items())
            raise ConfigError(f"{err} (sweep member {i}: {where})") from None
        configs.append(member)
        models.append(model_from_config(member))
    first = models[0]
    structure, options, controls0, ts = first.structure, first.options, first.controls, first.ts
    for i, m in enumerate(models):
        if m.structure != structure or m.options != options or m.ts.shape != ts.shape or not np.array_equal(m.ts, ts):
            raise ConfigError(f"sweep member {i} changes the model structure or the saved times; run one sweep per structure")
        if mode == "shared" and any(float(getattr(m.controls, f)) != float(getattr(controls0, f))
                                    for f in ("duration", "dt0", "rtol", "atol")):
            raise ConfigError(f"sweep member {i} changes the integrator controls, which a mode='shared' block shares")
    if mode == "shared" and getattr(structure, "deployment", False):
        raise ConfigError("sweep: deployment.enabled = true is not supported in mode='shared'; use mode='independent'")
    base_model = model_from_config(cfg)
    for key, values in builtins.zip(keys, lists):
        for value in (v for v in values if _differs(v, cfg[key])):
            try:
                alone = model_from_config(cfg.replace(**{key: value}))
            except ConfigError:
                continue
            if _same_model(alone, base_model):
                raise ConfigError(f"sweep key {key} has no effect on the simulated model in this version")
            break
    stacked = stack([m.params for m in models])
    stacked_controls = stack([m.controls for m in models])
    return SweepPlan(cfg, keys, tuple(rows), bool(zip), mode, tuple(configs), structure, options,
                     stacked, stacked_controls, np.asarray(ts, float))


def _differs(a, b) -> bool:
    return not (a == b or (isinstance(a, float) and isinstance(b, float) and a != a and b != b))


def _same_model(a, b) -> bool:
    la, lb = jax.tree.leaves((a.params, a.controls)), jax.tree.leaves((b.params, b.controls))
    return all(np.array_equal(np.asarray(x), np.asarray(y)) for x, y in builtins.zip(la, lb))


def stack(trees):
    return jax.tree.map(lambda *xs: np.stack([np.asarray(x, np.float64) for x in xs]), *trees)


def take(tree, index):
    return jax.tree.map(lambda x: x[index], tree)
