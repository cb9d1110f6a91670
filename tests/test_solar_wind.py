"""Solar wind that varies in time (esail_jax._model.solar_wind): the series reader, the seeded
synthetic series and its statistics, the interpolation, and gradients of voltage-law
gains and wind parameters against finite differences.
"""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import xarray as xr

import esail_jax as es
from esail_jax._model import initial, solar_wind
from esail_jax.cli import main
from esail_jax.config import ConfigError
from esail_jax._model.dynamics import evaluate
from esail_jax._drivers.gradients import observables_fn
from esail_jax._model.model import model_from_config
from esail_jax._model.system import assemble
from sails import tiny_gradient_sail

HEADER = "time [h],speed [km/s],density [cm^-3],temperature [K]"
ROWS = [(0.0, 400.0, 7.3, 139254.0), (1.0, 450.0, 5.0, 150000.0), (2.0, 380.0, 9.0, 120000.0),
        (3.0, 420.0, 6.0, 140000.0)]


def _csv(path, rows=ROWS, header=HEADER):
    path.write_text(header + "\n" + "\n".join(",".join(str(x) for x in r) for r in rows) + "\n")
    return path


def test_series_reader_converts_units(tmp_path):
    table = solar_wind.read_series(_csv(tmp_path / "wind.csv"))
    rows = np.array(ROWS)
    np.testing.assert_allclose(table[:, 0], rows[:, 0] * 3600.0)
    np.testing.assert_allclose(table[:, 1], rows[:, 1] * 1e3)
    np.testing.assert_allclose(table[:, 2], rows[:, 2] * 1e6)
    np.testing.assert_allclose(table[:, 3], rows[:, 3] * 8.617333262e-5)  # K -> eV
    # the same series as NetCDF, units as attributes
    ds = xr.Dataset({name: ("time", table[:, j], {"units": unit})
                     for j, (name, unit) in enumerate([("time", "s"), ("speed", "m/s"), ("density", "m^-3"),
                                                       ("temperature", "eV")])})
    ds.to_netcdf(tmp_path / "wind.nc")
    np.testing.assert_array_equal(solar_wind.read_series(tmp_path / "wind.nc"), table)


BAD = [
    ("time [h],speed [km/s],density [cm^-3]", ROWS, "missing column 'temperature'"),
    (HEADER, [ROWS[0], ROWS[2], ROWS[1]], "column 'time', row 3"),
    (HEADER, [ROWS[0], (1.0, 450.0, float("nan"), 1e5)], "column 'density', row 2"),
    ("time [h],speed [furlong/s],density [cm^-3],temperature [K]", ROWS, "column 'speed' has units 'furlong/s'"),
    ("time [h],speed,density [cm^-3],temperature [K]", ROWS, "column 'speed' has no units"),
    (HEADER, [ROWS[0], (1.0, -450.0, 5.0, 1e5)], "column 'speed', row 2"),
    (HEADER, [ROWS[0], (1.0, "fast", 5.0, 1e5)], "column 'speed', line 3"),
]


@pytest.mark.parametrize("header, rows, words", BAD)
def test_bad_series_files_are_refused_with_exit_2(tmp_path, capsys, header, rows, words):
    path = _csv(tmp_path / "bad.csv", rows, header)
    toml = tmp_path / "run.toml"
    toml.write_text(f'[environment]\nwind_model = "series"\nwind_file = "{path}"\n[output]\nduration = 3600.0\n')
    code = main(["check", str(toml)])
    assert code == 2
    err = capsys.readouterr().err
    assert words in err and "environment.wind_file" in err, err


def test_series_must_cover_the_run(tmp_path):
    cfg = es.default_config().replace(**{"environment.wind_model": "series", "output.duration": 20000.0,
                                         "environment.wind_file": str(_csv(tmp_path / "w.csv"))})
    with pytest.raises(ConfigError, match="covers t = 0 .. 10800 s; the run needs 0 .. 20000 s"):
        model_from_config(cfg)
    with pytest.raises(ConfigError, match="environment.wind_file unset"):
        es.default_config().replace(**{"environment.wind_model": "series"})


def test_synthetic_series_is_reproducible_from_its_seed():
    a = solar_wind.unit_process(7, 500, 60.0, 3600.0)
    np.testing.assert_array_equal(a, solar_wind.unit_process(7, 500, 60.0, 3600.0))
    assert not np.allclose(a, solar_wind.unit_process(8, 500, 60.0, 3600.0))
    cfg = es.default_config().replace(**{"environment.wind_model": "synthetic", "output.duration": 7200.0})
    one, two = model_from_config(cfg).params, model_from_config(cfg).params
    np.testing.assert_array_equal(one.wind_values, two.wind_values)
    other = model_from_config(cfg.replace(**{"environment.wind_seed": 1})).params
    assert one.wind_values.shape == other.wind_values.shape  # a new seed: new values, same compile
    assert not np.allclose(one.wind_values, other.wind_values)


def test_synthetic_series_statistics_match_the_model():
    # 200 000 samples every 0.05 tau: the stationary unit OU process has mean 0, variance 1,
    # lag-k autocorrelation exp(-k dt / tau). Standard errors with 20 independent samples per
    # 1000: mean sqrt(2 tau / T) = 0.014, variance ~0.02, lag correlations ~0.01; tolerances 4x
    tau, dt, n = 3600.0, 180.0, 200_000
    z = solar_wind.unit_process(3, n, dt, tau)
    assert np.all(np.abs(z.mean(axis=0)) < 0.06)
    assert np.all(np.abs(z.var(axis=0) - 1.0) < 0.08)
    for lag in (1, 20):
        r = np.array([np.corrcoef(z[:-lag, j], z[lag:, j])[0, 1] for j in range(3)])
        assert np.all(np.abs(r - math.exp(-lag * dt / tau)) < 0.04), (lag, r)
    assert np.all(np.abs(np.corrcoef(z.T)[np.triu_indices(3, 1)]) < 0.04)  # independent
    # log-normal wind: ln(speed / v0) has mean -sigma^2/2 and std sigma; the mean speed is v0
    cfg = es.default_config().replace(**{"environment.wind_model": "synthetic", "environment.wind_speed_sigma": 0.3})
    p = model_from_config(cfg).params
    p = p.__class__(**{**{f: getattr(p, f) for f in p.__dataclass_fields__},
                       "wind_times": dt * np.arange(n), "wind_values": z})
    speed = np.asarray(jax.vmap(lambda t: solar_wind.conditions(t, p, "synthetic")[0])(dt * np.arange(n)))
    log = np.log(speed / 4.0e5)
    assert abs(log.mean() + 0.045) < 4 * 0.3 * 0.014 and abs(log.std() - 0.3) < 0.3 * 0.04
    assert abs(speed.mean() / 4.0e5 - 1.0) < 0.03


def _series_params(tmp_path, rows=ROWS):
    cfg = es.default_config().replace(**{"environment.wind_model": "series", "output.duration": 3600.0,
                                         "environment.wind_file": str(_csv(tmp_path / "w.csv", rows))})
    return model_from_config(cfg).params


def test_series_interpolation_is_exact_at_samples_and_monotone_between(tmp_path):
    p = _series_params(tmp_path)
    at = jax.jit(lambda t: jnp.stack(solar_wind.conditions(t, p, "series")))
    table = np.column_stack([np.asarray(p.wind_times), np.asarray(p.wind_values)])
    for row in table:
        np.testing.assert_allclose(np.asarray(at(row[0])), row[1:], rtol=1e-14)
    t = np.linspace(0.0, 10800.0, 2001)
    values = np.asarray(jax.vmap(at)(t))
    for k in range(3):  # between samples: within the two neighbours (monotone cubic, no overshoot)
        lo = np.minimum(table[k, 1:], table[k + 1, 1:])
        hi = np.maximum(table[k, 1:], table[k + 1, 1:])
        inside = (t >= table[k, 0]) & (t <= table[k + 1, 0])
        assert np.all(values[inside] >= lo * (1 - 1e-12)) and np.all(values[inside] <= hi * (1 + 1e-12))
    # C1: the slopes 1e-6 s either side of each interior sample agree to 1e-6 of the series'
    # typical slope (a kink would differ by O(1); the curvature gives ~1e-8 here)
    typical = np.ptp(table[:, 1:], axis=0) / 3600.0
    for t0 in table[1:-1, 0]:
        d = np.asarray(jax.vmap(jax.jacfwd(at))(jnp.array([t0 - 1e-6, t0 + 1e-6])))
        assert np.all(np.abs(d[0] - d[1]) <= 1e-6 * typical), (t0, d)


@pytest.mark.slow
def test_a_constant_series_is_the_constant_wind(tmp_path):
    # a file repeating the config's values gives the same right-hand side as the constant model
    const = [(t, 400.0, 7.3, 12.0 / 8.617333262e-5) for t in (0.0, 0.5, 1.0, 1.5)]
    base = es.default_config().replace(**{"main_tether.count": 4, "main_tether.elements": 2, "aux_tether.elements": 2,
                                          "attitude.sail_angle_deg": 30.0, "output.duration": 3600.0})
    series = base.replace(**{"environment.wind_model": "series",
                             "environment.wind_file": str(_csv(tmp_path / "c.csv", const))})
    out = []
    for cfg in (base, series):
        model = model_from_config(cfg)
        system = assemble(model.structure, model.params)
        out.append(evaluate(1234.0, initial.start(system, "equilibrium"), system))
    np.testing.assert_allclose(np.asarray(out[1].plasma), np.asarray(out[0].plasma), rtol=1e-14)
    np.testing.assert_allclose(np.asarray(out[1].thrust_nodes), np.asarray(out[0].thrust_nodes), rtol=1e-12,
                               atol=1e-20)


def test_wind_direction_turns_about_the_ecliptic_normal():
    p = model_from_config(es.default_config().replace(**{"environment.wind_angle_deg": -4.0})).params
    d = np.asarray(solar_wind.direction(jnp.array([1.0, 0.0, 0.0]), p))
    np.testing.assert_allclose(d, [math.cos(math.radians(4.0)), -math.sin(math.radians(4.0)), 0.0], rtol=1e-15)


# --------------------------------------------------------------------------
# Gradients: voltage-law gains and wind parameters, forward mode against central differences

GRAD = {"voltage_control.mode": "sail_angle", "voltage_control.sail_angle_deg": 31.0, "voltage_control.gain": 10.0,
        "environment.wind_model": "synthetic", "environment.wind_sample_interval": 1.0,
        "environment.wind_correlation_time": 4.0, "output.duration": 2.0, "output.save_interval": 1.0}
"""The tiny gradient sail under the sail-angle law (1 deg error, modulation inside the tanh's
linear part) in a synthetic wind that changes within the 2 s run."""
WRT = ("voltage_control.gain", "voltage_control.margin", "voltage_control.sail_angle_deg",
       "environment.wind_speed_sigma", "environment.wind_density_sigma", "environment.wind_temperature_sigma",
       "environment.solar_wind_speed", "environment.wind_angle_deg")
READ = (("thrust_b", 0), ("thrust_b", 1), ("thrust_b", 2), ("hub_omega_b", 1), ("tension_main", 0),
        ("voltage", 1), ("solar_wind_speed", None), ("electron_density", None))


@pytest.mark.slow
def test_gradients_of_voltage_gains_and_wind_parameters_match_finite_differences():
    cfg = tiny_gradient_sail(**GRAD)
    f = observables_fn(cfg, wrt=WRT, adjoint="forward")
    v0 = f.values0
    p0 = np.array([float(v0[k]) for k in WRT])

    def readout(values):
        obs = f(values)
        return jnp.stack([obs[n][-1] if i is None else obs[n][-1, i] for n, i in READ])

    jac = jax.jit(jax.jacfwd(readout))(v0)
    ad = np.stack([np.asarray(jac[k]) for k in WRT], axis=1)
    # central differences, relative step 1e-4 (absolute 1e-4 where the value is 0)
    h = np.where(p0 != 0, 1e-4 * np.abs(p0), 1e-4)
    pts = np.concatenate([p0 + np.diag(h), p0 - np.diag(h)])
    prim = np.asarray(jax.jit(jax.vmap(readout))({k: jnp.asarray(pts[:, i]) for i, k in enumerate(WRT)}))
    base = np.abs(np.asarray(readout(v0)))
    n = len(WRT)
    fd = (prim[:n] - prim[n:]).T / (2.0 * h)
    scale = np.where(p0 != 0, np.abs(p0), 1.0)[None, :] / base[:, None]  # d (obs / obs0) / d ln p
    for k, name in enumerate(WRT):
        a, d = ad[:, k] * scale[:, k], fd[:, k] * scale[:, k]
        assert np.linalg.norm(d) > 1e-6, f"{name}: the readout hardly depends on it (the test would be void)"
        # O(h^2) truncation and round-off / h of smooth fixed-step solutions: 1e-5 relative, and
        # the 1e-6 floor of test_gradients (FD round-off of the root tension, a difference of squares)
        assert np.linalg.norm(a - d) <= 1e-5 * np.linalg.norm(d) + 1e-6, (name, a, d)
