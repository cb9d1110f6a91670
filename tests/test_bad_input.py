"""Bad configs and command lines: exit status 2, one ``error:`` line naming the key, nothing written.

Everything runs in-process through ``esail_jax.cli.main`` with the engine
replaced by a tripwire (any call to ``simulate`` or ``write_dataset`` fails
the test), so no case may get as far as a simulation or an output file, and
no compile is needed.
"""

import math
import os
import pathlib
import string

import pytest
import tomli_w
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from esail_jax import config as C
from esail_jax.cli import main

import esail_jax._io.results as RESULTS
import esail_jax._drivers.simulate as SIMULATE


@pytest.fixture(autouse=True)
def tripwire(monkeypatch):
    """Fail loudly if a command reaches the simulation or writes a result."""

    def reached(*args, **kwargs):
        raise AssertionError("a bad input reached the simulation")

    monkeypatch.setattr(SIMULATE, "simulate", reached)
    monkeypatch.setattr(RESULTS, "write_dataset", reached)


def refused(capsys, argv, *fragments):
    """Run ``esail argv``: exit 2, stdout empty, stderr one ``error:`` line containing each fragment."""
    rc = main(argv)
    out, err = capsys.readouterr()
    assert rc == 2, (argv, out, err)
    assert out == "", out
    assert "Traceback" not in err and err.startswith("error: ") and err.count("\n") == 1, err
    for fragment in fragments:
        assert fragment in err, (fragment, err)
    return err


def _write(folder, text, name="bad.toml"):
    path = folder / name
    path.write_text(text, encoding="utf-8")
    return path


def _nothing_written(folder, config):
    """Only the config file in the folder: no output, no temporary file."""
    assert sorted(p.name for p in folder.iterdir()) == [config.name]


# ---------------------------------------------------------------- bad configs (TOML files)

BIG = "1" + "0" * 400  # a TOML integer far beyond float range


BAD_TOML = [
    # (id, TOML text, fragments the one-line message must contain)
    ("typo key", "[main_tether]\nlenght = 5.0\n", ["main_tether.lenght", "did you mean 'main_tether.length'"]),
    ("typo section", "[hubb]\nmass = 1.0\n", ["unknown section 'hubb'", "did you mean 'hub'"]),
    ("key in wrong section", "[hub]\ncount = 3\n", ["hub.count", "main_tether.count"]),
    ("top-level key", "mass = 3.0\n", ["'mass'", "hub.mass"]),
    ("section not a table", "hub = 5\n", ["section 'hub'", "table"]),
    ("string for number", "[hub]\nmass = 'heavy'\n", ["hub.mass", "expected a number"]),
    ("bool for number", "[hub]\nmass = true\n", ["hub.mass", "bool"]),
    ("number for bool", "[environment]\ngravity = 1\n", ["environment.gravity", "true or false"]),
    ("number for string", "[solver]\nmethod = 5\n", ["solver.method", "string"]),
    ("array for number", "[main_tether]\nlength = [1.0, 2.0]\n", ["main_tether.length", "list"]),
    ("table for number", "[hub]\nmass = { value = 3 }\n", ["hub.mass", "dict"]),
    ("date for number", "[output]\nduration = 1979-05-27\n", ["output.duration", "date"]),
    ("nan", "[main_tether]\nlength = nan\n", ["main_tether.length", "finite"]),
    ("inf", "[hub]\nspin_rate = inf\n", ["hub.spin_rate", "finite"]),
    ("-inf", "[control]\ngain_hub = -inf\n", ["control.gain_hub", "finite"]),
    ("huge integer", f"[hub]\nmass = {BIG}\n", ["hub.mass", "too large"]),
    ("negative hub mass", "[hub]\nmass = -5.0\n", ["hub.mass = -5.0", "must be > 0"]),
    ("zero hub mass", "[hub]\nmass = 0\n", ["hub.mass = 0", "must be > 0"]),
    ("negative remote-unit mass", "[remote_unit]\nmass = -0.1\n", ["remote_unit.mass", "must be >= 0"]),
    ("zero hub radius", "[hub]\nradius = 0.0\n", ["hub.radius", "must be > 0"]),
    ("negative hub height", "[hub]\nheight = -1.0\n", ["hub.height", "must be > 0"]),
    ("zero tether length", "[main_tether]\nlength = 0.0\n", ["main_tether.length", "must be > 0"]),
    ("negative aux length", "[aux_tether]\nlength = -3.0\n", ["aux_tether.length", "must be > 0"]),
    ("negative linear density", "[main_tether]\nlinear_density = -1e-5\n", ["main_tether.linear_density", "> 0"]),
    ("zero Young's modulus", "[aux_tether]\nyoungs_modulus = 0\n", ["aux_tether.youngs_modulus", "> 0"]),
    ("zero main elements", "[main_tether]\nelements = 0\n", ["main_tether.elements", "[1, 400]"]),
    ("zero aux elements", "[aux_tether]\nelements = 0\n", ["aux_tether.elements", "[1, 400]"]),
    ("fractional count", "[main_tether]\ncount = 2.5\n", ["main_tether.count", "integer"]),
    ("zero tethers", "[main_tether]\ncount = 0\n", ["main_tether.count", "[1, 64]"]),
    ("aux ring of 2 tethers", "[main_tether]\ncount = 2\n",
     ["main_tether.count = 2", "aux_tether.enabled", "at least 3"]),
    ("sail angle > 180", "[attitude]\nsail_angle_deg = 180.5\n", ["attitude.sail_angle_deg", "[-180, 180]"]),
    ("sail angle < -180", "[attitude]\nsail_angle_deg = -270\n", ["attitude.sail_angle_deg", "[-180, 180]"]),
    ("unknown configuration", "[attitude]\nconfiguration = 'IV'\n", ["attitude.configuration", "'III'"]),
    ("spin-plane offset", "[attitude]\nspin_plane_offset = 5e3\n", ["attitude.spin_plane_offset", "[-1000, 1000]"]),
    ("unknown solver", "[solver]\nmethod = 'rk5'\n", ["solver.method = 'rk5'", "'dopri8'"]),
    ("solver case", "[solver]\nmethod = 'Dopri8'\n", ["solver.method", "did you mean 'dopri8'"]),
    ("unknown mass matrix", "[main_tether]\nmass_matrix = 'diagonal'\n", ["main_tether.mass_matrix", "'lumped'"]),
    ("unknown initial state", "[initial]\nstate = 'relaxed'\n", ["initial.state", "'equilibrium'"]),
    ("unknown control mode", "[control]\nmode = 'remote'\n", ["control.mode", "'hub+remote'"]),
    ("unknown tension model", "[solver]\ntension_model = 'soft'\n", ["solver.tension_model", "'smooth'"]),
    ("rtol zero", "[solver]\nrtol = 0.0\n", ["solver.rtol", "(0, 1)"]),
    ("rtol one", "[solver]\nrtol = 1.0\n", ["solver.rtol", "(0, 1)"]),
    ("zero max steps", "[solver]\nmax_steps = 0\n", ["solver.max_steps", "[1, 1e+12]"]),
    ("fixed steps too few", "[solver]\nadaptive = false\ndt0 = 1e-4\nmax_steps = 1000\n",
     ["solver.max_steps = 1000", "solver.adaptive = false", "5.4e+08"]),
    ("dt0 beyond the run", "[solver]\ndt0 = 100.0\n[output]\nduration = 10.0\nsave_interval = 1.0\n",
     ["solver.dt0 = 100.0", "output.duration = 10.0"]),
    ("zero duration", "[output]\nduration = 0.0\n", ["output.duration", "must be > 0"]),
    ("save interval beyond the run", "[output]\nduration = 30.0\n",
     ["output.save_interval = 60.0", "output.duration = 30.0"]),
    ("zero checkpoint interval", "[output]\ncheckpoint_interval = 0.0\n", ["output.checkpoint_interval", "> 0"]),
    ("zero sun distance", "[environment]\nsun_distance_au = 0\n", ["environment.sun_distance_au", "(0, 100]"]),
    ("negative electron density", "[environment]\nelectron_density_1au = -1.0\n",
     ["environment.electron_density_1au", "> 0"]),
    ("negative hub gain", "[control]\nmode = 'hub'\ngain_hub = -2.0\n", ["control.gain_hub = -2.0", "must be >= 0"]),
    ("negative remote gain", "[control]\ngain_remote = -1\n", ["control.gain_remote", "must be >= 0"]),
    ("zero torque limit", "[control]\nmax_torque = 0.0\n", ["control.max_torque", "must be > 0"]),
    ("negative force limit", "[control]\nmax_force = -0.01\n", ["control.max_force", "must be > 0"]),
    ("negative control start", "[control]\nstart = -1.0\n", ["control.start", "must be >= 0"]),
    ("control starts after the run", "[control]\nmode = 'hub'\ngain_hub = 2.0\nstart = 54000.0\n",
     ["control.start = 54000.0", "output.duration = 54000.0", "after the run ends"]),
    ("control stops before it starts", "[control]\nmode = 'hub'\nstart = 100.0\nstop = 50.0\n",
     ["control.stop = 50.0", "control.start = 100.0"]),
    ("empty control window", "[control]\nmode = 'hub'\nstart = 100.0\nstop = 100.0\n",
     ["control.stop = 100.0", "must be > control.start"]),
    ("deployment reels in", "[deployment]\nenabled = true\ninitial_length = 5000.0\nfinal_length = 1000.0\n",
     ["deployment.final_length = 1000.0", "deployment.initial_length = 5000.0", "deployment.speed = 0.5"]),
    ("deployment without speed", "[deployment]\nenabled = true\nspeed = 0.0\n",
     ["deployment.speed = 0.0", "deployment.final_length = 10000.0", "must be > 0"]),
    ("negative deployment speed", "[deployment]\nspeed = -0.5\n", ["deployment.speed", "must be >= 0"]),
    ("zero initial length", "[deployment]\ninitial_length = 0.0\n", ["deployment.initial_length", "> 0"]),
    ("deployment after the run", "[deployment]\nenabled = true\nstart = 6e4\n",
     ["deployment.start = 60000.0", "output.duration", "after the run ends"]),
]


@pytest.mark.parametrize("text, fragments", [c[1:] for c in BAD_TOML], ids=[c[0] for c in BAD_TOML])
def test_bad_config_file_is_refused_before_any_simulation(tmp_path, capsys, text, fragments):
    path = _write(tmp_path, text)
    refused(capsys, ["run", str(path), "-o", str(tmp_path / "out.nc"), "--no-progress"], *fragments)
    _nothing_written(tmp_path, path)
    refused(capsys, ["check", str(path)], *fragments)


def test_there_are_at_least_30_distinct_bad_configs():
    assert len({text for _, text, _ in BAD_TOML}) == len(BAD_TOML) >= 30


# ---------------------------------------------------------------- bad files


def test_missing_config_file(tmp_path, capsys):
    refused(capsys, ["run", str(tmp_path / "nope.toml"), "-o", str(tmp_path / "o.nc")],
            "cannot read config", "nope.toml")
    assert list(tmp_path.iterdir()) == []


def test_config_is_a_directory(tmp_path, capsys):
    refused(capsys, ["check", str(tmp_path)], "cannot read config", str(tmp_path))


def test_unreadable_config_file(tmp_path, capsys, monkeypatch):
    path = _write(tmp_path, "[hub]\nmass = 1.0\n")
    path.chmod(0)
    real = pathlib.Path.read_text

    def denied(self, *args, **kwargs):  # root reads a mode-000 file anyway: deny it explicitly
        if self == path:
            raise PermissionError(13, "Permission denied", str(self))
        return real(self, *args, **kwargs)

    monkeypatch.setattr(pathlib.Path, "read_text", denied)
    refused(capsys, ["run", str(path), "-o", str(tmp_path / "o.nc")], "cannot read config", "Permission denied")
    _nothing_written(tmp_path, path)


@pytest.mark.parametrize("content, fragments", [
    (b"\x89PNG\r\n\x1a\n\x00\x00\xff\xfe", ["not a UTF-8 TOML file"]),
    (b'{"hub": {"mass": 1000.0}}', ["invalid TOML"]),
    (b"[hub]\nmass = = 3\n", ["invalid TOML", "line 2"]),
    (b"[hub\nmass = 3\n", ["invalid TOML"]),
    (b"[hub]\nmass = 3\n[hub]\nradius = 1\n", ["invalid TOML"]),  # a table defined twice
    (b"[hub]\nmass = " + b"9" * 5000 + b"\n", ["invalid TOML"]),  # longer than Python converts
], ids=["binary", "json", "syntax", "unclosed", "duplicate-table", "5000-digit-int"])
def test_non_toml_file(tmp_path, capsys, content, fragments):
    path = tmp_path / "bad.toml"
    path.write_bytes(content)
    refused(capsys, ["run", str(path), "-o", str(tmp_path / "o.nc")], "bad.toml", *fragments)
    _nothing_written(tmp_path, path)


# ---------------------------------------------------------------- bad command lines


@pytest.mark.parametrize("override, fragments", [
    ("main_tether.lenght=5", ["main_tether.lenght", "did you mean 'main_tether.length'"]),
    ("mian_tether.length=5", ["did you mean 'main_tether.length'"]),
    ("hub.mass", ["bad override 'hub.mass'", "section.key=value"]),
    ("=5", ["section.key=value"]),
    ("hub=5", ["'hub' is not a 'section.key' name"]),
    ("hub.mass.kg=5", ["'hub.mass.kg' is not a 'section.key' name"]),
    ("hub.mass=heavy", ["hub.mass = 'heavy'", "expected a number"]),
    ("hub.mass=", ["hub.mass", "expected a number"]),
    ("hub.mass=nan", ["hub.mass", "finite"]),
    ("hub.mass=-1", ["hub.mass = -1", "must be > 0"]),
    ("main_tether.count=2.5", ["main_tether.count", "integer"]),
    ("main_tether.elements=0", ["main_tether.elements", "[1, 400]"]),
    ("environment.gravity=maybe", ["environment.gravity", "true/false"]),
    ("solver.method=rk45", ["solver.method = 'rk45'", "'dopri8'"]),
    ("solver.method=euler", ["solver.method = 'euler' with solver.adaptive = true", "no error estimate"]),
    ("attitude.sail_angle_deg=1e3", ["attitude.sail_angle_deg", "[-180, 180]"]),
    ("control.gain_remote=-3", ["control.gain_remote", "must be >= 0"]),
    ("output.duration=1e400", ["output.duration", "finite"]),
])
def test_bad_set_override(tmp_path, capsys, override, fragments):
    refused(capsys, ["run", "--set", override, "-o", str(tmp_path / "o.nc")], *fragments)
    assert list(tmp_path.iterdir()) == []


def test_override_makes_an_inconsistent_config(tmp_path, capsys):
    path = _write(tmp_path, "[control]\nmode = 'hub'\nstart = 100.0\n")
    refused(capsys, ["run", str(path), "--set", "output.duration=50", "--set", "output.save_interval=10",
                     "-o", str(tmp_path / "o.nc")], "control.start = 100.0", "output.duration = 50.0")
    _nothing_written(tmp_path, path)


def test_output_in_a_missing_directory(tmp_path, capsys):
    refused(capsys, ["run", "-o", str(tmp_path / "missing" / "run.nc")], "cannot write output", "does not exist")
    assert list(tmp_path.iterdir()) == []


def test_output_is_a_directory(tmp_path, capsys):
    refused(capsys, ["run", "-o", str(tmp_path)], "cannot write output", "it is a directory")


def test_output_below_a_file(tmp_path, capsys):
    blocker = _write(tmp_path, "x", name="file")
    refused(capsys, ["run", "-o", str(blocker / "run.nc")], "cannot write output", "is not a directory")


def _deny_writes(monkeypatch, denied):
    """As root, os.access grants writes to read-only folders and files; make it answer as for a user."""
    import esail_jax.cli as cli

    real = os.access

    def access(path, mode, *args, **kwargs):
        if os.fspath(path) in denied and mode & os.W_OK:
            return False
        return real(path, mode, *args, **kwargs)

    monkeypatch.setattr(cli.os, "access", access)


def test_output_in_a_read_only_directory(tmp_path, capsys, monkeypatch):
    folder = tmp_path / "ro"
    folder.mkdir()
    folder.chmod(0o555)
    try:
        if os.access(folder, os.W_OK):
            _deny_writes(monkeypatch, {str(folder)})
        refused(capsys, ["run", "-o", str(folder / "run.nc")], "cannot write output", "is not writable")
        assert list(folder.iterdir()) == []
    finally:
        folder.chmod(0o755)


def test_read_only_existing_output_file(tmp_path, capsys, monkeypatch):
    target = _write(tmp_path, "old result", name="run.nc")
    target.chmod(0o444)
    if os.access(target, os.W_OK):
        _deny_writes(monkeypatch, {str(target)})
    refused(capsys, ["run", "-o", str(target)], "cannot write output", "the file is not writable")
    assert target.read_text() == "old result"  # untouched


@pytest.mark.parametrize("argv", [
    ["frobnicate"], [], ["check"], ["run", "--frobnicate"], ["run", "a.toml", "b.toml"],
    ["run", "--set"], ["plot"], ["check", "a.toml", "--set"],
])
def test_argparse_errors_exit_2_without_traceback(capsys, argv):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "error:" in err and "Traceback" not in err


def test_plot_of_a_missing_run_file(tmp_path, capsys):
    refused(capsys, ["plot", str(tmp_path / "run.nc"), "-o", str(tmp_path / "figs")],
            "cannot read run file", "run.nc")
    assert list(tmp_path.iterdir()) == []


# ---------------------------------------------------------------- properties: random garbage

KEYS = [dotted for dotted, _ in C.iter_keys()]
_scalars = st.one_of(
    st.text(max_size=20),
    st.booleans(),
    st.integers(min_value=-(10**30), max_value=10**30),
    st.integers(min_value=10**320, max_value=10**330),  # beyond float range
    st.floats(allow_nan=True, allow_infinity=True),
)
GARBAGE = st.one_of(
    _scalars,
    st.lists(_scalars, max_size=3),
    st.dictionaries(st.text(string.ascii_lowercase, min_size=1, max_size=5), _scalars, max_size=2),
)
PROPERTY = settings(max_examples=75, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])


def _check_outcome(capsys, argv, dotted):
    """``esail check``: accepted (0, resolved TOML on stdout) or refused (2, one line naming the key)."""
    rc = main(argv)
    out, err = capsys.readouterr()
    assert rc in (0, 2), (rc, err)
    assert "Traceback" not in err
    if rc == 2:
        assert out == "" and err.startswith("error: ") and err.count("\n") == 1, err
        assert dotted in err, err
    else:
        return C.load_config_text(out)


@PROPERTY
@given(dotted=st.sampled_from(KEYS), value=GARBAGE)
@example(dotted="main_tether.radius", value=1.3407807929942597e154)  # radius**2 overflowed the density check
def test_garbage_value_in_a_file_is_accepted_or_refused_naming_the_key(tmp_path, capsys, dotted, value):
    section, name = dotted.split(".")
    path = tmp_path / "garbage.toml"
    path.write_text(tomli_w.dumps({section: {name: value}}), encoding="utf-8")
    cfg = _check_outcome(capsys, ["check", str(path)], dotted)
    if cfg is not None:  # accepted: the value was valid and is kept
        key = C.SCHEMA[section][name]
        assert cfg[dotted] == (key.kind(value) if key.kind in (int, float) else value)


@PROPERTY
@given(dotted=st.sampled_from(KEYS), raw=st.text(max_size=25).filter(lambda t: "\x00" not in t))
def test_garbage_override_is_accepted_or_refused_naming_the_key(tmp_path, capsys, dotted, raw):
    path = tmp_path / "empty.toml"
    path.write_text("", encoding="utf-8")
    _check_outcome(capsys, ["check", str(path), "--set", f"{dotted}={raw}"], dotted)


def _outside(key):
    """Finite numbers outside a key's range."""
    parts = []
    if key.lo is not None:
        parts.append(st.floats(max_value=key.lo, exclude_max=not key.lo_open, allow_nan=False, allow_infinity=False))
    if key.hi is not None:
        parts.append(st.floats(min_value=key.hi, exclude_min=not key.hi_open, allow_nan=False, allow_infinity=False))
    return st.one_of(parts)


RANGED = [d for d, k in C.iter_keys() if k.kind is float and (k.lo is not None or k.hi is not None)]


@PROPERTY
@given(data=st.data(), dotted=st.sampled_from(RANGED))
def test_out_of_range_number_is_refused_with_the_range(tmp_path, capsys, data, dotted):
    section, name = dotted.split(".")
    key = C.SCHEMA[section][name]
    value = data.draw(_outside(key))
    err = refused(capsys, ["run", "--set", f"{dotted}={value!r}", "-o", str(tmp_path / "o.nc")], dotted)
    assert key.range_text() in err
    assert not (tmp_path / "o.nc").exists()


@PROPERTY
@given(section=st.sampled_from(list(C.SCHEMA)),
       name=st.text(string.ascii_lowercase + "_", min_size=1, max_size=15))
def test_unknown_key_is_refused_naming_it(tmp_path, capsys, section, name):
    if name in C.SCHEMA[section]:
        return
    path = tmp_path / "unknown.toml"
    path.write_text(tomli_w.dumps({section: {name: 1.0}}), encoding="utf-8")
    refused(capsys, ["check", str(path)], f"unknown key '{section}.{name}'")


def test_non_finite_values_are_refused_for_every_float_key(tmp_path, capsys):
    floats = [d for d, k in C.iter_keys() if k.kind is float]
    for dotted in floats:
        for value in (math.nan, math.inf, -math.inf):
            refused(capsys, ["check", str(_write(tmp_path, "")), "--set", f"{dotted}={value}"], dotted, "finite")
