"""Solar wind that varies in time: constant, a user's time series, or a seeded synthetic series.

The wind at time ``t`` is three numbers: speed (m/s), electron density at
1 au (m^-3) and electron temperature at 1 au (eV); :func:`esail_jax._model.environment.plasma_at`
then scales density and temperature with the distance from the Sun as for
constant wind (docs/model.md section 5). ``environment.wind_model``:

* ``constant`` — the ``environment`` keys (the paper's case);
* ``series`` — a file the user supplies (CSV or NetCDF; :func:`read_series`),
  interpolated by a monotone cubic (C1, so the integrator's error control
  is not hit by kinks, and positive data stay positive);
* ``synthetic`` — a log-normal series reproducible from its seed: each of
  ``ln(speed)``, ``ln(density)``, ``ln(temperature)`` is its mean plus
  ``sigma z(t) - sigma^2 / 2`` with ``z`` an independent unit
  Ornstein-Uhlenbeck process of correlation time ``tau`` (autocorrelation
  ``exp(-|dt| / tau)``, spectrum ``2 tau / (1 + (2 pi f tau)^2)``), so the
  mean of each quantity is the ``environment`` key's value. Log-normal
  distributions of the 1 au plasma parameters are what Burlaga & Lazarus
  (J. Geophys. Res. 105, 2357, 2000) measured; the defaults are of the
  order of the hourly variability at 1 au and are meant to be set by the user.

The host side (reading, checking and generating the table) imports without
JAX, so ``esail check`` stays quick; :func:`conditions` and :func:`direction`
are the traced side. The table (times and values) is a traced input in :class:`~esail_jax._model.system.Params`,
so a new seed or file of the same length never recompiles, and the
``sigma`` keys and the mean values are differentiable.
"""

from __future__ import annotations

import csv
import math
import os
import re
from pathlib import Path

import numpy as np

from ..config import ConfigError

COLUMNS = ("time", "speed", "density", "temperature")
"""The columns of a wind series file, in this order in the table."""

UNITS = {
    "time": {"s": 1.0, "min": 60.0, "h": 3600.0, "d": 86400.0},
    "speed": {"m/s": 1.0, "km/s": 1e3},
    "density": {"m^-3": 1.0, "cm^-3": 1e6},
    "temperature": {"eV": 1.0, "K": 8.617333262e-5},
}
"""Accepted units of each column and their factor to SI (temperature to eV)."""


def _bad(path, message):
    return ConfigError(f"environment.wind_file = {str(path)!r}: {message}")


def _unit_factor(path, column, unit):
    """The factor to SI of ``unit`` for ``column``, or a ConfigError naming both."""
    accepted = UNITS[column]
    if unit not in accepted:
        allowed = ", ".join(repr(u) for u in accepted)
        raise _bad(path, f"column '{column}' has units {unit!r}; accepted: {allowed}")
    return accepted[unit]


def _read_csv(path):
    """Columns (name -> (values, unit)) of a CSV file whose header names ``name [unit]``."""
    with open(path, newline="", encoding="utf-8") as fh:
        rows = [r for r in csv.reader(fh) if r and not r[0].lstrip().startswith("#")]
    if not rows:
        raise _bad(path, "the file is empty")
    columns = {}
    for j, head in enumerate(rows[0]):
        match = re.fullmatch(r"\s*([A-Za-z_]+)\s*(?:\[\s*([^\]]*?)\s*\])?\s*", head)
        if not match:
            raise _bad(path, f"header {head!r} is not 'name [unit]'")
        name, unit = match.group(1).lower(), match.group(2)
        try:
            values = np.array([float(r[j]) for r in rows[1:]])
        except (ValueError, IndexError):
            bad = next(i for i, r in enumerate(rows[1:], start=2) if not _is_number(r, j))
            raise _bad(path, f"column '{name}', line {bad}: not a number") from None
        columns[name] = (values, unit)
    return columns


def _is_number(row, j):
    try:
        float(row[j])
    except (ValueError, IndexError):
        return False
    return True


def _read_netcdf(path):
    """Columns (name -> (values, unit)) of a NetCDF file: one variable per column, ``units`` attributes."""
    import xarray as xr

    with xr.open_dataset(path, decode_times=False) as ds:
        return {str(k): (np.asarray(v.values, dtype=float).ravel(), v.attrs.get("units"))
                for k, v in {**ds.coords, **ds.data_vars}.items()}


def read_series(path) -> np.ndarray:
    """A wind series file as a table (k, 4): time (s), speed (m/s), density (m^-3), temperature (eV).

    CSV: a header ``time [s], speed [km/s], density [cm^-3], temperature [K]``
    (any accepted units, :data:`UNITS`; ``#`` lines are comments), one row per
    sample. NetCDF (``.nc``): variables ``time``, ``speed``, ``density``,
    ``temperature``, each with a ``units`` attribute. Time counts from the
    run's start and must increase strictly; every value must be finite and
    speed, density and temperature positive. Raises ConfigError naming the
    file, the column and the row.
    """
    path = Path(path)
    if not path.is_file():
        raise _bad(path, "no such file")
    columns = _read_netcdf(path) if path.suffix in (".nc", ".nc4", ".cdf") else _read_csv(path)
    table = []
    for name in COLUMNS:
        if name not in columns:
            raise _bad(path, f"missing column '{name}' (the file has {', '.join(columns) or 'none'})")
        values, unit = columns[name]
        if unit is None:
            raise _bad(path, f"column '{name}' has no units (write e.g. '{name} [{next(iter(UNITS[name]))}]')")
        factor = _unit_factor(path, name, unit)
        bad = np.flatnonzero(~np.isfinite(values))
        if bad.size:
            raise _bad(path, f"column '{name}', row {bad[0] + 1}: {values[bad[0]]!r} is not a finite number")
        if name != "time" and np.any(values <= 0):
            row = int(np.flatnonzero(values <= 0)[0])
            raise _bad(path, f"column '{name}', row {row + 1}: {values[row]!r} must be > 0")
        table.append(values * factor)
    table = np.stack(table, axis=1)
    if table.shape[0] < 2:
        raise _bad(path, f"{table.shape[0]} row(s): at least 2 are needed")
    steps = np.diff(table[:, 0])
    if np.any(steps <= 0):
        row = int(np.flatnonzero(steps <= 0)[0])
        raise _bad(path, f"column 'time', row {row + 2}: {table[row + 1, 0]:g} s does not increase "
                         f"(row {row + 1} is {table[row, 0]:g} s)")
    return table


def unit_process(seed: int, count: int, step: float, correlation_time: float) -> np.ndarray:
    """Three independent unit Ornstein-Uhlenbeck processes (count, 3) sampled every ``step`` s.

    Exact recursion ``z_(k+1) = phi z_k + sqrt(1 - phi^2) e_k``, ``phi = exp(-step / tau)``,
    started from the stationary law; the same ``seed`` gives the same numbers on every machine
    (numpy's PCG64).
    """
    rng = np.random.Generator(np.random.PCG64(seed))
    noise = rng.standard_normal((count, 3))
    phi = math.exp(-step / correlation_time)
    z = np.empty((count, 3))
    z[0] = noise[0]
    scale = math.sqrt(1.0 - phi * phi)
    for k in range(1, count):
        z[k] = phi * z[k - 1] + scale * noise[k]
    return z


TABLE_FIELDS = ("wind_times", "wind_values")
"""The Params fields :func:`table` sets (the only ones no config key sets)."""

_CACHE: dict = {}


def table(cfg) -> dict[str, np.ndarray]:
    """The Params fields ``wind_times`` (k,) s and ``wind_values`` (k, 3) of a config.

    ``series``: the file's times and (speed, density, temperature); it must
    cover ``[0, output.duration]``. ``synthetic``: the unit processes ``z``
    on a grid of ``environment.wind_sample_interval`` over the run.
    ``constant``: a two-row placeholder (unused).
    """
    env = cfg.environment
    duration = cfg.output.duration
    if env.wind_model == "series":
        path = os.path.abspath(env.wind_file)
        key = (path, os.path.getmtime(path) if os.path.exists(path) else None)
        if key not in _CACHE:
            _CACHE.clear()
            _CACHE[key] = read_series(path)
        data = _CACHE[key]
        if data[0, 0] > 0 or data[-1, 0] < duration:
            raise _bad(env.wind_file, f"covers t = {data[0, 0]:g} .. {data[-1, 0]:g} s; the run needs "
                                      f"0 .. {duration:g} s (output.duration)")
        return {"wind_times": data[:, 0], "wind_values": data[:, 1:]}
    if env.wind_model == "synthetic":
        step = env.wind_sample_interval
        count = int(math.ceil(duration / step)) + 2
        times = step * np.arange(count)
        return {"wind_times": times, "wind_values": unit_process(env.wind_seed, count, step,
                                                                 env.wind_correlation_time)}
    return {"wind_times": np.array([0.0, 1.0]), "wind_values": np.zeros((2, 3))}


def conditions(t, params, model):
    """Solar wind speed (m/s), electron density (m^-3) and temperature (eV), at 1 au, at time ``t`` (s).

    ``model`` is ``environment.wind_model`` (static).
    """
    import interpax
    import jax.numpy as jnp

    p = params
    if model == "constant":
        return p.solar_wind_speed, p.electron_density_1au, p.electron_temperature_ev
    times = p.wind_times
    tq = jnp.clip(t, times[0], times[-1])
    values = interpax.interp1d(tq, times, p.wind_values, method="monotonic")
    if model == "series":
        return values[0], values[1], values[2]
    sigma = jnp.stack([p.wind_speed_sigma, p.wind_density_sigma, p.wind_temperature_sigma])
    factor = jnp.exp(sigma * values - 0.5 * sigma**2)
    return p.solar_wind_speed * factor[0], p.electron_density_1au * factor[1], p.electron_temperature_ev * factor[2]


def direction(radial, params):
    """Unit wind direction (3,): the radial ``radial`` (3,) turned by ``wind_angle`` (rad) about the ecliptic normal Zs.

    A positive angle turns the flow towards +Ys (the direction of orbital
    motion), e.g. ``-atan(v_orbit / v_wind)`` ~ -4 deg is the aberration a
    sail on a circular orbit at 1 au sees.
    """
    import jax.numpy as jnp

    c, s = jnp.cos(params.wind_angle), jnp.sin(params.wind_angle)
    return jnp.stack([c * radial[0] - s * radial[1], s * radial[0] + c * radial[1], radial[2]])
