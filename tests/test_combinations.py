"""Every valid combination of the structural switches runs: a pairwise covering set of them on a
tiny sail (every pair of values of every two switches appears in at least one case), each taken
through model building, the start and one step of its method in the fast suite, and through a
whole short run (``es.simulate``) in the slow one. A combination the code does not support must
be refused by the config with a message that names its keys, before anything reaches JAX."""

import itertools

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import esail_jax as es
from esail_jax._solvers import integrate, rosenbrock
from esail_jax._drivers import simulate
from esail_jax.config import ConfigError
from esail_jax._model.deployment import deployment_segments, first_system
from esail_jax._model.dynamics import vector_field
from esail_jax._model.model import model_from_config
from esail_jax._model.observables import observe
from esail_jax._model.system import assemble
from sails import TINY_COMBINATIONS

SWITCHES = {
    "main_tether.mass_matrix": ["consistent", "lumped"],
    "aux_tether.enabled": [True, False],
    "aux_tether.mass_matrix": ["consistent", "lumped"],
    "environment.wind_model": ["constant", "series", "synthetic"],
    "environment.gravity": [True, False],
    "environment.thrust": [True, False],
    "environment.temperature_scaling": [False, True],
    "control.mode": ["none", "hub", "hub+remote"],
    "control.saturation": ["clip", "smooth"],
    "control.nutation_damping": [False, True],
    "voltage_control.mode": ["constant", "sail_angle"],
    "initial.state": ["equilibrium", "unstretched"],
    "solver.method": ["auto", "rk4", "ros34pw2"],
    "solver.adaptive": [True, False],
    "solver.tension_model": ["hard", "smooth"],
    "deployment.enabled": [False, True],
}
"""Each switch that selects code and the values it takes (gravity, thrust and temperature scaling
are traced parameters, but ride along at no extra cost). Of the methods, one of each kind of code
path: the adaptive classical RK4 (esail_jax._solvers.rk4), a Rosenbrock-W method (ros34pw3 is ros34pw2's
code) and 'auto', which runs dopri8 (a diffrax tableau, as are tsit5 and the others) wherever
the case pairs it with an unstretched start, a deployment or hub control, and rk4 elsewhere."""

KEYS = tuple(SWITCHES)
COVERING = (
    ('consistent', True , 'lumped'    , 'constant' , True , True , True , 'none'      , 'clip'  , True , 'sail_angle', 'unstretched', 'auto'    , False, 'smooth', False),
    ('consistent', True , 'consistent', 'synthetic', True , True , True , 'hub'       , 'smooth', True , 'sail_angle', 'unstretched', 'rk4'     , False, 'smooth', False),
    ('lumped'    , False, 'consistent', 'series'   , False, True , False, 'hub'       , 'smooth', False, 'constant'  , 'equilibrium', 'auto'    , False, 'hard'  , False),
    ('lumped'    , True , 'consistent', 'series'   , False, False, False, 'hub+remote', 'smooth', False, 'sail_angle', 'unstretched', 'rk4'     , False, 'smooth', False),
    ('consistent', False, 'consistent', 'constant' , True , True , True , 'hub+remote', 'clip'  , False, 'constant'  , 'equilibrium', 'ros34pw2', False, 'smooth', False),
    ('lumped'    , False, 'consistent', 'constant' , False, True , True , 'none'      , 'smooth', False, 'sail_angle', 'equilibrium', 'rk4'     , True , 'smooth', True),
    ('consistent', False, 'consistent', 'series'   , True , False, True , 'none'      , 'clip'  , True , 'constant'  , 'unstretched', 'rk4'     , True , 'smooth', False),
    ('lumped'    , False, 'lumped'    , 'constant' , True , False, False, 'hub'       , 'clip'  , True , 'sail_angle', 'unstretched', 'rk4'     , True , 'hard'  , False),
    ('consistent', True , 'lumped'    , 'series'   , False, False, True , 'hub'       , 'smooth', True , 'sail_angle', 'unstretched', 'ros34pw2', False, 'hard'  , True),
    ('consistent', True , 'lumped'    , 'synthetic', True , False, False, 'hub+remote', 'clip'  , True , 'constant'  , 'equilibrium', 'auto'    , True , 'hard'  , True),
    ('lumped'    , False, 'lumped'    , 'synthetic', False, True , False, 'none'      , 'clip'  , False, 'constant'  , 'unstretched', 'ros34pw2', True , 'hard'  , False),
)
"""A pairwise covering array of the switches (columns in the order of :data:`SWITCHES`): 11 cases, found
by a search that also kept the costly cases few. A deployment or a Rosenbrock-W solve compiles
two to four times longer than another case, and every pair with a three-valued switch needs at
least three rows of each, so there are three deployments, one of them a Rosenbrock-W one. One
deployment starts from the equilibrium without the aux ring (the combination that once raised an
IndexError in the equilibrium start)."""
CASES = [dict(zip(KEYS, row)) for row in COVERING]


def _label(case):
    return ",".join(f"{k.split('.')[1]}={v}" for k, v in case.items())


def test_the_cases_cover_every_pair():
    assert all(case[key] in SWITCHES[key] for case in CASES for key in KEYS)
    for (a, b) in itertools.combinations(KEYS, 2):
        seen = {(c[a], c[b]) for c in CASES}
        assert seen == set(itertools.product(SWITCHES[a], SWITCHES[b])), (a, b)


@pytest.fixture(autouse=True)
def _drop_compiled():
    """Each case compiles programs of its own structure, which no other test uses: drop them after it.

    In both full runs made after these tests were added without it, a worker aborted inside XLA
    while compiling (the failure conftest.RESIDENT_LIMIT describes); this keeps the 30 cases'
    programs from accumulating in the worker."""
    yield
    jax.clear_caches()


@pytest.fixture(scope="module")
def wind_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("wind") / "wind.csv"
    path.write_text("time [h],speed [km/s],density [cm^-3],temperature [K]\n"
                    "0,400,7.3,139254\n1,450,5.0,150000\n")
    return str(path)


def _config(case, wind_file):
    extra = {"environment.wind_file": wind_file} if case["environment.wind_model"] == "series" else {}
    return es.default_config().replace(**{**TINY_COMBINATIONS, **case, **extra})


@eqx.filter_jit
def _one_step(model, y0):
    """One step of the model's method (with the constraint projection) from ``y0``, and its observables."""
    s = model.structure
    if s.deployment:
        system = first_system(s, model.params, deployment_segments(s, model.params, model.controls.duration)[1])
    else:
        system = assemble(s, model.params)
    cls = integrate.stepper(model.options.method, integrate.project_step)
    solver = cls(linearisation=rosenbrock.TETHERS) if issubclass(cls, rosenbrock.RosenbrockW) else cls()
    terms, t1 = diffrax.ODETerm(vector_field), model.controls.dt0
    state = solver.init(terms, 0.0, t1, y0, system)
    y1, _, _, _, result = solver.step(terms, 0.0, t1, y0, system, state, made_jump=False)
    return y1, observe(t1, y1, system), result


def _finite(tree):
    return all(bool(jnp.all(jnp.isfinite(x))) for x in jax.tree.leaves(tree))


@pytest.mark.covered_by_slow
@pytest.mark.parametrize("case", CASES, ids=_label)
def test_model_start_and_one_step(case, wind_file):
    """Through model building, the start and one step: finite, the hub constraints held (the fast suite's
    check of each case; with the slow tests, test_short_run asserts it over a whole run instead)."""
    try:
        cfg = _config(case, wind_file)
    except ConfigError as err:  # a refusal names a key of the case
        assert any(key in str(err) for key in case), str(err)
        return
    model = model_from_config(cfg)
    y0 = simulate.start(model)
    y1, obs, result = _one_step(model, y0)
    assert result == diffrax.RESULTS.successful
    assert _finite(y0) and _finite(y1) and _finite(obs)
    # the projection holds the hub's natural coordinates rigid to round-off (constraint residuals)
    assert float(np.max(obs["constraint_residual"])) < 1e-9


@pytest.mark.slow
@pytest.mark.parametrize("case", CASES, ids=_label)
def test_short_run(case, wind_file):
    """The whole driver (segments, saves, failure checks, the Dataset) on every case: status ok, every saved
    value finite, the hub constraints held to round-off at every save (what test_model_start_and_one_step
    asserts after one step)."""
    try:
        cfg = _config(case, wind_file)
    except ConfigError as err:  # a refusal names a key of the case
        assert any(key in str(err) for key in case), str(err)
        return
    ds = es.simulate(cfg)
    assert ds.attrs["status"] == "ok", ds.attrs["message"]
    assert ds.time.size == 3 and ds.attrs["num_steps"] >= 1
    assert all(np.isfinite(ds[name].values).all() for name in ds.data_vars)
    assert float(ds.constraint_residual.max()) < 1e-9
