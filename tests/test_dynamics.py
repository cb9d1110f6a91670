"""Integrated-model validation (docs/model.md section 10, items 1, 2, 6).

All runs share two small structures (4 main tethers, 4 elements, with and
without the aux ring) and the same number of saved times, so each structure
compiles once for the whole module and new parameter values reuse it.
"""

import math

import diffrax
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import esail_jax as es
from esail_jax._model import environment, initial
from esail_jax._model.constants import AU, MU_SUN
from esail_jax._model.dynamics import State, vector_field
from esail_jax._model.observables import observe
from esail_jax._model.model import model_from_config
from esail_jax._drivers.simulate import solve
from esail_jax._model.system import assemble
from sails import small_sail

N_SAVES = 41  # every test uses this many saved times: one compile per structure


def small_config(**overrides):
    """The shared small sail (tests/sails.py)."""
    return small_sail(**overrides)


def run(cfg, duration, y0=None):
    """Solve ``cfg`` for ``duration`` s with N_SAVES saves; returns (obs dict of numpy, final, result)."""
    cfg = cfg.replace(**{"output.duration": duration, "output.save_interval": duration / (N_SAVES - 1)})
    model = model_from_config(cfg)
    assert model.ts.shape == (N_SAVES,)
    sol = solve(model, y0)
    assert sol.result == diffrax.RESULTS.successful
    return jax.tree.map(np.asarray, sol.observables), sol.final, model.structure, model.params


# ---------------------------------------------------------------- precision


def test_hub_without_tethers_follows_kepler_orbit_to_a_millimetre():
    """The reference-relative gravity keeps metre-level precision at 1 au.

    A point mass on a circular orbit 1 km outside the reference, integrated
    in the model's relative form (the tidal field ``G x`` of the reference
    point) for 15 h, must match the exact circular Kepler solution to 1 mm
    (docs/model.md section 5). Absolute heliocentric float64 positions have a
    spacing of 3e-5 m, so 1 mm leaves room for round-off of ~10^4 steps, but
    not for the cancellation a naive difference would give; the tidal
    field's neglected term (~1e-18 m/s^2 at 1 km) moves the point ~1e-8 m.
    """
    r0, dr = AU, 1000.0
    w0, w1 = math.sqrt(MU_SUN / r0**3), math.sqrt(MU_SUN / (r0 + dr) ** 3)
    v0, v1 = math.sqrt(MU_SUN / r0), math.sqrt(MU_SUN / (r0 + dr))

    def field(t, y, args):
        x, v = y
        ref, _ = environment.reference_orbit(t, r0, MU_SUN, 1.0)
        return v, environment.tidal_tensor(ref, MU_SUN) @ x

    y0 = (jnp.array([dr, 0.0, 0.0]), jnp.array([0.0, v1 - v0, 0.0]))
    t1 = 15 * 3600.0
    sol = diffrax.diffeqsolve(
        diffrax.ODETerm(field), diffrax.Dopri8(), 0.0, t1, 60.0, y0,
        stepsize_controller=diffrax.PIDController(rtol=1e-12, atol=1e-9),
        saveat=diffrax.SaveAt(t1=True), max_steps=100_000,
    )
    x = np.asarray(sol.ys[0][0])
    # exact: (r0+dr)[cos w1 t, sin w1 t] - r0 [cos w0 t, sin w0 t], written without cancellation
    a, b = w1 * t1, w0 * t1
    exact = np.array([
        dr * math.cos(a) + r0 * (math.cos(a) - math.cos(b)),
        dr * math.sin(a) + r0 * (math.sin(a) - math.sin(b)),
        0.0,
    ])
    assert np.linalg.norm(x - exact) < 1e-3


# ------------------------------------------------------------- section 3.1


@pytest.fixture(scope="module")
def no_thrust_run():
    cfg = small_config(**{"environment.thrust": False})
    return run(cfg, 100.0)


@pytest.mark.slow
def test_no_thrust_type_ii_stays_steady(no_thrust_run):
    """Paper section 3.1 / docs/model.md 10.1: no thrust, Type II, alpha = 0.

    The start is symmetric, so out-of-plane motion arises only from round-off
    and the (1e-13 m/s^2) gravity gradient: the transverse hub rate is the
    orbital rate Omega0 = 1.99e-7 rad/s seen from the spinning body, to
    1e-9 rad/s (0.25 ppm of the 0.004 rad/s spin), coning below 1e-6 rad, the
    sail CM and CT at the hub CM to 1 mm, the Sun distance on the Kepler
    orbit to 1 mm, and the mean spin rate within 1% of the initial one
    (the start-up transient moves mass outward by the elastic stretch).
    """
    obs, *_ = no_thrust_run
    transverse = np.linalg.norm(obs["hub_omega_b"][:, 1:], axis=1)
    assert np.abs(transverse - math.sqrt(MU_SUN / AU**3)).max() < 1e-9
    assert np.abs(obs["coning_angle"]).max() < 1e-6
    assert np.abs(obs["r_cm_b"]).max() < 1e-3
    assert np.abs(obs["r_ct_b"]).max() == 0.0  # no thrust: CT defined as Ob
    assert np.abs(obs["sun_distance_increment"]).max() < 1e-3
    assert np.abs(obs["hub_sun_distance_increment"]).max() < 1e-3
    assert abs(obs["spin_rate"].mean() / 0.004 - 1.0) < 0.01
    assert np.abs(obs["thrust_b"]).max() == 0.0


def test_sun_distance_is_the_whole_sails_centre_of_mass():
    """``sun_distance`` is the system CM's, ``hub_sun_distance`` the hub's.

    Type I at alpha = 0 puts the tethers, remote units and aux ring in a
    plane 0.5 m behind the hub CM along the Sun line (Xb = +Xs), so at the
    unstretched start the system CM is ``-0.5 m_sail / m_total`` from the
    hub CM along the Sun line: the two increments differ by that (here
    -3.8 mm), to 1e-12 m, with the hub's increment exactly 0. At alpha = 90
    deg the offset is across the Sun line: the CM's increment is second
    order, ``d^2 / 2 R`` (~2e-16 m), so 0 to 1e-12 m.
    """
    cfg = small_config(**{"attitude.configuration": "I"})
    model = model_from_config(cfg)

    @jax.jit
    def at_start(params):
        system = assemble(model.structure, params)
        return observe(0.0, initial.unstretched(system), system)

    p = cfg
    m_sail = p.main_tether.count * (
        p.main_tether.linear_density * p.main_tether.length + p.remote_unit.mass
        + p.aux_tether.linear_density * es.config.aux_chord(p.hub.radius, p.main_tether.length, p.main_tether.count)
    )
    offset = -0.5 * m_sail / (m_sail + p.hub.mass)
    obs = at_start(model.params)
    assert float(obs["hub_sun_distance_increment"]) == 0.0
    assert abs(float(obs["sun_distance_increment"]) - offset) < 1e-12
    assert abs(float(obs["sun_distance"] - obs["hub_sun_distance"]) - offset) < 1e-4  # absolute: 3e-5 m spacing at 1 au
    side = at_start(model_from_config(cfg.replace(**{"attitude.sail_angle_deg": 90.0})).params)
    assert abs(float(side["sun_distance_increment"])) < 1e-12


@pytest.mark.slow
def test_constraints_hold_to_the_papers_tolerance(no_thrust_run):
    """docs/model.md 10.2: |Phi| and |Phi_q q'| stay below 1e-10 over the run."""
    obs, *_ = no_thrust_run
    assert obs["constraint_residual"].max() <= 1e-10


@pytest.mark.slow
def test_energy_and_angular_momentum_are_conserved(no_thrust_run):
    """docs/model.md 10.2: no thrust, no control: energy and angular momentum conserved.

    With rtol = atol = 1e-7 the drift bound is 1e-5 of the system's spin
    kinetic energy (~52 J here) and 1e-7 relative for the angular momentum
    about the CM (1e-7 relative; the gravity-gradient torque, ~1e-13 N m, is far below).
    Gravity is on: the tidal potential is consistent with the tidal force.
    """
    obs, *_ = no_thrust_run
    e = obs["energy"]
    kinetic_scale = 0.5 * 4 * 1.5 * (0.004 * 1001.0) ** 2
    assert np.abs(e - e[0]).max() < 1e-5 * kinetic_scale
    h = obs["angular_momentum"]
    assert np.abs(h - h[0]).max() < 1e-7 * np.linalg.norm(h[0])


def test_thrust_per_unit_length_matches_model():
    """docs/model.md section 5: Table 1 at 1 au gives ~3.09e-7 N/m; 4 tethers x 1 km face-on -> 4 x 0.309 mN."""
    cfg = small_config()
    model = model_from_config(cfg)
    structure, params = model.structure, model.params
    system = assemble(structure, params)
    obs = observe(0.0, initial.unstretched(system), system)
    thrust = np.asarray(obs["thrust_b"])
    assert thrust[0] == pytest.approx(4 * 1000.0 * 3.09e-7, rel=5e-3)
    assert np.abs(thrust[1:]).max() < 1e-12 * thrust[0]


# ---------------------------------------------------- the spinning equilibrium

EQUILIBRIUM_SAILS = {
    "paper's sail": {},
    "3 x 2, no ring": {"main_tether.count": 3, "main_tether.elements": 2, "aux_tether.enabled": False},
    "4 x 20 edge-on, consistent mass": {"main_tether.count": 4, "main_tether.elements": 20,
                                        "attitude.sail_angle_deg": 90.0, "main_tether.mass_matrix": "consistent"},
    "6 x 5 of 10 m at 0.5 rad/s": {"main_tether.count": 6, "main_tether.elements": 5, "main_tether.length": 10.0,
                                   "hub.spin_rate": 0.5},
    "heavy units, 6-element ring": {"remote_unit.mass": 20.0, "aux_tether.elements": 6},
}


@pytest.mark.parametrize("overrides", EQUILIBRIUM_SAILS.values(), ids=EQUILIBRIUM_SAILS.keys())
def test_the_equilibrium_start_is_rigid_spin_of_the_models_forces(overrides):
    """docs/model.md section 6: at the equilibrium start every acceleration is the centripetal ``-w^2 P q``.

    Thrust, gravity and control off, so rigid spin about ``Xb`` at ``w`` is
    a solution of the model; the start's root find (Newton from the analytic
    stretch and the bowed ring) must land on it for sails far from the
    paper's: every coordinate within 2e-8 of ``w^2 (r + L)`` (measured
    7e-12 to 6e-9, the largest on the 10 m sail, where the round-off of
    ``EA x strain`` is largest against the centrifugal scale). Stopped after
    three Newton steps, three of the five sails miss the bound by 4x to
    7e4x; the unstretched start misses it by the whole load, O(1).
    """
    cfg = es.default_config().replace(**{"environment.thrust": False, "environment.gravity": False,
                                         "control.mode": "none", **overrides})
    model = model_from_config(cfg)
    system = assemble(model.structure, model.params)
    y = initial.start(system, "equilibrium")
    accel = vector_field(0.0, y, system).qd
    x_b = initial.body_axes(model.params.sail_angle)[0]
    perp = y.q - x_b[:, None] * (x_b @ y.q)[None, :]
    w = float(model.params.spin_rate)
    scale = w**2 * float(model.params.hub_radius + model.params.main_length)
    assert float(jnp.max(jnp.abs(accel + w**2 * perp))) < 2e-8 * scale


# ---------------------------------------------------- analytic limits, 10.6


def _spinning_tether_config(**overrides):
    base = {
        "aux_tether.enabled": False,
        "environment.thrust": False,
        "environment.gravity": False,
        "initial.state": "equilibrium",
    }
    base.update(overrides)
    return small_config(**base)


@pytest.mark.parametrize("elements", [4, 20])
def test_the_equilibriums_newton_stops_at_round_off(elements):
    """Newton's method for the spinning equilibrium, 4 tethers of 10 km with an aux ring, from its
    analytic guess: it converges quadratically and stops in at most 7 steps (measured 4), at a force
    residual of at most 1e-9 of the centrifugal scale (measured 2e-13 and 5e-12).

    Round-off leaves Newton steps of ~1e-9 m on a 10 km sail (the tethers' rotation about the spin
    axis against the hub is soft), so a stopping test of 1e-10 m on each coordinate never passed and
    every start ran all 100 steps (6 s of a 12 x 40 sail's start).
    """
    cfg = small_sail(**{"initial.state": "equilibrium", "main_tether.length": 10000.0,
                        "main_tether.elements": elements})
    model = model_from_config(cfg)
    system = assemble(model.structure, model.params)
    free, steps, residual = _equilibrium_root(system)
    assert int(steps) <= 7, int(steps)
    assert float(jnp.abs(residual).max()) <= 1e-9


@jax.jit
def _equilibrium_root(system):
    """The equilibrium's tether coordinates (3, n - 4) m, its Newton steps and its scaled residual there."""
    q0, args = initial._equilibrium_guess(system)
    free, steps = initial._root(initial._spinning_residual, q0[:, 4:], args, 1e-10, 1e-10, 100)
    return free, steps, initial._spinning_residual(free, args)


@pytest.mark.slow
def test_steady_root_tension_of_a_spinning_tether_with_tip_mass():
    """docs/model.md 10.6: root tension w^2 [m_ru (r+L) + rho ((r+L)^2 - r^2)/2].

    From the spinning equilibrium the tension stays steady: every saved root
    tension within 1e-3 relative of the continuum value (the discretisation
    error of 4 elements is ~ the half root element's share, 1e-5, and the
    elastic stretch adds eps ~ 1e-4).
    """
    cfg = _spinning_tether_config()
    obs, *_ = run(cfg, 100.0)
    w, r, L, rho, m = 0.004, 1.0, 1000.0, 1.155e-5, 1.5
    expected = w**2 * (m * (r + L) + 0.5 * rho * ((r + L) ** 2 - r**2))
    np.testing.assert_allclose(obs["tension_main"], expected, rtol=1e-3)


@pytest.mark.slow
def test_in_plane_libration_frequency():
    """docs/model.md 10.6: small in-plane libration at w sqrt(r/L) for a tether on a hub of radius r.

    A heavy hub (1e6 kg: inertia 5e5 kg m^2 vs 726 kg m^2 of the sail) spins
    at 0.1 rad/s with 10 m tethers; the remote units get a small tangential
    kick and the libration angle's zero crossings give the period. The
    rigid-pendulum formula holds to O(r/L, m_tether/m_ru, J_sail/J_hub);
    we allow 3%. The tether is made softer (EA = 30 N, strain 0.5%) and
    heavier (1e-3 kg/m, 0.7% of the RU mass) than Table 1 so that the
    element modes (~100 rad/s) do not dictate a millisecond step.
    """
    cfg = _spinning_tether_config(**{
        "hub.mass": 1e6, "hub.spin_rate": 0.1, "main_tether.length": 10.0,
        "main_tether.youngs_modulus": 30.0 / (math.pi * 3.69e-5**2),
        "main_tether.linear_density": 1e-3,
    })
    model = model_from_config(cfg)
    structure = model.structure
    system = assemble(structure, model.params)
    y0 = jax.jit(initial.equilibrium)(system)
    kick = jnp.zeros_like(y0.qd)
    n = structure.main_elements
    for i in range(structure.count):  # tangential velocity 1 mm/s on each tip
        th = 2 * math.pi * i / structure.count
        tangential = jnp.array([0.0, -math.sin(th), math.cos(th)])
        kick = kick.at[:, 4 + i * n + n - 1].set(1e-3 * tangential)
    period = 2 * math.pi / (0.1 * math.sqrt(1.0 / 10.0))
    obs, *_ = run(cfg.replace(**{"output.duration": 3 * period}), 3 * period, State(y0.q, y0.qd + kick))
    theta = obs["libration_angle"][:, 0]
    t = np.linspace(0.0, 3 * period, N_SAVES)
    i = np.nonzero(np.diff(np.sign(theta)) != 0)[0]
    crossings = t[i] - theta[i] * (t[i + 1] - t[i]) / (theta[i + 1] - theta[i])  # linear interpolation
    measured = 2 * np.mean(np.diff(crossings))
    assert measured == pytest.approx(period, rel=0.03)


# ------------------------------------------------------------ command line


def _write_config(path, cfg):
    path.write_text(cfg.to_toml())
    return str(path)


@pytest.mark.slow
def test_cli_run_writes_a_complete_netcdf(tmp_path, capsys):
    """``esail run`` writes every observable with units and the resolved config; exit 0."""
    import xarray as xr

    from esail_jax.cli import main

    cfg = small_config(**{"environment.thrust": False, "output.duration": 100.0,
                          "output.save_interval": 100.0 / (N_SAVES - 1)})
    out = tmp_path / "run.nc"
    assert main(["run", _write_config(tmp_path / "c.toml", cfg), "-o", str(out), "--no-progress"]) == 0
    assert "status: ok" in capsys.readouterr().out
    ds = xr.open_dataset(out, engine="h5netcdf")
    assert ds.sizes["time"] == N_SAVES and ds.sizes["tether"] == 4 and ds.sizes["aux"] == 4
    assert all("units" in ds[v].attrs for v in ds.data_vars)
    assert es.config.load_config_text(ds.attrs["config"]) == cfg
    assert ds.attrs["status"] == "ok"


@pytest.mark.slow
def test_max_steps_keeps_the_computed_part_and_exits_1(tmp_path, capsys):
    """A run stopped by solver.max_steps writes the saved times it reached and exits with 1."""
    import xarray as xr

    from esail_jax.cli import main

    cfg = small_config(**{"environment.thrust": False, "output.duration": 100.0,
                          "output.save_interval": 100.0 / (N_SAVES - 1), "solver.max_steps": 300})
    out = tmp_path / "partial.nc"
    assert main(["run", _write_config(tmp_path / "c.toml", cfg), "-o", str(out), "--no-progress"]) == 1
    err = capsys.readouterr().err
    assert "max_steps" in err and "Traceback" not in err
    ds = xr.open_dataset(out, engine="h5netcdf")
    assert ds.attrs["status"] == "max_steps"
    assert 1 <= ds.sizes["time"] < N_SAVES
    assert np.all(np.isfinite(ds.spin_rate.values))
