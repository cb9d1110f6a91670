"""The ``esail`` command line, driven in-process (no simulation runs here, but for one tiny
``esail run`` in a subprocess, which counts XLA's threads)."""

import os
import subprocess
import sys
import types
from pathlib import Path

import pytest

from esail_jax.cli import main
from esail_jax.config import Config, load_config_text

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture
def good_toml(tmp_path):
    path = tmp_path / "good.toml"
    path.write_text('[main_tether]\ncount = 6\nlength = 500.0\n[solver]\nmethod = "tsit5"\n')
    return path


def _assert_user_error(capsys, rc, *fragments):
    out, err = capsys.readouterr()
    assert rc == 2
    assert err.startswith("error: ") and "Traceback" not in err, err
    for fragment in fragments:
        assert fragment in err, err
    return out, err


def test_check_prints_resolved_toml_that_loads_back(good_toml, capsys):
    assert main(["check", str(good_toml)]) == 0
    out, err = capsys.readouterr()
    cfg = load_config_text(out)
    assert cfg == Config(main_tether={"count": 6, "length": 500.0}, solver={"method": "tsit5"})
    assert "hub" in out and "youngs_modulus" in out  # fully resolved, defaults included
    assert "warning: aux_tether" in err  # the Table 1 aux density


def test_check_applies_set_overrides(good_toml, capsys):
    assert main(["check", str(good_toml), "--set", "main_tether.length=7", "--set", "solver.rtol=1e-6"]) == 0
    cfg = load_config_text(capsys.readouterr().out)
    assert cfg.main_tether.length == 7.0 and cfg.solver.rtol == 1e-6


def test_check_typo_key_names_it(tmp_path, capsys):
    path = tmp_path / "typo.toml"
    path.write_text("[main_tether]\nlenght = 5.0\n")
    _assert_user_error(capsys, main(["check", str(path)]), "main_tether.lenght", "main_tether.length")


def test_check_out_of_range_names_key_and_range(tmp_path, capsys):
    path = tmp_path / "range.toml"
    path.write_text("[attitude]\nsail_angle_deg = 181\n")
    _assert_user_error(capsys, main(["check", str(path)]), "attitude.sail_angle_deg", "[-180, 180]")


def test_check_non_toml_file(tmp_path, capsys):
    path = tmp_path / "notes.toml"
    path.write_text("this is not toml\n")
    _assert_user_error(capsys, main(["check", str(path)]), "invalid TOML", "line 1")


def test_check_binary_file(tmp_path, capsys):
    path = tmp_path / "blob.toml"
    path.write_bytes(b"\xff\xfe\x00\x81")
    _assert_user_error(capsys, main(["check", str(path)]), str(path))


def test_check_missing_file(tmp_path, capsys):
    path = tmp_path / "absent.toml"
    _assert_user_error(capsys, main(["check", str(path)]), "absent.toml")


def test_check_directory_as_config(tmp_path, capsys):
    _assert_user_error(capsys, main(["check", str(tmp_path)]), str(tmp_path))


@pytest.mark.parametrize("override", ["main_tether.length", "lengthonly=3", "main_tether.count=2.5", "hub.mas=3"])
def test_bad_set_syntax(good_toml, capsys, override):
    _assert_user_error(capsys, main(["check", str(good_toml), "--set", override]))


def test_run_with_missing_output_directory_fails_before_simulating(tmp_path, capsys):
    target = tmp_path / "missing" / "run.nc"
    imported_before = "esail_jax._drivers.simulate" in sys.modules
    rc = main(["run", "-o", str(target), "--no-progress"])
    _assert_user_error(capsys, rc, "cannot write output", str(target))
    assert not target.exists() and not target.parent.exists()
    assert ("esail_jax._drivers.simulate" in sys.modules) == imported_before


def test_run_bad_config_fails_before_simulating(tmp_path, capsys):
    rc = main(["run", "--set", "hub.mass=-1", "-o", str(tmp_path / "run.nc")])
    _assert_user_error(capsys, rc, "hub.mass")
    assert list(tmp_path.iterdir()) == []


@pytest.fixture
def fake_engine(monkeypatch):
    """Stand-ins for the simulator and writer, recording how they were called."""
    calls = {}

    def simulate(cfg, progress, checkpoint=None, handle_signals=False):
        calls["cfg"], calls["progress"] = cfg, progress
        calls["checkpoint"], calls["handle_signals"] = checkpoint, handle_signals
        return types.SimpleNamespace(attrs=dict(calls.get("attrs", {"status": "ok", "message": "done"})))

    def write_dataset(ds, path):
        Path(path).write_text("netcdf")

    simulate_mod = types.ModuleType("esail_jax._drivers.simulate")
    simulate_mod.simulate = simulate
    results_mod = types.ModuleType("esail_jax._io.results")
    results_mod.write_dataset = write_dataset
    results_mod.summary = lambda ds: f"summary: {ds.attrs['status']}"
    monkeypatch.setitem(sys.modules, "esail_jax._drivers.simulate", simulate_mod)
    monkeypatch.setitem(sys.modules, "esail_jax._io.results", results_mod)
    return calls


def test_run_writes_output_and_prints_summary(tmp_path, fake_engine, capsys):
    target = tmp_path / "run.nc"
    assert main(["run", "-o", str(target), "--set", "output.duration=600", "--no-progress"]) == 0
    assert target.read_text() == "netcdf"
    assert fake_engine["cfg"].output.duration == 600.0 and fake_engine["progress"] is False
    assert fake_engine["checkpoint"] == str(target) + ".ckpt" and fake_engine["handle_signals"] is True
    assert "summary: ok" in capsys.readouterr().out


def test_run_default_output_in_working_directory(tmp_path, fake_engine, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(["run"]) == 0
    assert (tmp_path / "esail_run.nc").exists() and fake_engine["progress"] is True


def test_run_numerical_failure_exits_1_and_keeps_partial_file(tmp_path, fake_engine, capsys):
    fake_engine["attrs"] = {"status": "max_steps_reached", "message": "the solver stopped at t = 12 s"}
    target = tmp_path / "run.nc"
    assert main(["run", "-o", str(target)]) == 1
    out, err = capsys.readouterr()
    assert target.exists() and "summary: max_steps_reached" in out
    assert err.splitlines()[-1].startswith("error: max_steps_reached: the solver stopped at t = 12 s")
    assert "Traceback" not in err


def test_resume_of_a_missing_checkpoint_is_a_usage_error(capsys, tmp_path):
    _assert_user_error(capsys, main(["resume", str(tmp_path / "run.nc.ckpt")]), "run.nc.ckpt")


def test_argparse_errors_return_2(capsys):
    assert main(["frobnicate"]) == 2
    assert main([]) == 2
    assert main(["check"]) == 2
    assert "Traceback" not in capsys.readouterr().err


def test_help_returns_0(capsys):
    assert main(["--help"]) == 0
    assert "check" in capsys.readouterr().out


def _python(tmp_path, *args):
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")])}
    return subprocess.run(
        [sys.executable, *args], capture_output=True, text=True, env=env, cwd=tmp_path, timeout=60,
    )


def test_run_output_check_precedes_the_simulation(tmp_path):
    script = (
        "import sys; import esail_jax._drivers.simulate as s; "
        "s.simulate = lambda *a, **k: sys.exit(99); "
        "from esail_jax.cli import main; "
        "sys.exit(main(['run', '-o', 'missing/run.nc']))"
    )
    proc = _python(tmp_path, "-c", script)
    assert proc.returncode == 2, proc.stderr
    assert "cannot write output" in proc.stderr and "Traceback" not in proc.stderr


def test_module_entry_point_reports_bad_config(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text("[solver]\nmethod = 'rk5'\n")
    proc = _python(tmp_path, "-m", "esail_jax.cli", "check", str(path))
    assert proc.returncode == 2
    assert "solver.method" in proc.stderr and "Traceback" not in proc.stderr
    assert proc.stdout == ""


def test_single_runs_start_xla_with_one_thread_unless_told_otherwise():
    from esail_jax._runtime import threads

    env = {}
    assert threads.for_single_runs(env, {}) == "1" and env == {"NPROC": "1"}
    env = {"NPROC": "2"}
    assert threads.for_single_runs(env, {}) == "2" and env == {"NPROC": "2"}  # the user's choice stands
    env = {}
    assert threads.for_single_runs(env, {"jax": sys}) is None and env == {}  # the backend may have started


@pytest.mark.slow
@pytest.mark.skipif(not Path("/proc/self/task").is_dir(), reason="counts threads in /proc")
def test_esail_run_runs_xla_on_one_thread(tmp_path):
    # XLA:CPU names its intra-op pool's threads 'tf_XLAEigen' and sizes the pool from NPROC:
    # a run of two cores' default would count two (or as many as the cores)
    script = (
        "import glob, sys; from esail_jax.cli import main; "
        "rc = main(['run', '-o', 'run.nc', '--no-progress', '--set', 'main_tether.count=3', "
        "'--set', 'main_tether.elements=1', '--set', 'aux_tether.enabled=false', "
        "'--set', 'output.duration=2', '--set', 'output.save_interval=1']); "
        "names = [open(p).read().strip() for p in glob.glob('/proc/self/task/*/comm')]; "
        "print(rc, names.count('tf_XLAEigen'))"
    )
    env = {k: v for k, v in os.environ.items() if k != "NPROC"}
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, env=env, cwd=tmp_path,
                          timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.split()[-2:] == ["0", "1"], proc.stdout + proc.stderr
