"""Figures from run results: es.plot and ``esail plot`` (no simulation: synthetic runs).

The runs are built by ``results.to_dataset`` -- the function ``simulate``
packages its output with -- from every name in ``variables.DIMS``, so they
have exactly the variables, dimensions, units and attributes of a real run,
with known values (smooth functions of time) that the tests read back from
the drawn lines. No compile is needed.
"""

import importlib
import types
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

from esail_jax import plot as ep
from esail_jax.cli import main
from esail_jax.config import Config
from esail_jax._io.variables import DIMS, SHAPE
from esail_jax._io.results import to_dataset, write_dataset

REPO = Path(__file__).resolve().parents[1]
PNG = b"\x89PNG\r\n\x1a\n"
DPI = 30  # small PNGs: the tests check files and content, not resolution


def synthetic_run(count=4, aux=True, n=25, duration=3 * 3600.0, control=0.0, deploy=0.0, seed=0):
    """A result Dataset with every observable: ``sin``/``cos`` of time with per-tether offsets."""
    rng = np.random.default_rng(seed)
    ts = np.linspace(0.0, duration, n)
    sizes = {"tether": count, "aux": count if aux else 0, "axis": 3, "axis_inertial": 3, "residual": 2, "cut": 0}
    phase = 2 * np.pi * ts / duration
    obs = {}
    for name, dims in DIMS.items():
        if name in SHAPE:  # saved only with output.save_shape (tests/test_sail_view.py)
            continue
        shape = (n,) + tuple(sizes[d] for d in dims)
        base = np.sin(phase).reshape((n,) + (1,) * len(dims))
        offset = np.arange(int(np.prod(shape[1:]))).reshape(shape[1:]) if dims else 0.0
        obs[name] = (1e-3 * (base + offset) + 1e-6 * rng.standard_normal(shape)).astype(float)
    obs["sun_distance_increment"] = 5e3 * phase**2  # ~200 km at the end: drawn in km
    obs["control_torque"] = control * np.cos(phase)
    obs["control_force"] = control * np.ones((n, count))
    obs["tether_length_main"] = 100.0 + deploy * ts[:, None] * np.ones((n, count))
    obs["tether_length_aux"] = 80.0 * np.ones((n, sizes["aux"]))
    structure = types.SimpleNamespace(count=count, aux_count=sizes["aux"], cuts=0, save_shape=False)
    cfg = Config(main_tether={"count": count}, aux_tether={"enabled": aux})
    return to_dataset(ts, obs, structure, cfg, {"status": "ok", "message": "synthetic"})


@pytest.fixture(scope="module")
def run():
    return synthetic_run()


@pytest.fixture(scope="module")
def run_file(run, tmp_path_factory):
    path = tmp_path_factory.mktemp("runs") / "tiny.nc"
    write_dataset(run, path)
    return path


BASE_FIGURES = {
    "sun_distance", "libration", "hub_omega", "hub_omega_dot", "thrust", "centres", "torques",
    "tensions", "spin_rates", "nutation", "coning", "sail_angle",
}


def _labels(fig):
    return [ax.get_ylabel() for ax in fig.axes], [ax.get_xlabel() for ax in fig.axes]


def _line(ax, label):
    matches = [ln for ln in ax.get_lines() if ln.get_label() == label]
    assert len(matches) == 1, [ln.get_label() for ln in ax.get_lines()]
    return matches[0]


# ---------------------------------------------------------------- files


def test_figure_set_writes_one_png_per_figure_and_an_overview(run, tmp_path):
    out = tmp_path / "figs"  # created by figure_set
    paths = ep.figure_set(run, out, dpi=DPI)
    names = {p.stem for p in paths}
    assert names == BASE_FIGURES | {"overview"}  # no control effort, no deployment in this run
    for p in paths:
        assert p.parent == out and p.read_bytes()[:8] == PNG and p.stat().st_size > 1000
    assert not list(out.glob(".*.tmp*"))  # no temporary files left behind


def test_figures_build_without_pyplot_or_a_gui_backend(run):
    fig = ep.figure("thrust", run)
    assert fig.canvas.manager is None  # not registered with pyplot: no window, no leak
    assert not hasattr(ep, "plt")  # es.plot never goes through pyplot's global state


# ---------------------------------------------------------------- labels, units, data


def test_time_axis_in_hours_and_angles_in_degrees(run):
    fig = ep.figure("libration", run)
    (ax,) = fig.axes
    assert ax.get_xlabel() == "time (h)" and ax.get_ylabel() == "libration angle (deg)"
    line = _line(ax, "tether 2")
    np.testing.assert_allclose(line.get_xdata(), run.time.values / 3600.0, rtol=1e-15)
    np.testing.assert_allclose(line.get_ydata(), np.degrees(run.libration_angle.isel(tether=2).values), rtol=1e-15)
    assert len(ax.get_lines()) == run.sizes["tether"]  # one run: every tether


@pytest.mark.parametrize("name, ylabels", [
    ("hub_omega", ["$\\omega_x$ (rad/s)", "$\\omega_y$ (rad/s)", "$\\omega_z$ (rad/s)"]),
    ("hub_omega_dot", ["$\\dot\\omega_x$ (rad/s²)", "$\\dot\\omega_y$ (rad/s²)", "$\\dot\\omega_z$ (rad/s²)"]),
    ("thrust", ["$F_x$ (N)", "$F_y$ (N)", "$F_z$ (N)"]),
    ("centres", ["$r_{cm,x}$ (m)", "$r_{cm,y}$ (m)", "$r_{cm,z}$ (m)",
                 "$r_{ct,x}$ (m)", "$r_{ct,y}$ (m)", "$r_{ct,z}$ (m)"]),
    ("torques", ["$\\tau_{F,x}$ (N m)", "$\\tau_{F,y}$ (N m)", "$\\tau_{F,z}$ (N m)",
                 "$\\tau_{T,x}$ (N m)", "$\\tau_{T,y}$ (N m)", "$\\tau_{T,z}$ (N m)"]),
    ("tensions", ["main tension (N)", "aux tension (N)"]),
    ("spin_rates", ["spin rate (rad/s)"]),
    ("nutation", ["nutation angle (deg)"]),
    ("coning", ["coning angle (deg)"]),
    ("sail_angle", ["sail angle (deg)"]),
    ("sun_distance", ["Sun-distance increment ΔR (km)"]),
])
def test_axis_labels_carry_units(run, name, ylabels):
    fig = ep.figure(name, run)
    got_y, got_x = _labels(fig)
    assert got_y == ylabels
    assert "time (h)" in got_x  # the bottom panel of each column names the time axis
    assert fig.get_suptitle()


def test_vector_components_are_the_body_axes(run):
    fig = ep.figure("thrust", run)
    for i, ax in enumerate(fig.axes):
        (line,) = ax.get_lines()
        np.testing.assert_array_equal(line.get_ydata(), run.thrust_b.isel(axis=i).values)


def test_sun_distance_unit_follows_magnitude(run):
    fig = ep.figure("sun_distance", run)
    np.testing.assert_allclose(fig.axes[0].get_lines()[0].get_ydata(), run.sun_distance_increment.values / 1e3)
    small = run.assign(sun_distance_increment=run.sun_distance_increment * 1e-6)  # max ~0.2 m
    fig = ep.figure("sun_distance", small)
    assert fig.axes[0].get_ylabel().endswith("(m)")
    np.testing.assert_allclose(fig.axes[0].get_lines()[0].get_ydata(), small.sun_distance_increment.values)


def test_spin_rates_show_sail_and_hub(run):
    ax = ep.figure("spin_rates", run).axes[0]
    np.testing.assert_array_equal(_line(ax, "$\\omega_t$ (sail)").get_ydata(), run.spin_rate.values)
    np.testing.assert_array_equal(_line(ax, "$\\omega_c$ (hub)").get_ydata(), run.hub_spin_rate.values)


def test_coning_shows_every_tether_and_the_mean(run):
    ax = ep.figure("coning", run).axes[0]
    assert len(ax.get_lines()) == run.sizes["tether"] + 1
    mean = _line(ax, "mean")
    np.testing.assert_allclose(mean.get_ydata(), np.degrees(run.coning_angle_mean.values), rtol=1e-15)
    assert mean.get_color() == "k" and mean.get_linewidth() > _line(ax, "tether 0").get_linewidth()


def test_overview_has_the_key_panels(run):
    fig = ep.overview(run)
    titles = [ax.get_title(loc="left") for ax in fig.axes]
    for part in ("Sun-distance", "libration", "spin rates", "hub transverse angular velocity", "thrust",
                 "root tension", "auxiliary", "nutation", "coning", "centre of thrust"):
        assert any(part in t for t in titles), (part, titles)
    assert not any("control" in t for t in titles)  # zero control effort is not drawn
    lib = next(ax for ax in fig.axes if ax.get_title(loc="left") == "libration angle")
    assert len(lib.get_lines()) == 1  # tether 0 only


# ---------------------------------------------------------------- overlays


def test_overlay_of_several_runs_labels_and_colours_each(run):
    other = synthetic_run(seed=1).assign(spin_rate=lambda d: d.spin_rate * 2)
    fig = ep.figure("spin_rates", [run, other], labels=["slow", "fast"])
    ax = fig.axes[0]
    legend = [t.get_text() for t in ax.get_legend().get_texts()]
    assert legend == ["slow $\\omega_t$ (sail)", "slow $\\omega_c$ (hub)", "fast $\\omega_t$ (sail)",
                      "fast $\\omega_c$ (hub)"]
    slow, fast = _line(ax, "slow $\\omega_t$ (sail)"), _line(ax, "fast $\\omega_t$ (sail)")
    assert slow.get_color() != fast.get_color()
    np.testing.assert_array_equal(fast.get_ydata(), other.spin_rate.values)
    assert "2 runs" in fig.get_suptitle()


def test_overlay_shows_tether_0_unless_asked(run):
    runs = {"a": run, "b": synthetic_run(seed=2)}
    assert len(ep.figure("libration", runs).axes[0].get_lines()) == 2
    assert len(ep.figure("libration", runs, tethers=[0, 3]).axes[0].get_lines()) == 4


def test_sweep_dataset_overlays_its_members(run, tmp_path):
    members = [run.assign(spin_rate=run.spin_rate + k) for k in range(3)]
    sweep = xr.concat(members, dim="sweep").assign_coords(
        {"attitude.sail_angle_deg": ("sweep", [0.0, 15.0, 30.0])}
    )
    runs = ep.runs_of(sweep)
    assert [label for label, _ in runs] == [f"attitude.sail_angle_deg={a}" for a in ("0", "15", "30")]
    ax = ep.figure("nutation", sweep).axes[0]
    assert len(ax.get_lines()) == 3
    np.testing.assert_array_equal(_line(ax, "attitude.sail_angle_deg=30").get_ydata(),
                                  np.degrees(members[2].nutation_angle.values))


def test_failed_runs_say_so(run):
    sweep = xr.concat([run, run], dim="sweep").assign_coords({"hub.spin_rate": ("sweep", [0.004, 0.005])})
    sweep["status"] = ("sweep", np.array(["ok", "max_steps"], dtype=object))
    assert [label for label, _ in ep.runs_of(sweep)] == ["hub.spin_rate=0.004", "hub.spin_rate=0.005 [max_steps]"]
    broken = run.isel(time=slice(0, 10)).assign_attrs(status="nonfinite")
    assert ep.figure("nutation", broken).get_suptitle().endswith("(run status: nonfinite)")
    assert "status" not in ep.figure("nutation", run).get_suptitle()


def test_overlay_from_paths_uses_file_names(run_file, run, tmp_path):
    second = tmp_path / "second.nc"
    write_dataset(synthetic_run(seed=3), second)
    assert [label for label, _ in ep.runs_of([run_file, second])] == ["tiny", "second"]
    with pytest.raises(ValueError, match="2 labels for 1 runs"):
        ep.runs_of(run, labels=["a", "b"])


# ---------------------------------------------------------------- optional and missing variables


def test_control_and_deployment_figures_only_when_present():
    plain = synthetic_run(n=5)
    assert {"control", "tether_lengths"}.isdisjoint(ep.available_figures(plain))
    busy = synthetic_run(n=5, control=0.01, deploy=0.5)
    assert {"control", "tether_lengths"} <= set(ep.available_figures(busy))
    fig = ep.figure("control", busy)
    assert _labels(fig)[0] == ["control torque (N m)", "control force (N)"]
    fig = ep.figure("tether_lengths", busy)
    assert _labels(fig)[0] == ["main tether length (m)"]  # aux lengths constant: panel left out
    with pytest.raises(ValueError, match="control_torque"):
        ep.figure("control", plain)


def test_missing_variables_are_left_out(run, tmp_path):
    old = run.drop_vars(["thrust_b", "hub_spin_rate", "r_ct_b", "torque_thrust_b", "torque_tension_b"])
    names = ep.available_figures(old)
    assert "thrust" not in names and "torques" not in names and "centres" in names
    ax = ep.figure("spin_rates", old).axes[0]
    assert [ln.get_label() for ln in ax.get_lines()] == ["$\\omega_t$ (sail)"]
    assert _labels(ep.figure("centres", old))[0] == ["$r_{cm,x}$ (m)", "$r_{cm,y}$ (m)", "$r_{cm,z}$ (m)"]
    paths = ep.figure_set(old, tmp_path, figures=["thrust", "spin_rates"], dpi=DPI)
    assert [p.name for p in paths] == ["spin_rates.png"]


def test_run_without_aux_ring_has_main_tension_only():
    fig = ep.figure("tensions", synthetic_run(count=2, aux=False, n=5))
    assert _labels(fig)[0] == ["main tension (N)"]


def test_empty_run_is_refused_and_unknown_figure_named(run, tmp_path):
    with pytest.raises(ValueError, match="no saved times"):
        ep.figure_set(run.isel(time=slice(0, 0)), tmp_path)
    with pytest.raises(ValueError, match="'thrusts'"):
        ep.figure("thrusts", run)
    with pytest.raises(ep.RunFileError, match="no 'time' dimension"):
        ep.runs_of(xr.Dataset({"x": ("a", [1.0])}))


# ---------------------------------------------------------------- command line


def test_cli_plot_writes_the_figures(run_file, tmp_path, capsys):
    out = tmp_path / "figdir"
    assert main(["plot", str(run_file), "-o", str(out), "--figures", "nutation,sun_distance", "--dpi", "30"]) == 0
    printed = capsys.readouterr().out.split()
    assert printed == [str(out / "sun_distance.png"), str(out / "nutation.png")]  # in FIGURES order
    assert all(Path(p).read_bytes()[:8] == PNG for p in printed)


def test_cli_plot_overlays_several_files_with_labels(run_file, tmp_path, monkeypatch, capsys):
    second = tmp_path / "other.nc"
    write_dataset(synthetic_run(seed=4), second)
    seen = {}
    real = ep.figure_set

    def spy(runs, outdir, **kw):
        seen["labels"] = [label for label, _ in runs]
        return real(runs, outdir, **kw)

    monkeypatch.setattr(ep, "figure_set", spy)
    monkeypatch.chdir(tmp_path)
    assert main(["plot", str(run_file), str(second), "--label", "A", "--label", "B",
                 "--figures", "nutation", "--dpi", "30"]) == 0
    assert seen["labels"] == ["A", "B"]
    assert (tmp_path / "tiny_figures" / "nutation.png").exists()  # default: FIRST_figures in the cwd
    capsys.readouterr()
    assert main(["plot", str(run_file), str(second), "--figures", "nutation", "--dpi", "30"]) == 0
    assert seen["labels"] == ["tiny", "other"]


def _user_error(capsys, rc, *fragments):
    out, err = capsys.readouterr()
    assert rc == 2, err
    assert err.startswith("error: ") and len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
    for fragment in fragments:
        assert fragment in err, err


def test_cli_plot_bad_paths_exit_2(run_file, tmp_path, capsys):
    out = tmp_path / "never"
    text = tmp_path / "notes.nc"
    text.write_text("not a netcdf file\n")
    no_time = tmp_path / "no_time.nc"
    xr.Dataset({"x": ("a", [1.0, 2.0])}).to_netcdf(no_time, engine="h5netcdf")
    cases = [
        ([str(tmp_path / "missing.nc")], "missing.nc", "no such file"),
        ([str(tmp_path)], "it is a directory"),
        ([str(text)], "notes.nc", "not a NetCDF result file"),
        ([str(no_time)], "no_time.nc", "no 'time' dimension"),
        ([str(run_file), str(tmp_path / "missing.nc")], "missing.nc"),  # second file checked before drawing
    ]
    for files, *fragments in cases:
        _user_error(capsys, main(["plot", *files, "-o", str(out)]), *fragments)
        assert not out.exists()  # nothing written for a bad input
    _user_error(capsys, main(["plot", str(run_file), "-o", str(out), "--figures", "thrust,trust"]), "'trust'")
    _user_error(capsys, main(["plot", str(run_file), "-o", str(out), "--label", "a", "--label", "b"]), "--label")
    _user_error(capsys, main(["plot", str(run_file), "-o", str(out), "--dpi", "0"]), "--dpi")
    assert not out.exists()
    _user_error(capsys, main(["plot", str(run_file), "-o", str(text)]), "not a directory")
    assert main(["plot"]) == 2  # argparse: RUN.nc required


# ---------------------------------------------------------------- the paper's layouts


def test_paper_figures_example_uses_es_plot(run, monkeypatch, tmp_path):
    monkeypatch.syspath_prepend(str(REPO / "examples"))
    pf = importlib.import_module("paper_figures")
    fig6 = pf.fig6(run)
    assert len(fig6.axes) == 1 + 1 + 3 + 3  # (a) dR, (b) libration, (c) omega x/y/z, (d) omega_dot x/y/z
    assert fig6.axes[1].get_ylabel() == "libration angle (deg)"
    assert len(fig6.axes[1].get_lines()) == 1  # tether 0
    fig12 = pf.fig12({"0": run, "30": synthetic_run(seed=5)})
    assert [ax.get_title(loc="left")[:3] for ax in fig12.axes if ax.get_title(loc="left")] == ["(a)", "(b)", "(c)", "(d)"]
    assert len(pf.fig10({"0": run}).axes) == 3
    for stem, build, labels, single in pf.PAPER_FIGURES:
        build(run) if single else build({label: run for label in labels})
