"""A sweep's results as one ``xarray.Dataset`` with a ``sweep`` dimension, each member settled as a run."""

from __future__ import annotations

import json

import numpy as np

from ... import config as config_mod
from ..._io.results import coordinates, package_version, variable_attrs
from ..._io.variables import DIMS
from ..._solvers.integrate import STATUS
from ..failures import FailureMonitor, settle

__all__ = ["sweep_dataset"]


def _coordinate(key, values):
    spec = config_mod.key_of(key)
    kind = spec.kind
    if kind is bool:
        return np.asarray(values, np.int8), {"long_name": f"{key} (1 = true)"}
    if kind is str:
        return np.asarray(values, object), {"long_name": key}
    data = np.asarray([np.nan if v is None else v for v in values], np.float64 if kind is float else np.int64)
    return data, {"long_name": key, "units": spec.units}


def sweep_dataset(plan, out, chunk, n_devices, wall):
    import xarray as xr

    obs, t_end, codes, steps = out.observables, out.t_end, out.code, out.steps
    ts = plan.ts
    duration = float(plan.controls.duration[0])
    n = plan.size
    status, message = [], []
    data = {}
    masked = {k: np.array(v, np.float64) for k, v in obs.items()}
    for i in range(n):
        te = float(t_end[i])
        reached = int(np.sum(ts <= te * (1 + 1e-12) + 1e-12))
        mine = {k: v[i, :reached] for k, v in masked.items()}
        kept, st, msg = settle(ts[:reached], mine, STATUS[int(codes[i])], te, duration, FailureMonitor(plan.configs[i]))
        for v in masked.values():
            v[i, kept:] = np.nan
        status.append(st)
        message.append(msg)
    for name, value in masked.items():
        data[name] = (("sweep", "time") + DIMS[name], value, variable_attrs(name))
    data["status"] = ("sweep", np.asarray(status, object), {"units": "1", "long_name": f"member status ({', '.join(STATUS)})"})
    data["message"] = ("sweep", np.asarray(message, object), {"units": "1", "long_name": "what happened to the member"})
    data["t_end"] = ("sweep", np.asarray(t_end, np.float64), {"units": "s", "long_name": "time the member reached"})
    data["num_steps"] = ("sweep", np.asarray(steps, np.int64),
                         {"units": "1", "long_name": "solver steps (of the member's block in mode 'shared')"})
    coords = {"sweep": ("sweep", np.arange(n), {"long_name": "sweep member index"}),
              **coordinates(ts, plan.structure)}
    for k, key in enumerate(plan.keys):
        values, attrs = _coordinate(key, [row[k] for row in plan.values])
        coords[key] = ("sweep", values, attrs)
    attrs = {
        "title": "esail_jax sweep",
        "config": plan.base.to_toml(),
        "esail_jax_version": package_version(),
        "vary": json.dumps({k: [row[i] for row in plan.values] for i, k in enumerate(plan.keys)}),
        "zip": int(plan.zip),
        "mode": plan.mode,
        "method": plan.options.method,
        "method_reason": config_mod.solver_choice(plan.base).reason,
        "chunk_size": int(chunk),
        "devices": int(n_devices),
        "members": int(n),
        "members_ok": int(sum(st == "ok" for st in status)),
        "wall_time": float(wall),
    }
    return xr.Dataset(data, coords=coords, attrs=attrs)
