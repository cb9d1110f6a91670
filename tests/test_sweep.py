"""Batched sweeps (esail_jax._drivers.sweep): validation, batching, devices, a Dask cluster, the CLI.

One small structure (3 tethers x 2 elements, 200 m, aux ring, Tsit5, 2 s)
and one block shape (``CHUNK`` members) are shared by every test, so the
module compiles the block solve once here (plus one single-run solve for
the reference, one 4-device program in a subprocess); the cluster workers
load the block solve from a persistent compilation cache the module fills.
"""

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
import xarray as xr

import esail_jax as es
from esail_jax._drivers.sweep import block as sweep_block
from esail_jax._drivers.sweep import dataset as sweep_dataset
from esail_jax._drivers.sweep import devices as sweep_devices
from esail_jax.cli import main
from esail_jax.config import ConfigError

REPO = Path(__file__).resolve().parents[1]
CHUNK = 4
BASE = {
    "main_tether.count": 3, "main_tether.elements": 2, "main_tether.length": 200.0,
    "aux_tether.elements": 2, "solver.method": "tsit5", "solver.rtol": 1e-7, "solver.atol": 1e-7,
    "output.duration": 2.0, "output.save_interval": 0.5, "output.progress": False,
    "initial.state": "unstretched",
}
VARY = {"attitude.sail_angle_deg": [0.0, 20.0, 40.0], "hub.spin_rate": [0.004, 0.006]}
SMOOTH = ("hub_omega_b", "thrust_b", "spin_rate", "tension_main", "energy")  # nutation ~1e-8: arccos noise


@pytest.fixture(scope="module")
def cfg():
    return es.default_config().replace(**BASE)


@pytest.fixture(scope="module")
def result(cfg):
    """6 members (3 angles x 2 spin rates) in blocks of 4: the second block is padded."""
    return es.sweep(cfg, VARY, chunk_size=CHUNK, devices=jax.local_devices()[:1])


# --------------------------------------------------------------------------
# Validation: refused before anything is compiled


@pytest.fixture
def no_compile(monkeypatch):
    def refuse(*a, **k):
        raise AssertionError("compiled before validating")

    monkeypatch.setattr(sweep_devices, "solve_block", refuse)
    monkeypatch.setattr(sweep_devices, "_sharded", refuse)


@pytest.mark.parametrize(
    ("vary", "fragments"),
    [
        ({"main_tether.lenght": [1.0]}, ["main_tether.lenght", "main_tether.length"]),
        ({"main_tether.count": [3, 4]}, ["main_tether.count", "structural"]),
        ({"main_tether.elements": [2, 3]}, ["main_tether.elements", "structural"]),
        ({"solver.method": ["tsit5", "dopri5"]}, ["solver.method", "structural"]),
        ({"output.duration": [1.0, 2.0]}, ["output.duration", "structural"]),
        ({"hub.mass": []}, ["hub.mass", "empty"]),
        ({"hub.mass": 5.0}, ["hub.mass", "list"]),
        ({"hub.mass": [100.0, "heavy"]}, ["hub.mass", "'heavy'", "number"]),
        ({"hub.mass": [100.0, -1.0]}, ["hub.mass", "-1.0", "> 0"]),
        ({"attitude.sail_angle_deg": [10.0, 200.0]}, ["attitude.sail_angle_deg", "200", "[-180, 180]"]),
        ({"solver.rtol": [1e-6, 1e-8]}, ["solver.rtol", "independent"]),
        ({"solver.constraint_tolerance": [1e-9, 1e-8]}, ["solver.constraint_tolerance", "no effect"]),
        ({}, ["at least one"]),
    ],
)
def test_bad_sweep_refused_before_compiling(cfg, no_compile, vary, fragments):
    with pytest.raises(ConfigError) as err:
        es.sweep(cfg, vary)
    for fragment in fragments:
        assert fragment in str(err.value), str(err.value)


def test_zip_needs_equal_lengths(cfg, no_compile):
    with pytest.raises(ConfigError, match="hub.mass has 2, hub.radius has 3"):
        es.sweep(cfg, {"hub.mass": [1.0, 2.0], "hub.radius": [1.0, 2.0, 3.0]}, zip=True)


def test_cross_key_checks_apply_per_member(cfg, no_compile):
    # control.stop < control.start is only wrong in combination: member 1 of the zip.
    with pytest.raises(ConfigError, match=r"control.stop = 1.0.*sweep member 1"):
        es.sweep(cfg, {"control.start": [0.0, 1.5], "control.stop": [1.0, 1.0]}, zip=True)


def test_plan_product_order_and_zip(cfg):
    plan = es.plan_sweep(cfg, VARY)
    assert plan.values == tuple((a, w) for a in VARY["attitude.sail_angle_deg"] for w in VARY["hub.spin_rate"])
    np.testing.assert_array_equal(plan.params.spin_rate, [0.004, 0.006] * 3)
    np.testing.assert_allclose(plan.params.sail_angle, np.radians([0, 0, 20, 20, 40, 40]), rtol=0, atol=1e-15)
    zipped = es.plan_sweep(cfg, {"hub.mass": [1.0, 2.0], "hub.radius": [3.0, 4.0]}, zip=True)
    assert zipped.values == ((1.0, 3.0), (2.0, 4.0))


def test_memory_budget_sets_chunk(cfg):
    plan = es.plan_sweep(cfg, {"hub.mass": list(np.linspace(500.0, 1500.0, 40))})
    one = sweep_devices.member_bytes(plan.structure, len(plan.ts))
    assert sweep_devices.block_size(plan, None, 10.5 * one, 1) == 10
    assert sweep_devices.block_size(plan, None, None, 4) == 10  # 40 members over 4 devices
    with pytest.raises(ConfigError, match="memory_budget"):
        sweep_devices.block_size(plan, None, 0.5 * one, 1)


def test_status_masking_per_member(cfg):
    """Synthetic block outputs: each member truncated (NaN) after its own t_end, statuses mapped."""
    plan = es.plan_sweep(cfg, {"hub.mass": [100.0, 200.0, 300.0, 400.0]})
    t = len(plan.ts)
    obs = {"energy": np.ones((4, t)), "thrust_b": np.ones((4, t, 3))}
    obs["energy"][3, 2] = np.nan  # member 3: ok from the solver, non-finite observable at ts[2]
    t_end = np.array([2.0, 1.0, 0.7, 2.0])
    codes = np.array([0, 1, 2, 0])
    ds = sweep_dataset.sweep_dataset(plan, sweep_block.BlockResult(obs, t_end, codes, np.full(4, 9)), 4, 1, 0.0)
    assert list(ds.status.values) == ["ok", "max_steps", "nonfinite", "nonfinite"]
    kept = np.isfinite(ds.energy.values).sum(axis=1)
    assert list(kept) == [t, 3, 2, 2]  # ts = 0, 0.5, ..., 2.0
    assert np.isfinite(ds.thrust_b.values[1, :3]).all() and np.isnan(ds.thrust_b.values[1, 3:]).all()
    assert "max_steps" in ds.message.values[1] and "t = 1" in ds.message.values[1]


# --------------------------------------------------------------------------
# One compiled sweep


@pytest.mark.slow
def test_dataset_layout(result, cfg):
    ds = result
    assert ds.sizes["sweep"] == 6 and ds.sizes["time"] == 5
    np.testing.assert_array_equal(ds["attitude.sail_angle_deg"].values, [0, 0, 20, 20, 40, 40])
    np.testing.assert_array_equal(ds["hub.spin_rate"].values, [0.004, 0.006] * 3)
    assert ds.thrust_b.dims == ("sweep", "time", "axis")
    assert list(ds.status.values) == ["ok"] * 6
    np.testing.assert_allclose(ds.t_end.values, 2.0, rtol=1e-12)
    assert json.loads(ds.attrs["vary"]) == {k: [r[i] for r in es.plan_sweep(cfg, VARY).values]
                                            for i, k in enumerate(VARY)}
    assert ds.attrs["chunk_size"] == CHUNK and ds.attrs["mode"] == "shared"
    assert ds.attrs["method"] == "tsit5" and ds.attrs["method_reason"].startswith("as set by")
    assert np.all(np.isfinite(ds.energy.values))
    # The members differ where they should: the initial spin rate is the varied one.
    np.testing.assert_allclose(ds.hub_omega_b.isel(time=0, axis=0).values, [0.004, 0.006] * 3, rtol=1e-9)


@pytest.mark.slow
def test_member_matches_single_run(result, cfg):
    """Member 3 (20 deg, 0.006 rad/s) against es.simulate of the same config.

    The block takes its own (shared) steps, so agreement is to the
    integration tolerance, not bitwise: relative 1e-5 of each variable's
    scale (rtol = atol = 1e-7 per step over ~10^2 steps).
    """
    single = es.simulate(cfg.replace(**{"attitude.sail_angle_deg": 20.0, "hub.spin_rate": 0.006}))
    assert single.attrs["status"] == "ok"
    member = result.isel(sweep=3)
    for name in SMOOTH:
        a, b = member[name].values, single[name].values
        scale = np.max(np.abs(b)) + 1e-30
        assert np.max(np.abs(a - b)) <= 1e-5 * scale, name
    # and it is not the neighbour: members really are different runs
    other = result.isel(sweep=2)
    assert np.max(np.abs(other.hub_omega_b.values - single.hub_omega_b.values)) > 1e-4


@pytest.mark.slow
def test_results_depend_only_on_the_block(result, cfg):
    """Members 4, 5 (block 2, padded) swept alone give bitwise the same numbers: padding never leaks."""
    alone = es.sweep(cfg, {"attitude.sail_angle_deg": [40.0], "hub.spin_rate": [0.004, 0.006]},
                     chunk_size=CHUNK, devices=jax.local_devices()[:1])
    for name in SMOOTH:
        np.testing.assert_array_equal(alone[name].values, result[name].values[4:], err_msg=name)


@pytest.mark.slow
def test_failed_member_does_not_lose_the_others(result, cfg):
    """A member whose tether stiffness is NaN (injected past validation) is frozen; the others finish."""
    plan = es.plan_sweep(cfg, {"attitude.sail_angle_deg": [0.0, 20.0, 40.0, 0.0]})
    stiffness = np.array(plan.params.main_youngs_modulus)
    stiffness[1] = np.nan
    params = eqx.tree_at(lambda p: p.main_youngs_modulus, plan.params, stiffness)
    starts = sweep_block.block_starts(plan.structure, plan.options, params, plan.controls)
    out = jax.tree.map(np.asarray, sweep_block.solve_block(plan.structure, plan.options, "shared", params, plan.controls,
                                                  jnp.asarray(plan.ts), starts))
    t_end, codes = out.t_end, out.code
    assert list(codes) == [0, 2, 0, 0]
    assert t_end[1] < 1e-6 and np.all(t_end[[0, 2, 3]] == 2.0)
    ds = sweep_dataset.sweep_dataset(plan, out, CHUNK, 1, 0.0)
    assert list(ds.status.values) == ["ok", "nonfinite", "ok", "ok"]
    assert np.isnan(ds.energy.values[1, 1:]).all()
    # The survivors still agree with the clean sweep to the integration tolerance (their steps differ).
    # Tensions are EA x strain, a difference of positions: a position error of rtol x 1 km = 1e-5 m
    # over a 250 m element is 4e-8 of strain against ~2e-5 (measured 2.4e-4 relative): 1e-3 for them.
    for i, j in ((0, 0), (2, 4), (3, 0)):  # plan members (0, 40, 0 deg) -> module sweep members
        for name in SMOOTH:
            b = result[name].values[j]
            tol = 1e-3 if name.startswith("tension") else 1e-5
            assert np.max(np.abs(ds[name].values[i] - b)) <= tol * (np.max(np.abs(b)) + 1e-30), name


@pytest.mark.slow
def test_slack_member_is_reported_slack(result, cfg):
    """The single run's failure checks apply to every member: with no spin, thrust or gravity nothing
    stretches the tethers, so their tension stays exactly 0 (measured: 0 at every save but a 3e-14 N
    round-off at t = 0) and solver.slack_time = 0.75 s stops those members at the save of t = 1 s,
    while the spinning ones are taut from the first save on (tension ~6e-4 N at 0.5 s). Same block
    shape as the module sweep, so nothing compiles anew."""
    still = cfg.replace(**{"solver.slack_time": 0.75, "environment.thrust": False, "environment.gravity": False})
    ds = es.sweep(still, {"hub.spin_rate": [0.004, 0.0, 0.006, 0.0]}, chunk_size=CHUNK)
    assert list(ds.status.values) == ["ok", "slack", "ok", "slack"]
    for i in (1, 3):
        msg = ds.message.values[i]
        assert "went slack" in msg and "solver.slack_time = 0.75 s" in msg and "still slack at t = 1 s" in msg
        kept = np.isfinite(ds.tension_main_max.values[i, :, 0])
        assert list(kept) == [True, True, True, False, False]  # up to and including the save that failed
    assert np.isfinite(ds.tension_main_max.values[[0, 2]]).all()
    assert np.all(ds.tension_main_max.values[[0, 2], 1:] > 1e-4)


@pytest.mark.slow
def test_netcdf_round_trip(result, tmp_path):
    path = tmp_path / "sweep.nc"
    es.write_dataset(result, path)
    with xr.open_dataset(path, engine="h5netcdf") as back:
        np.testing.assert_array_equal(back.thrust_b.values, result.thrust_b.values)
        assert list(back.status.values) == ["ok"] * 6
        np.testing.assert_array_equal(back["hub.spin_rate"].values, result["hub.spin_rate"].values)


# --------------------------------------------------------------------------
# Every local device, a cluster


_MULTI = textwrap.dedent("""
    import os, sys
    import jax
    import esail_jax as es
    assert len(jax.local_devices()) == 4, jax.local_devices()
    cfg = es.default_config().replace(**{base!r})
    ds = es.sweep(cfg, {vary!r}, chunk_size={chunk})
    assert ds.attrs["devices"] == 4
    es.write_dataset(ds, sys.argv[1])
""")


@pytest.mark.slow
def test_four_devices_equal_one(result, tmp_path):
    """XLA_FLAGS=--xla_force_host_platform_device_count=4: shard_map over the blocks gives the
    one-device numbers. Not bitwise: the sharded program is fused differently by XLA, and the
    rounding difference is amplified in tensions (EA x strain, strain ~1e-6): measured 5e-10 of the
    maximum tension. Checked to 1e-8 of each variable's maximum, three decades below the 1e-5 by
    which two different step sequences differ (test_member_matches_single_run)."""
    out = tmp_path / "multi.nc"
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=4", JAX_PLATFORMS="cpu")
    script = _MULTI.format(base=BASE, vary=VARY, chunk=CHUNK)
    proc = subprocess.run([sys.executable, "-c", script, str(out)], env=env, cwd=REPO,
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    with xr.open_dataset(out, engine="h5netcdf") as multi:
        for name in SMOOTH:
            b = result[name].values
            np.testing.assert_allclose(multi[name].values, b, rtol=0, atol=1e-8 * np.max(np.abs(b)), err_msg=name)
        assert list(multi.status.values) == ["ok"] * 6


_EQUILIBRIUM = textwrap.dedent("""
    import jax
    import numpy as np
    import esail_jax as es
    assert es.use_cpu_cores(2) == 2
    assert len(jax.local_devices()) == 2, jax.local_devices()
    cfg = es.default_config().replace(**{base!r})
    ds = es.sweep(cfg, {{"attitude.sail_angle_deg": [0.0, 20.0, 30.0, 40.0]}}, chunk_size=2)
    assert ds.attrs["devices"] == 2
    assert list(ds.status.values) == ["ok"] * 4, ds.status.values
    start = ds["tension_main"].values[:, 0]
    assert np.all(start > 1e-6), start  # stretched: the root find ran (an unstretched start has none)
    assert np.ptp(ds["thrust_b"].values[:, -1, 0]) > 1e-6  # it enters the run: the members differ
""")


@pytest.mark.slow
def test_equilibrium_starts_on_two_devices():
    """A multi-device sweep of the default start (the spinning equilibrium's root find per member, in
    either mode: both start the same way) runs on two devices. The CPU is split by
    ``use_cpu_cores(2)``. Every member must end ``ok`` from a stretched start (root tensions of
    2.3e-3 N; an unstretched start has none); that sharded blocks give the one-device numbers is
    test_four_devices_equal_one's."""
    env = dict(os.environ, JAX_PLATFORMS="cpu")
    base = dict(BASE, **{"initial.state": "equilibrium"})
    proc = subprocess.run([sys.executable, "-c", _EQUILIBRIUM.format(base=base)], env=env, cwd=REPO,
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]


@pytest.mark.slow
def test_local_dask_cluster_equals_in_process(result, cfg):
    """Two worker processes (LocalCluster, processes=True) run the blocks; results assembled in order.
    The workers inherit the suite's compilation cache (ESAIL_JAX_CACHE, tests/conftest.py), so the second
    loads what the first compiled."""
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(processes=True, n_workers=2, threads_per_worker=1,
                                  dashboard_address=None, host="127.0.0.1") as cluster, \
            distributed.Client(cluster) as client:
        ds = es.sweep(cfg, VARY, chunk_size=CHUNK, cluster=client)
    assert ds.attrs["devices"] == 2
    for name in SMOOTH:
        np.testing.assert_array_equal(ds[name].values, result[name].values, err_msg=name)
    assert list(ds.status.values) == ["ok"] * 6


# --------------------------------------------------------------------------
# Command line


@pytest.fixture
def base_toml(tmp_path, cfg):
    path = tmp_path / "base.toml"
    path.write_text(cfg.to_toml())
    return path


def _user_error(capsys, rc, *fragments):
    _, err = capsys.readouterr()
    assert rc == 2, err
    # config warnings (e.g. Table 1's aux density) may come first; the error is the last line
    assert err.splitlines()[-1].startswith("error: ") and "Traceback" not in err, err
    for fragment in fragments:
        assert fragment in err, err


@pytest.mark.parametrize(
    ("vary", "fragments"),
    [
        (["main_tether.count=3,4"], ["main_tether.count", "structural"]),
        (["hub.mas=1,2"], ["hub.mas", "hub.mass"]),
        (["hub.mass="], ["hub.mass", "empty"]),
        (["hub.mass=1,,2"], ["hub.mass", "empty value"]),
        (["hub.mass=1,heavy"], ["hub.mass", "heavy"]),
        (["hub.mass=1,-5"], ["hub.mass", "-5", "> 0"]),
        (["hub.mass"], ["hub.mass", "expected"]),
    ],
)
def test_cli_bad_vary_exits_2_naming_the_key(base_toml, tmp_path, capsys, no_compile, vary, fragments):
    args = ["sweep", str(base_toml), "-o", str(tmp_path / "o.nc")]
    for v in vary:
        args += ["--vary", v]
    _user_error(capsys, main(args), *fragments)
    assert not (tmp_path / "o.nc").exists()


@pytest.mark.parametrize("cores, fragments", [
    ("two", ("--cpu-cores", "'two'", "whole number")),
    ("0", ("cpu cores = 0", ">= 1")),
    ("2", ("cpu cores = 2", "already started", "before running anything")),  # this process has run JAX
])
def test_cli_cpu_cores_refused_with_reason(base_toml, tmp_path, capsys, no_compile, cores, fragments):
    """Bad counts, and any count once JAX has started (jax.devices() starts it here: the count must
    never change under the tests that follow in this process)."""
    jax.devices()
    args = ["sweep", str(base_toml), "--vary", "hub.spin_rate=0.004,0.005", "--cpu-cores", cores,
            "-o", str(tmp_path / "o.nc")]
    _user_error(capsys, main(args), *fragments)


def test_cli_needs_vary_and_output(base_toml, tmp_path, capsys, no_compile):
    _user_error(capsys, main(["sweep", str(base_toml), "-o", str(tmp_path / "o.nc")]), "--vary")
    _user_error(capsys, main(["sweep", str(base_toml), "--vary", "hub.mass=1,2"]), "--output")


@pytest.mark.slow
def test_cli_sweep_writes_the_dataset(base_toml, tmp_path, capsys, result):
    """Same members and block shape as the module sweep; the file holds them, bitwise the module's
    (the CLI's solve is watched, so Ctrl-C stops it: the same steps plus a host report every 128)."""
    out = tmp_path / "cli.nc"
    rc = main(["sweep", str(base_toml), "--vary", "attitude.sail_angle_deg=0,20,40", "--vary", "hub.spin_rate=0.004,0.006",
               "--chunk-size", str(CHUNK), "-o", str(out)])
    captured = capsys.readouterr()
    assert rc == 0, captured.err
    assert "6 members" in captured.out and "6 ok" in captured.out
    with xr.open_dataset(out, engine="h5netcdf") as ds:
        np.testing.assert_array_equal(ds.thrust_b.values, result.thrust_b.values)
        np.testing.assert_array_equal(ds["attitude.sail_angle_deg"].values, [0, 0, 20, 20, 40, 40])


def test_independent_mode_traces_to_the_same_layout(cfg):
    """mode='independent' (vmap of the single-run solve): traced only (a compile would cost ~20 s)."""
    plan = es.plan_sweep(cfg, {"solver.rtol": [1e-6, 1e-7, 1e-8, 1e-7]}, mode="independent")
    shapes = jax.eval_shape(lambda p, c: sweep_block.block(plan.structure, plan.options, "independent", p, c,
                                                   jnp.asarray(plan.ts),
                                                   sweep_block.block_starts(plan.structure, plan.options, p, c)),
                            plan.params, plan.controls)
    assert shapes.t_end.shape == shapes.code.shape == shapes.steps.shape == (4,)
    assert shapes.observables["thrust_b"].shape == (4, len(plan.ts), 3)
