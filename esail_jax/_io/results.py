"""Results as an ``xarray.Dataset``: building, atomic NetCDF writing, a text summary.

Dimensions: ``time`` (s), ``tether`` (main tethers), ``aux`` (aux tethers),
``axis`` (x, y, z of the body frame), ``axis_inertial`` (heliocentric x, y,
z), ``residual`` (position, velocity). Every variable carries ``units`` and
``long_name``; the file's attributes hold the resolved config as TOML.
"""

from importlib import metadata

import numpy as np
import xarray as xr

from .files import write_atomically
from .variables import DESCRIPTIONS, DIMS, UNITS


def package_version():
    try:
        return metadata.version("esail_jax")
    except metadata.PackageNotFoundError:
        return "unknown"


def coordinates(ts, structure) -> dict:
    """The coordinates of a run's Dataset (name -> (dim, values, attrs)): the saved times ``ts`` (s), tether
    and aux indices, the axes and the constraint levels; with ``output.save_shape`` the node indices too."""
    shape = {
        "node": ("node", np.arange(structure.main_elements + 1), {"units": "1", "long_name": "main-tether node, 0 at the anchor"}),
        "aux_node": ("aux_node", np.arange(structure.aux_elements + 1), {"units": "1", "long_name": "aux-tether node, 0 at remote unit i"}),
        "end": ("end", ["inner", "outer"], {"long_name": "cut end: of the hub-side part (A), of the outer piece (B)"}),
        "place": ("place", ["tether", "element", "outer_piece"], {"long_name": "what a cut severed"}),
    } if structure.save_shape else {}
    return shape | {
        "time": ("time", np.asarray(ts, float), {"units": "s", "long_name": "time since start"}),
        "tether": ("tether", np.arange(structure.count), {"units": "1", "long_name": "main tether index"}),
        "aux": ("aux", np.arange(structure.aux_count), {"units": "1", "long_name": "auxiliary tether index (RU i to RU i+1)"}),
        "cut": ("cut", np.arange(structure.cuts), {"units": "1", "long_name": "cut fault, in [[fault]] order"}),
        "axis": ("axis", ["x", "y", "z"], {"long_name": "body axis (Xb, Yb, Zb)"}),
        "axis_inertial": ("axis_inertial", ["x", "y", "z"], {"long_name": "heliocentric ecliptic axis"}),
        "residual": ("residual", ["position", "velocity"], {"long_name": "constraint level"}),
    }


def variable_attrs(name: str) -> dict:
    """A result variable's ``units`` and ``long_name`` (from the variables table)."""
    return {"units": UNITS[name], "long_name": DESCRIPTIONS[name]}


def to_dataset(ts, obs, structure, cfg, info):
    """Package saved observables (dict name -> (time, ...)) into a Dataset."""
    coords = coordinates(ts, structure)
    data = {name: (("time",) + DIMS[name], np.asarray(value), variable_attrs(name)) for name, value in obs.items()}
    attrs = {"config": cfg.to_toml(), "esail_jax_version": package_version(), "title": "esail_jax run"}
    attrs.update(info)
    return xr.Dataset(data, coords=coords, attrs=attrs)


def write_dataset(ds, path):
    """Write ``ds`` as NetCDF-4 at ``path`` atomically (temporary file, then rename)."""
    write_atomically(path, lambda tmp: ds.to_netcdf(tmp, engine="h5netcdf"))


def write_checkpoint(ds, state, t, path):
    """Write a checkpoint: the results so far, the state ``(q, qd)`` at ``t`` (s), atomically."""
    q, qd = np.asarray(state.q), np.asarray(state.qd)
    dims = ("state_axis", "coordinate")
    ckpt = ds.assign(
        state_q=(dims, q, {"units": "m", "long_name": "generalized coordinates at checkpoint_time"}),
        state_qd=(dims, qd, {"units": "m/s", "long_name": "their rates at checkpoint_time"}),
    )
    ckpt.attrs["checkpoint_time"] = float(t)
    write_dataset(ckpt, path)


def load_checkpoint(path):
    """Read a checkpoint written by :func:`write_checkpoint` (an ``xarray.Dataset``, loaded)."""
    with xr.open_dataset(path, engine="h5netcdf") as ds:
        if "state_q" not in ds or "checkpoint_time" not in ds.attrs:
            raise ValueError(f"'{path}' is not an esail_jax checkpoint (no state_q / checkpoint_time)")
        return ds.load()


def summary(ds):
    """A short human-readable summary of a run (str)."""
    t = ds["time"].values
    lines = [
        f"status: {ds.attrs.get('status')} ({ds.attrs.get('message')})",
        f"simulated: {t[-1] if t.size else 0.0:.6g} s in {ds.attrs.get('wall_time', float('nan')):.3g} s wall, "
        f"{ds.attrs.get('num_steps')} steps ({ds.attrs.get('num_rejected_steps')} rejected)",
    ]
    lines += [f"warning: {w}" for w in ds.attrs.get("config_warnings", "").splitlines()]
    if "method" in ds.attrs:
        lines.append(f"method: {ds.attrs['method']} at rtol {ds.attrs.get('rtol'):g}, atol {ds.attrs.get('atol'):g}, "
                     f"{ds.attrs.get('method_reason')}")
    wall, compile_ = ds.attrs.get("wall_time"), ds.attrs.get("compile_time")
    if t.size and t[-1] > 0 and ds.attrs.get("num_steps") is not None and compile_ is not None:
        lines.append(f"{int(ds.attrs['num_steps']) / t[-1]:.3g} steps per simulated second; wall time "
                     f"{compile_:.3g} s compile and dispatch + {wall - compile_:.3g} s integration")
    if t.size:
        last = ds.isel(time=-1)
        lines += [
            f"sun distance increment: {float(last.sun_distance_increment):.6g} m",
            f"spin rate: {float(last.spin_rate):.6g} rad/s (hub {float(last.hub_spin_rate):.6g} rad/s)",
            f"thrust (body): {np.array2string(last.thrust_b.values, precision=4)} N",
            f"nutation: {np.degrees(float(last.nutation_angle)):.4g} deg, "
            f"mean coning: {np.degrees(float(last.coning_angle_mean)):.4g} deg",
            f"root tension: {float(ds.tension_main.isel(time=-1).mean()):.4g} N mean, "
            f"min over run {float(ds.tension_main.min()):.4g} N",
            f"max constraint residual: {float(ds.constraint_residual.max()):.3g}",
        ]
    return "\n".join(lines)
