"""Per-tether voltage laws (esail_jax._model.voltage) and hub nutation damping.

The physics asserted: eq. (28)'s voltage dependence per tether, its exact
inversion from a thrust fraction, the Toivanen-Janhunen law turning the
sail towards a commanded angle while the angular momentum along the wind
changes only as the Sun line turns (so the spin rate follows ``w cos(alpha)
= const``), and a damping
torque that is a torque across the hub axis only.
"""

import jax.numpy as jnp
import numpy as np
import pytest

import esail_jax as es
from esail_jax._model import environment, hub, initial, voltage
from esail_jax._model.constants import ELEMENTARY_CHARGE, MU_SUN, PROTON_MASS
from esail_jax._model.dynamics import evaluate
from esail_jax._model.model import model_from_config
from esail_jax._model.system import assemble

V0, SPEED, DENSITY, TEMP, WIRE = 2.0e4, 4.0e5, 7.3e6, 12.0, 3.69e-5

SAIL = {
    "main_tether.count": 4, "main_tether.length": 1000.0, "main_tether.elements": 2, "aux_tether.elements": 2,
    "attitude.sail_angle_deg": 30.0, "output.progress": False, "environment.gravity": False,
    "solver.method": "dopri8",
}
"""4 tethers x 2 elements of 1 km, equilibrium start, no gravity (the sail flies a straight line)."""


def sail(**overrides):
    return es.default_config().replace(**{**SAIL, **overrides})


def _eq28_ratio(scale, voltage_v=V0, speed=SPEED):
    """f(s V) / f(V) of eq. (28) for a wire across the wind: sqrt(expm1(x) / expm1(x / s))."""
    r0 = environment.debye_diameter(DENSITY, TEMP)
    x = PROTON_MASS * speed**2 * np.log(r0 / WIRE) / (ELEMENTARY_CHARGE * voltage_v)
    return np.sqrt(np.expm1(x) / np.expm1(x / scale))


def test_thrust_per_length_scales_with_voltage_as_eq_28_per_tether():
    # four wires across the wind at four voltages in one call: each follows eq. (28)
    scales = np.array([0.25, 0.5, 1.0, 1.5])
    tangent = jnp.tile(jnp.array([0.0, 1.0, 0.0])[:, None, None], (1, 4, 3))
    wind = jnp.array([SPEED, 0.0, 0.0])[:, None, None]
    f = environment.thrust_per_length(tangent, wind, DENSITY, TEMP, (V0 * scales)[:, None], WIRE, 11.74)
    f0 = environment.thrust_per_length(tangent, wind, DENSITY, TEMP, V0, WIRE, 11.74)
    ratio = np.asarray(f[0] / f0[0])
    np.testing.assert_allclose(ratio, np.broadcast_to(_eq28_ratio(scales)[:, None], (4, 3)), rtol=1e-12)
    assert np.all(np.asarray(f[1:]) == 0.0)  # across the wind, along it: nothing


@pytest.mark.parametrize("speed", [3.0e5, 4.0e5, 7.0e5])
def test_voltage_for_thrust_inverts_eq_28(speed):
    fractions = np.array([0.05, 0.3, 0.6, 0.8, 1.0])
    volts = np.asarray(voltage.voltage_for_thrust(fractions, V0, speed, DENSITY, TEMP, WIRE))
    np.testing.assert_allclose(_eq28_ratio(volts / V0, speed=speed), fractions, rtol=1e-12)
    assert volts[-1] == pytest.approx(V0, rel=1e-14)
    assert float(voltage.voltage_for_thrust(0.0, V0, speed, DENSITY, TEMP, WIRE)) == 0.0


def _at_start(cfg, law=None):
    """The evaluation of the equilibrium start of ``cfg`` (under ``law``, a callable or None)."""
    model = model_from_config(cfg, law)
    system = assemble(model.structure, model.params)
    return evaluate(0.0, initial.start(system, "equilibrium"), system), system


def test_a_voltage_law_sets_each_tethers_thrust():
    # law V_i = s_i V0 on a sail facing the Sun (every wire across the wind at the
    # equilibrium start): each tether's thrust is eq. (28)'s ratio times its thrust at V0
    scales = np.array([0.5, 0.8, 1.0, 1.2])
    cfg = sail(**{"voltage_control.max_voltage": 3.0e4, "attitude.sail_angle_deg": 0.0})
    ev, _ = _at_start(cfg, lambda inputs: jnp.asarray(scales) * inputs.params.voltage)
    ref, _ = _at_start(cfg)
    np.testing.assert_array_equal(np.asarray(ev.voltage), V0 * scales)
    along_sun_line = np.sum(np.asarray(ev.thrust_nodes)[0], axis=1) / np.sum(np.asarray(ref.thrust_nodes)[0], axis=1)
    np.testing.assert_allclose(along_sun_line, _eq28_ratio(scales), rtol=1e-12)


def test_voltages_are_bounded_to_zero_and_max_voltage():
    cfg = sail(**{"voltage_control.max_voltage": 2.5e4})
    ev, _ = _at_start(cfg, lambda inputs: jnp.array([-1.0e5, 1.0e3, 2.4e4, 1.0e9]))
    np.testing.assert_array_equal(np.asarray(ev.voltage), [0.0, 1.0e3, 2.4e4, 2.5e4])
    thrust = np.sum(np.asarray(ev.thrust_nodes), axis=2)
    assert np.all(thrust[:, 0] == 0.0) and np.all(np.linalg.norm(thrust[:, 1:], axis=0) > 0)


def test_sail_angle_law_inputs_and_modulation():
    # at the start the Sun line's projection is where the phase is 0; the law's thrust
    # fractions are 1 - m + m clip(-k e sin(phase)); at zero error every tether gets 1 - m
    cfg = sail(**{"voltage_control.mode": "sail_angle", "voltage_control.sail_angle_deg": 31.0,
                  "voltage_control.gain": 20.0, "voltage_control.margin": 0.25})
    ev, system = _at_start(cfg)
    p = system.params
    ru = ev.main[:, :, -1] - ev.hub[:, :1]
    sun = environment.reference_orbit(0.0, p.sun_distance, 0.0, 0.0)[0] + ev.hub[:, 0]
    sun = sun / jnp.linalg.norm(sun)
    phase = voltage.spin_phase(ru, ev.spin_normal, sun, hub.frame(ev.hub, system.d)[:, 1])
    alpha = float(voltage.sail_angle(ev.spin_normal, sun))
    assert alpha == pytest.approx(np.radians(30.0), abs=1e-6)
    c = np.clip(-20.0 * (np.radians(31.0) - alpha) * np.sin(np.asarray(phase)), -1, 1)
    fraction = 0.75 + 0.25 * c
    wind = jnp.array([SPEED, 0.0, 0.0])
    along = np.asarray(wind @ ru) / np.linalg.norm(np.asarray(ru), axis=0)
    cross = np.sqrt(SPEED**2 - along**2)
    expected = [float(voltage.voltage_for_thrust(f, V0, v, ev.plasma[1], ev.plasma[2], WIRE)) for f, v in zip(fraction, cross)]
    np.testing.assert_allclose(np.asarray(ev.voltage), expected, rtol=1e-12)
    assert np.ptp(np.asarray(ev.voltage)) > 1e3  # modulated
    at_rest, _ = _at_start(cfg.replace(**{"voltage_control.sail_angle_deg": None}))
    for v, s in zip(np.asarray(at_rest.voltage), cross):  # commanded = initial: every tether at 1 - m
        assert v == pytest.approx(float(voltage.voltage_for_thrust(0.75, V0, s, ev.plasma[1], ev.plasma[2], WIRE)),
                                  rel=1e-6)


@pytest.mark.slow
def test_a_constant_voltage_law_reproduces_the_default():
    # the default (voltage_control.mode = 'constant') is the paper's code path, unchanged;
    # a callable returning main_tether.voltage for every tether takes the per-tether path:
    # the same numbers but fused differently, so equal to round-off: 1e-15 of the thrust per
    # step, which the stiff axial modes grow to ~3e-9 of a tension (EA x strain ~1e-5) by 120 s;
    # components near zero (the hub's transverse rate, ~1e-8 rad/s) get the same round-off
    # in absolute terms (measured 3.3e-15 rad/s, 8e-13 of the spin rate): atol 1e-10 of each
    # series' largest value
    # (at rtol 1e-8; at the default 5e-8 the same two paths part by 3e-7 of a tension by 120 s, measured)
    cfg = sail(**{"output.duration": 120.0, "output.save_interval": 30.0, "solver.rtol": 1e-8, "solver.atol": 1e-8})
    a = es.simulate(cfg)
    b = es.simulate(cfg, voltage_law=lambda inputs: jnp.full(4, inputs.params.voltage))
    for name in ("spin_rate", "hub_omega_b", "tension_main", "coning_angle", "sail_angle", "r_cm_b"):
        scale = np.abs(a[name].values).max()
        np.testing.assert_allclose(a[name].values, b[name].values, rtol=1e-7, atol=1e-10 * scale, err_msg=name)
    np.testing.assert_array_equal(b.voltage.values, V0)
    assert a.attrs["num_steps"] == b.attrs["num_steps"]


STEP = {"remote_unit.mass": 0.3, "aux_tether.enabled": False, "voltage_control.mode": "sail_angle",
        "voltage_control.sail_angle_deg": 31.0, "voltage_control.gain": 200.0, "voltage_control.margin": 0.3,
        "output.duration": 3000.0, "output.save_interval": 100.0}
"""A 1 deg step of the commanded sail angle on a light sail (RUs 0.3 kg, no aux ring:
J ~ 1.2e6 kg m^2); the modulation saturates beyond 0.3 deg of error."""


@pytest.fixture(scope="module")
def step_run():
    """The run; its angular momentum H (time, 3); the Sun line and its rate of turn (time, 3), 1/s."""
    cfg = sail(**STEP)
    run = es.simulate(cfg)
    p = model_from_config(cfg).params  # gravity off: the Sun line turns as the sail flies on
    pos, vel = (np.asarray(a).T for a in environment.reference_orbit(run.time.values, p.sun_distance, MU_SUN, 0.0))
    dist = np.linalg.norm(pos, axis=1)[:, None]
    sun = pos / dist
    sun_rate = (vel - sun * np.sum(sun * vel, axis=1)[:, None]) / dist
    return run, run.angular_momentum.values, sun, sun_rate


@pytest.mark.slow
def test_commanded_sail_angle_step_is_tracked(step_run):
    run, h, sun, _ = step_run
    t = run.time.values
    alpha = np.degrees(run.sail_angle.values)  # of the spin plane's normal n
    alpha_h = np.degrees(np.arccos(np.sum(h * sun, axis=1) / np.linalg.norm(h, axis=1)))
    assert run.attrs["status"] == "ok"
    assert np.all(np.diff(alpha_h[t <= 1000.0]) > 0)  # it turns towards the command from the start
    # measured: H reaches 31 deg by ~1500 s and stays within 0.05 deg of it; the spin plane's
    # normal wobbles about H by up to 0.34 deg (the sail's undamped nutation, period ~800 s,
    # which the step excites). Stated: from 1500 s on, H within 0.1 deg, n within 0.45 deg
    late = t >= 1500.0
    assert np.max(np.abs(alpha_h[late] - 31.0)) < 0.1, alpha_h
    assert np.max(np.abs(alpha[late] - 31.0)) < 0.45, alpha


@pytest.mark.slow
def test_turning_the_sail_keeps_the_angular_momentum_along_the_wind(step_run):
    # the thrust torque on a straight tether is perpendicular to the wind, so H.s changes only as
    # the Sun line s turns: d(H.s)/dt = H.ds/dt (the orbital Coriolis effect behind a held sail's
    # secular spin change), while |H| grows by cos(30)/cos(31) = 1.0103. Measured: H.s changed by
    # 1.013x that budget (3.6e-4 of H.s; the rest is the bent tethers' torque along the wind, 5e-6
    # of H.s at most along the run). Stated: within 5 % of the budget, 2e-5 of H.s along the way
    run, h, sun, sun_rate = step_run
    t = run.time.values
    along = np.sum(h * sun, axis=1)
    turn = np.sum(h * sun_rate, axis=1)
    budget = np.concatenate([[0.0], np.cumsum(0.5 * (turn[1:] + turn[:-1]) * np.diff(t))])  # trapezoid
    assert along[-1] - along[0] == pytest.approx(budget[-1], rel=0.05)
    assert np.max(np.abs(along - along[0] - budget)) < 2e-5 * along[0]
    size = np.linalg.norm(h, axis=1)
    assert abs(along[-1] / along[0] - 1.0) < 0.05 * abs(size[-1] / size[0] - 1.0)
    assert size[-1] / size[0] - 1.0 == pytest.approx(np.cos(np.radians(30.0)) / np.cos(np.radians(31.0)) - 1.0,
                                                     rel=0.1)
    # so the sail spins up: measured +4.6e-5 rad/s mean from 1500 s on, against +4.1e-5 for a
    # rigid sail (the remote units' rate about a nutating n, not H's): within 20 %
    w = run.spin_rate.values
    late = run.time.values >= 1500.0
    rigid = w[0] * (along[0] / size[0]) / (along[late] / size[late]) - w[0]
    assert np.mean(w[late] - w[0]) == pytest.approx(np.mean(rigid), rel=0.2)


def test_nutation_damping_torque_is_across_the_hub_axis():
    cfg = sail(**{"control.nutation_damping": True, "control.gain_nutation": 50.0,
                  "control.max_nutation_torque": 0.02})
    model = model_from_config(cfg)
    system = assemble(model.structure, model.params)
    y0 = initial.start(system, "equilibrium")
    # tilt the hub's angular velocity: w_perp = 1e-4 rad/s (below saturation: 50 x 1e-4 = 5e-3 N m)
    frame = hub.frame(y0.q[:, :4], system.d)
    omega = frame[:, 0] * 0.004 + frame[:, 1] * 1e-4
    qd = y0.qd.at[:, :4].set(initial.rigid_velocity(y0.q[:, :4], omega))
    ev = evaluate(0.0, es.State(y0.q, qd), system)
    w = hub.angular_velocity(ev.hub, ev.hub_rate, system.d)
    w_perp = w - (w @ frame[:, 0]) * frame[:, 0]
    np.testing.assert_allclose(np.asarray(ev.nutation_torque), -50.0 * np.asarray(w_perp), rtol=1e-10, atol=1e-16)
    assert abs(float(ev.nutation_torque @ frame[:, 0])) < 1e-16
    fast = es.State(y0.q, y0.qd.at[:, :4].set(initial.rigid_velocity(y0.q[:, :4], omega * 10)))
    ev = evaluate(0.0, fast, system)  # 1e-3 rad/s across: saturated at 0.02 N m
    assert float(jnp.linalg.norm(ev.nutation_torque)) == pytest.approx(0.02, rel=1e-12)


def test_sail_angle_objective_is_the_rms_error_in_degrees():
    from esail_jax._model.system import Params
    from esail_jax._drivers.tune import OBJECTIVES

    ts = jnp.linspace(0.0, 100.0, 401)
    alpha = 0.5 + np.radians(2.0) * jnp.sin(2.0 * np.pi * ts / 100.0)  # 2 deg amplitude: RMS sqrt(2) deg
    loss = OBJECTIVES["sail_angle"]({"sail_angle": alpha}, ts, Params(commanded_sail_angle=0.5))
    assert float(loss) == pytest.approx(np.sqrt(2.0), rel=1e-12)
