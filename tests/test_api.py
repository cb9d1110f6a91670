"""The package's shape: public names, the parameter table, one integration core, float64.

No compile: everything here is host-side or a trace.
"""

import dataclasses
import math
import pathlib
import subprocess
import sys

import jax
import numpy as np
import pytest

import esail_jax as es
from esail_jax import config as C
from esail_jax._solvers import integrate
from esail_jax._runtime import precision
from esail_jax._model.model import model_from_config
from esail_jax._model.system import Params

PACKAGE = pathlib.Path(es.__file__).parent


def test_public_face_is_the_package_config_and_cli():
    """``ls esail_jax``: the public modules are ``__init__``, ``config`` and ``cli``; the rest is private packages."""
    public = sorted(p.name for p in PACKAGE.iterdir() if not p.name.startswith("_") and p.suffix == ".py")
    assert public == ["cli.py", "config.py"]
    packages = sorted(p.name for p in PACKAGE.iterdir() if p.is_dir() and (p / "__init__.py").exists())
    assert packages == ["_config", "_drivers", "_io", "_model", "_runtime", "_solvers"]


def _private_uses(path):
    """``module: name`` for each private name of another esail_jax module that ``path`` imports or reads.

    Imports (``from .system import _x``, relative ones resolved) and attribute
    reads through an imported module (``config_mod._x``) both count; a
    private *module* of a package (``from .. import _config``) does not.
    """
    import ast

    tree = ast.parse(path.read_text())
    parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
    modules = {}  # local name -> the esail_jax module it is bound to
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            base = parts[: len(parts) - node.level] if node.level else []
            module = ".".join(base + (node.module.split(".") if node.module else []))
            if not module.startswith("esail_jax"):
                continue
            for alias in node.names:
                target = PACKAGE.parent.joinpath(*module.split("."), alias.name)
                if target.with_suffix(".py").exists() or (target / "__init__.py").exists():
                    modules[alias.asname or alias.name] = f"{module}.{alias.name}"
                elif alias.name.startswith("_") and not alias.name.startswith("__"):
                    yield f"{module}: {alias.name}"
    for node in ast.walk(tree):
        if (isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and node.value.id in modules
                and node.attr.startswith("_") and not node.attr.startswith("__")):
            yield f"{modules[node.value.id]}: {node.attr}"


def test_no_module_imports_another_modules_private_name():
    """A name starting with ``_`` is used only in the module that defines it."""
    offenders = [f"{path.relative_to(PACKAGE)} uses {use}" for path in PACKAGE.rglob("*.py")
                 for use in _private_uses(path)]
    assert not offenders, offenders


def test_public_names_resolve():
    for name in es.__all__:
        assert getattr(es, name) is not None, name
    with pytest.raises(AttributeError, match="no attribute 'simulat'"):
        es.simulat  # noqa: B018


def test_check_and_help_do_not_import_jax(tmp_path):
    """``esail check`` and ``esail --help`` import the config only (JAX takes seconds to import)."""
    path = tmp_path / "c.toml"
    path.write_text(es.default_config().to_toml())
    code = (
        "import sys\n"
        "from esail_jax import cli\n"
        "try:\n    cli.main(['--help'])\nexcept SystemExit:\n    pass\n"
        f"assert cli.main(['check', {str(path)!r}]) == 0\n"
        "print('jax' in sys.modules, 'esail_jax._model.system' in sys.modules)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True)
    assert out.stdout.split()[-2:] == ["False", "False"], out.stdout


def test_plot_does_not_import_jax(tmp_path):
    """``esail plot`` reads a result file and draws it with numpy, xarray and matplotlib only."""
    import xarray as xr

    path = tmp_path / "run.nc"
    t = np.linspace(0.0, 100.0, 11)
    xr.Dataset({"spin_rate": ("time", 0.005 + 1e-5 * np.sin(t), {"units": "rad/s"}),
                "hub_spin_rate": ("time", 0.005 + 2e-5 * np.cos(t), {"units": "rad/s"})},
               coords={"time": ("time", t, {"units": "s"})}).to_netcdf(path)
    code = (
        "import sys\n"
        "from esail_jax import cli\n"
        f"assert cli.main(['plot', {str(path)!r}, '-o', {str(tmp_path / 'fig')!r}, '--figures', 'spin_rates']) == 0\n"
        "print('jax' in sys.modules)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True)
    assert out.stdout.split()[-1] == "False", out.stdout
    assert (tmp_path / "fig" / "spin_rates.png").stat().st_size > 1000


def test_every_params_field_is_set_by_one_key_or_derived():
    from esail_jax._model.solar_wind import TABLE_FIELDS

    fields = [f.name for f in Params.__dataclass_fields__.values() if f.name not in TABLE_FIELDS]
    mapped = [field for field, _ in C.PARAM_KEYS.values()] + list(C.FAULT_FIELDS)
    assert sorted(mapped) == sorted(fields)  # each field exactly once (the faults' from their tables)
    assert set(C.DIFFERENTIABLE_KEYS) <= set(C.PARAM_KEYS)
    assert not set(C.STRUCTURAL_KEYS) & set(C.PARAM_KEYS)


def test_default_params_are_the_default_config():
    p, q = Params(), model_from_config(es.default_config()).params
    for name in Params.__dataclass_fields__:
        np.testing.assert_array_equal(getattr(p, name), getattr(q, name), err_msg=name)
    assert float(p.aux_length) == 2 * 10001.0 * math.sin(math.pi / 12)
    assert float(p.sail_angle) == 0.0 and float(p.sun_distance) == 1.495978707e11


def _other_value(key, value):
    """A different value of the same kind, within the key's range (None where none is easy)."""
    if key.choices:
        return next(c for c in key.choices if c != value)
    if key.kind is bool:
        return not value
    if key.kind is int:
        return value + 1
    if key.kind is float:
        base = 1.0 if value is None else value
        new = base * 1.5 if base else 0.5
        if key.hi is not None and new > key.hi:
            new = 0.5 * (base + (key.lo or 0.0))
        return new
    return None


def _shape(model):
    """What compiles: structure, options, saved times and the shapes of the traced parameters."""
    shapes = tuple(np.shape(x) for x in jax.tree.leaves(model.params))
    return model.structure, model.options, tuple(np.asarray(model.ts)), shapes


@pytest.mark.parametrize("dotted", [d for d, _ in C.iter_keys()])
def test_structural_flag_matches_what_a_key_changes(dotted):
    """A key marked structural changes the static model (structure, options or saved times); no other key does."""
    base = es.default_config().replace(**{"output.duration": 600.0, "control.mode": "hub", "initial.state": "unstretched"})
    if dotted.startswith("environment.wind_"):  # the wind table's keys act on a synthetic wind
        base = base.replace(**{"environment.wind_model": "synthetic", "output.duration": 6000.0})
    key = dict(C.iter_keys())[dotted]
    new = _other_value(key, base[dotted])
    try:
        cfg = base.replace(**{dotted: new})
        model = model_from_config(cfg)
    except C.ConfigError:
        pytest.skip(f"{dotted} = {new!r} is refused with this base config")
    changed = _shape(model) != _shape(model_from_config(base))
    assert changed == key.structural, (dotted, new)


def test_derived_parameters_follow_their_inputs():
    cfg = es.default_config().replace(**{"attitude.configuration": "III", "hub.height": 2.0})
    values = C.param_values(cfg)
    assert values["spin_plane_offset"] == 1.0
    assert values["aux_length"] == C.aux_chord(1.0, 10000.0, 12)
    derived = C.Derivation.of(cfg).apply({**values, "hub_height": 4.0}, changed={"hub_height"})
    assert derived["spin_plane_offset"] == 2.0
    given = C.Derivation.of(cfg).apply({**values, "aux_length": 7.0, "main_length": 1.0},
                                        changed={"aux_length", "main_length"})
    assert given["aux_length"] == 7.0  # a value set explicitly wins over the derivation
    d_chord = jax.grad(lambda L: C.aux_chord(1.0, L, 12))(100.0)
    assert math.isclose(float(d_chord), 2 * math.sin(math.pi / 12), rel_tol=1e-15)


def test_diffeqsolve_is_called_from_one_module():
    callers = sorted(p.name for p in PACKAGE.rglob("*.py") if "diffeqsolve(" in p.read_text())
    assert callers == ["integrate.py"]


def test_status_table_is_shared():
    from esail_jax._drivers.sweep import dataset

    assert dataset.STATUS is integrate.STATUS
    assert integrate.STATUS[0] == "ok" and {"slack", "constraint", "interrupted"} <= set(integrate.STATUS)


def test_float64_is_required():
    jax.config.update("jax_enable_x64", False)
    try:
        with pytest.raises(RuntimeError, match="jax_enable_x64"):
            precision.require()
    finally:
        jax.config.update("jax_enable_x64", True)
    precision.require()


def test_defaults_are_the_default_configs():
    """``Structure()``, ``SolverOptions()``, ``Params()`` and ``Controls.defaults`` hold what the default config
    gives: one source of defaults, the schema (a default changed in the schema alone moves them all)."""
    model = model_from_config(es.default_config())
    assert es.Structure() == model.structure
    assert es.SolverOptions() == model.options
    defaults = Params()
    for field in dataclasses.fields(Params):
        np.testing.assert_array_equal(np.asarray(getattr(defaults, field.name)),
                                      np.asarray(getattr(model.params, field.name)), err_msg=field.name)
    controls = integrate.Controls.defaults(model.controls.duration)
    for name in ("duration", "dt0", "rtol", "atol", "start"):
        assert float(getattr(controls, name)) == float(getattr(model.controls, name)), name
