"""The configuration schema: defaults, round trips, refusals, warnings."""

import math
import pickle

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from esail_jax import config as C
from esail_jax.config import Config, ConfigError

TABLE_1 = {
    "hub.mass": 1000.0,
    "hub.radius": 1.0,
    "hub.height": 1.0,
    "hub.spin_rate": 0.004,
    "main_tether.count": 12,
    "main_tether.length": 10000.0,
    "main_tether.youngs_modulus": 70e9,
    "main_tether.linear_density": 1.155e-5,
    "main_tether.radius": 3.69e-5,
    "main_tether.voltage": 20000.0,
    "aux_tether.youngs_modulus": 2.5e9,
    "aux_tether.linear_density": 2.705e-4,
    "aux_tether.radius": 2.462e-5,
    "remote_unit.mass": 1.5,
    "environment.solar_wind_speed": 4.0e5,
    "environment.thrust_coefficient": 11.74,
    "control.desired_spin_rate": 0.0045,
    "control.max_torque": 0.01,
    "control.max_force": 0.01,
    "deployment.initial_length": 1000.0,
    "deployment.final_length": 10000.0,
    "deployment.speed": 0.5,
    "solver.constraint_tolerance": 1e-10,
    "output.duration": 54000.0,
}


@pytest.mark.parametrize("dotted, value", TABLE_1.items())
def test_defaults_are_table_1(dotted, value):
    assert C.default_config()[dotted] == value


def test_every_key_is_documented_and_its_default_valid():
    for dotted, key in C.iter_keys():
        assert key.doc and key.units, dotted
        assert key.kind in (float, int, bool, str), dotted
        if key.choices is not None:
            assert key.default in key.choices, dotted
    assert [d for d, _ in C.iter_keys()][:2] == ["hub.mass", "hub.radius"]
    Config()  # every default passes validation


def test_round_trip_through_toml():
    cfg = Config(main_tether={"length": 123.5, "count": 6}, control={"stop": 10.0}, solver={"method": "tsit5"})
    assert C.load_config_text(cfg.to_toml()) == cfg
    assert C.load_config_text(Config().to_toml()) == Config()
    assert "spin_plane_offset" not in Config().to_toml()  # unset optional keys are omitted


def test_load_config_from_file(tmp_path):
    path = tmp_path / "run.toml"
    path.write_text('[main_tether]\nlength = 500\n[solver]\nmethod = "tsit5"\n')
    cfg = C.load_config(path)
    assert cfg.main_tether.length == 500.0 and isinstance(cfg.main_tether.length, float)
    assert cfg.solver.method == "tsit5"


def test_toml_syntax_error_names_line(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text("[hub]\nmass = = 3\n")
    with pytest.raises(ConfigError, match="line 2"):
        C.load_config(path)


def test_access_styles():
    cfg = Config(main_tether={"length": 100.0})
    assert cfg.main_tether.length == cfg["main_tether.length"] == 100.0
    assert dict(cfg.hub) == {"mass": 1000.0, "radius": 1.0, "height": 1.0, "spin_rate": 0.004}
    assert "main_tether.length" in cfg and "main_tether.lenght" not in cfg
    with pytest.raises(KeyError, match="main_tether.length"):
        cfg["main_tether.lenght"]
    with pytest.raises(AttributeError, match="main_tether.length"):
        cfg.main_tether.lenght


def test_config_is_immutable_hashable_and_picklable():
    cfg = Config()
    with pytest.raises(AttributeError):
        cfg.hub = {}
    with pytest.raises(AttributeError):
        cfg.hub.mass = 3.0
    assert hash(cfg) == hash(Config()) and cfg == Config()
    assert pickle.loads(pickle.dumps(cfg)) == cfg


def test_replace_dotted_and_by_section():
    cfg = Config()
    a = cfg.replace(**{"main_tether.length": 5.0})
    b = cfg.replace(main_tether={"length": 5})
    assert a == b and a.main_tether.length == 5.0
    assert a.main_tether.count == 12  # section merged, not replaced
    assert cfg.main_tether.length == 10000.0  # original untouched
    assert cfg.replace(**{"control.stop": 10.0}).replace(**{"control.stop": None}) == cfg
    with pytest.raises(ConfigError, match="main_tether.length"):
        cfg.replace(**{"main_tether.length": -1.0})


def test_with_overrides_parses_by_kind():
    cfg = Config().with_overrides([
        "main_tether.length=5",
        "solver.method=tsit5",
        "main_tether.count=6",
        "environment.gravity=No",
        "output.progress=1",
        "control.stop=none",
        "attitude.spin_plane_offset=0.25",
    ])
    assert cfg.main_tether.length == 5.0 and cfg.solver.method == "tsit5"
    assert cfg.main_tether.count == 6 and cfg.environment.gravity is False
    assert cfg.output.progress is True and cfg.control.stop is None
    assert C.spin_plane_offset(cfg) == 0.25


@pytest.mark.parametrize("override, named", [
    ("main_tether.length", "main_tether.length"),
    ("=5", "section.key=value"),
    ("main_tether.count=2.5", "main_tether.count"),
    ("main_tether.count=twelve", "main_tether.count"),
    ("environment.gravity=maybe", "environment.gravity"),
    ("hub.mass=none", "hub.mass"),
    ("mian_tether.length=5", "main_tether.length"),
])
def test_bad_overrides(override, named):
    with pytest.raises(ConfigError, match=named.replace(".", r"\.")):
        Config().with_overrides([override])


def test_int_key_accepts_exactly_integral_float():
    assert Config(main_tether={"count": 6.0}).main_tether.count == 6
    assert isinstance(Config(main_tether={"count": 6.0}).main_tether.count, int)


BAD_CONFIGS = [
    # (sections, dotted key the message must name, another fragment it must contain)
    ({"main_tether": {"lenght": 1.0}}, "main_tether.length", "did you mean"),
    ({"hubb": {"mass": 1.0}}, "hub", "did you mean"),
    ({"hub": {"count": 3}}, "main_tether.count", "did you mean"),
    ({"hub": 5}, "hub", "table"),
    ({"hub": {"mass": "heavy"}}, "hub.mass", "number"),
    ({"hub": {"mass": True}}, "hub.mass", "bool"),
    ({"main_tether": {"count": True}}, "main_tether.count", "bool"),
    ({"main_tether": {"length": math.nan}}, "main_tether.length", "finite"),
    ({"main_tether": {"length": math.inf}}, "main_tether.length", "finite"),
    ({"hub": {"spin_rate": -math.inf}}, "hub.spin_rate", "finite"),
    ({"hub": {"mass": -5.0}}, "hub.mass", "> 0"),
    ({"main_tether": {"length": 0.0}}, "main_tether.length", "> 0"),
    ({"main_tether": {"elements": 0}}, "main_tether.elements", "[1, 400]"),
    ({"main_tether": {"count": 2.5}}, "main_tether.count", "integer"),
    ({"main_tether": {"count": 65}}, "main_tether.count", "[1, 64]"),
    ({"main_tether": {"count": 2}}, "main_tether.count", "aux_tether.enabled"),
    ({"attitude": {"sail_angle_deg": 181}}, "attitude.sail_angle_deg", "[-180, 180]"),
    ({"attitude": {"configuration": "IV"}}, "attitude.configuration", "'III'"),
    ({"attitude": {"spin_plane_offset": 2e3}}, "attitude.spin_plane_offset", "[-1000, 1000]"),
    ({"solver": {"method": "rk5"}}, "solver.method", "'dopri8'"),
    ({"solver": {"method": 5}}, "solver.method", "string"),
    ({"solver": {"rtol": 1.0}}, "solver.rtol", "(0, 1)"),
    ({"solver": {"max_steps": 0}}, "solver.max_steps", "[1, 1e+12]"),
    ({"solver": {"max_steps": 10**13}}, "solver.max_steps", "[1, 1e+12]"),
    ({"hub": {"mass": 10**400}}, "hub.mass", "too large"),
    ({"solver": {"dt0": 1e6}}, "solver.dt0", "output.duration"),
    ({"main_tether": {"mass_matrix": "diagonal"}}, "main_tether.mass_matrix", "'lumped'"),
    ({"environment": {"sun_distance_au": 0.0}}, "environment.sun_distance_au", "(0, 100]"),
    ({"environment": {"sun_distance_au": 101.0}}, "environment.sun_distance_au", "(0, 100]"),
    ({"environment": {"gravity": 1}}, "environment.gravity", "true or false"),
    ({"remote_unit": {"mass": -0.1}}, "remote_unit.mass", ">= 0"),
    ({"control": {"mode": "remote"}}, "control.mode", "'hub+remote'"),
    ({"control": {"gain_hub": -1.0}}, "control.gain_hub", ">= 0"),
    ({"control": {"start": 100.0, "stop": 50.0}}, "control.stop", "control.start"),
    ({"control": {"start": 10.0, "stop": 10.0}}, "control.stop", "must be > control.start"),
    ({"control": {"mode": "hub", "start": 54000.0}}, "control.start", "after the run ends"),
    ({"output": {"save_interval": 60.0, "duration": 30.0}}, "output.save_interval", "output.duration"),
    ({"output": {"checkpoint_interval": 0.0}}, "output.checkpoint_interval", "> 0"),
    ({"deployment": {"enabled": True, "initial_length": 5000.0, "final_length": 1000.0},
      "initial": {"state": "unstretched"}},
     "deployment.final_length", "deployment.initial_length"),
    ({"aux_tether": {"length": -1.0}}, "aux_tether.length", "> 0"),
    ({"initial": {"state": "relaxed"}}, "initial.state", "'equilibrium'"),
    ({"solver": {"method": "euler"}}, "solver.method = 'euler' with solver.adaptive = true", "no error estimate"),
]


def test_fixed_step_only_methods_are_those_without_an_error_estimate():
    """config.FIXED_STEP_ONLY (refused with adaptive steps) is exactly the explicit solvers that
    diffrax's step-size controller refuses on dy/dt = -y (the Rosenbrock-W methods, which need a
    System, have embedded estimates: tests/test_rosenbrock.py)."""
    import diffrax
    import jax.numpy as jnp

    from esail_jax._solvers import rosenbrock
    from esail_jax._solvers.integrate import SOLVERS

    refused = set()
    for name, cls in SOLVERS.items():
        if issubclass(cls, rosenbrock.RosenbrockW):
            continue
        try:
            diffrax.diffeqsolve(diffrax.ODETerm(lambda t, y, args: -y), cls(), 0.0, 1.0, 0.1, jnp.ones(2),
                                stepsize_controller=diffrax.PIDController(rtol=1e-3, atol=1e-3))
        except RuntimeError as err:
            assert "error estimates" in str(err)
            refused.add(name)
    assert refused == set(C.FIXED_STEP_ONLY)


@pytest.mark.parametrize("sections, named, fragment", BAD_CONFIGS)
def test_bad_config_is_refused_naming_the_key(sections, named, fragment):
    with pytest.raises(ConfigError) as err:
        Config(**sections)
    message = str(err.value)
    assert named in message and fragment in message, message


def test_bad_config_message_shows_the_value():
    with pytest.raises(ConfigError, match=r"hub\.mass = -5\.0: must be > 0"):
        Config(hub={"mass": -5.0})
    with pytest.raises(ConfigError, match="did you mean 'main_tether.length'"):
        C.load_config_text("[main_tether]\nlenght = 3\n")


def test_valid_edges_are_accepted():
    cfg = Config(
        attitude={"sail_angle_deg": -180},
        main_tether={"count": 2, "voltage": 0.0},
        aux_tether={"enabled": False},
        environment={"sun_distance_au": 100.0},
        control={"mode": "hub", "start": 10.0, "stop": 10.000001},
        deployment={"enabled": True, "initial_length": 10.0, "final_length": 10.0, "speed": 0.0},
        initial={"state": "unstretched"},
    )
    assert cfg.attitude.sail_angle_deg == -180.0


def test_derived_lengths_and_offsets():
    cfg = Config()
    assert C.aux_length(cfg) == pytest.approx(2 * 10001.0 * math.sin(math.pi / 12))
    assert C.aux_length(cfg.replace(**{"aux_tether.length": 42.0})) == 42.0
    offsets = {c: C.spin_plane_offset(cfg.replace(attitude={"configuration": c}, hub={"height": 2.0}))
               for c in ("I", "II", "III")}
    assert offsets == {"I": -1.0, "II": 0.0, "III": 1.0}
    assert C.spin_plane_offset(cfg.replace(attitude={"configuration": "I", "spin_plane_offset": 0.1})) == 0.1


def test_warnings_flag_aux_density_not_main():
    notes = Config().warnings()
    assert len(notes) == 1
    assert notes[0].startswith("aux_tether") and "Kapton" in notes[0] and "2.704e-06" in notes[0]
    assert not [n for n in notes if "main_tether:" in n]
    fixed = Config(aux_tether={"linear_density": 2.705e-6})
    assert fixed.warnings() == []
    assert Config(main_tether={"linear_density": 1e-3}).warnings()[0].startswith("main_tether")


# ---------------------------------------------------------------- properties

RANGED = ["main_tether.length", "attitude.sail_angle_deg", "solver.rtol", "environment.sun_distance_au"]


def _key(dotted):
    section, name = dotted.split(".")
    return C.SCHEMA[section][name]


def _inside(dotted):
    key = _key(dotted)
    return st.floats(
        min_value=key.lo, max_value=key.hi, exclude_min=key.lo_open, exclude_max=key.hi_open,
        allow_nan=False, allow_infinity=False,
    )


def _outside(dotted):
    key = _key(dotted)
    below = st.floats(max_value=key.lo, exclude_max=not key.lo_open, allow_nan=False, allow_infinity=False)
    if key.hi is None:
        return below
    above = st.floats(min_value=key.hi, exclude_min=not key.hi_open, allow_nan=False, allow_infinity=False)
    return below | above


@pytest.mark.parametrize("dotted", RANGED)
@settings(max_examples=60, deadline=None)
@given(data=st.data())
def test_in_range_floats_accepted_and_round_trip(dotted, data):
    value = data.draw(_inside(dotted))
    cfg = Config().replace(**{dotted: value})
    assert cfg[dotted] == value
    assert C.load_config_text(cfg.to_toml()) == cfg
    assert Config().with_overrides([f"{dotted}={value!r}"]) == cfg


@pytest.mark.parametrize("dotted", RANGED)
@settings(max_examples=60, deadline=None)
@given(data=st.data())
def test_out_of_range_floats_refused_naming_key(dotted, data):
    value = data.draw(_outside(dotted))
    with pytest.raises(ConfigError, match=dotted.replace(".", r"\.")):
        Config().replace(**{dotted: value})


@settings(max_examples=30, deadline=None)
@given(st.sampled_from([math.nan, math.inf, -math.inf]), st.sampled_from([d for d, k in C.iter_keys() if k.kind is float]))
def test_non_finite_refused_for_every_float_key(value, dotted):
    with pytest.raises(ConfigError, match=dotted.replace(".", r"\.")):
        Config().replace(**{dotted: value})
