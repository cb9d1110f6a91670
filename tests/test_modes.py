"""Linear modes, Campbell diagram, Floquet multipliers and their derivatives (esail_jax._drivers.modes).

Each claim is checked against something computed another way: closed forms
of a spinning tether with a tip mass, the hub-tilt stiffness ``k = m r T / 2``,
a time-domain run, finite differences of the eigenvalues.
"""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.optimize

import esail_jax as es
from esail_jax.cli import main as cli_main
from esail_jax._model.deployment import deployment_segments
from esail_jax._model.dynamics import State, vector_field
from esail_jax._model.linear import frequency_bound
from esail_jax._model.model import model_from_config
from esail_jax._model.system import assemble
from esail_jax._solvers.integrate import step_limit
from esail_jax._solvers.rk4 import IMAGINARY_LIMIT

# 12 tethers of 2 elements, no ring, no thrust: the paper's tethers, remote units and hub, cheap
SMALL = {"main_tether.elements": 2, "aux_tether.enabled": False, "environment.thrust": False}


def small(**extra):
    return es.default_config().replace(**{**SMALL, **extra})


@pytest.fixture(scope="module")
def small_modes():
    return es.modes(small())


def one_tether(**extra):
    """One tether with a remote unit on a hub too heavy to move: the closed forms' setting."""
    keys = {"main_tether.count": 1, "main_tether.elements": 10, "aux_tether.enabled": False,
            "environment.thrust": False, "environment.gravity": False, "hub.mass": 1e9}
    return es.default_config().replace(**{**keys, **extra})


def tip_mass_root(ratio):
    """The lowest root of ``x tan x = ratio`` (a string or bar fixed at one end with a tip mass)."""
    return scipy.optimize.brentq(lambda x: x * np.tan(x) - ratio, 1e-9, np.pi / 2 - 1e-12)


def pick(ds, label, harmonic=None):
    sel = ds.label.values == label
    if harmonic is not None:
        sel &= ds.harmonic.values == harmonic
    return ds.frequency.values[sel]


def test_axial_bounce_of_a_tether_with_a_tip_mass_is_the_closed_form():
    # a bar of EA, rho, L fixed at one end with a tip mass M: beta L tan(beta L) = rho L / M,
    # omega = sqrt(EA / rho) beta. Spun at 1e-4 rad/s, whose effects on omega^2 are ~6 w^2 / omega^2
    # ~ 3e-6; the FE error of 10 consistent elements ~(beta h)^2 / 24 ~ 3e-5 at most. Tolerance 3e-5.
    cfg = one_tether(**{"hub.spin_rate": 1e-4})
    mt = cfg.main_tether
    ea = mt.youngs_modulus * np.pi * mt.radius**2
    x = tip_mass_root(mt.linear_density * mt.length / cfg.remote_unit.mass)
    got = pick(es.modes(cfg), "remote-unit bounce")[0]
    assert got == pytest.approx(np.sqrt(ea / mt.linear_density) * x / mt.length, rel=3e-5)


def test_axial_bounce_of_a_spinning_light_tether_is_the_epicyclic_closed_form():
    # a light tether (rho L / M ~ 1e-8) at 0.008 rad/s: the tip mass on a spring whose tangent
    # stiffness is that of the Green-Lagrange strain, N = EA (lam^2 - 1) / 2, force N lam:
    # k = EA (3 lam^2 - 1) / (2 L) at the stretch lam of T = M w^2 r_tip; free to lag (the tether's
    # lag stiffness is M w^2 R / L), so angular momentum is kept and omega^2 = k / M + 3 w^2
    # (a linear spring would give k = EA / L: 6 w^2 in all, measured 6.0004 w^2); the tether's own
    # mass adds rho L / 3 to M (Rayleigh, 2e-6). Tolerance 2e-7.
    w = 0.008
    cfg = one_tether(**{"hub.spin_rate": w, "main_tether.linear_density": 1e-9})
    mt, m, r = cfg.main_tether, cfg.remote_unit.mass, cfg.hub.radius
    ea = mt.youngs_modulus * np.pi * mt.radius**2
    lam = scipy.optimize.brentq(lambda lam: ea * (lam**3 - lam) / 2 - m * w**2 * (r + lam * mt.length), 1.0, 1.1)
    k = ea * (3 * lam**2 - 1) / (2 * mt.length)
    got = pick(es.modes(cfg), "remote-unit bounce")[0]
    assert got == pytest.approx(np.sqrt(k / (m + mt.linear_density * mt.length / 3) + 3 * w**2), rel=2e-7)


def test_transverse_modes_of_one_spinning_tether_are_the_closed_forms():
    # a light tether (rho L / M ~ 1e-8) of length L on a hub of radius R: tension T = w^2 M (R + L);
    # out of plane the tip mass swings as a pendulum, omega^2 = T / (M L); in plane the centrifugal
    # force's tangential part w^2 v softens it by w^2. Corrections: tether mass ~1e-8, strain
    # ~1e-5 (the stretched length is used); the lag's Coriolis coupling to the axial mode shifts its
    # omega^2 by ~4 w^2 / omega_axial^2 = 3e-5. Tolerances 1e-5 (flap) and 5e-5 (lag).
    cfg = one_tether(**{"main_tether.length": 100.0, "hub.radius": 10.0, "main_tether.linear_density": 1e-9})
    ds = es.modes(cfg)
    w, r, m = cfg.hub.spin_rate, cfg.hub.radius, cfg.remote_unit.mass
    mt = cfg.main_tether
    ea = mt.youngs_modulus * np.pi * mt.radius**2
    tension = w**2 * m * (r + mt.length)
    length = mt.length * (1 + tension / ea)
    flap = pick(ds, "remote-unit out-of-plane")[0]
    lag = pick(ds, "remote-unit in-plane")[0]
    assert flap == pytest.approx(w * np.sqrt((r + length) / length), rel=1e-5)
    assert lag == pytest.approx(w * np.sqrt(r / length), rel=5e-5)


def test_hub_tilt_is_held_by_the_anchor_pulls(small_modes):
    # k = m r T / 2 (each tether's root tension T on an anchor at radius r tilted by theta pulls with
    # lever r theta sin(phi)); with the spin's gyroscopic coupling the inertial tilt frequencies are
    # [Jx w +- sqrt(Jx^2 w^2 + 4 Jt k)] / (2 Jt), seen from the spinning frame shifted by -w. Left
    # out: the tethers' stretch in the tension (1e-3) and their bending under the anchors' pull.
    # Measured 6e-4 apart; tolerance 2e-3.
    cfg = small()
    w, mass, rad, height = cfg.hub.spin_rate, cfg.hub.mass, cfg.hub.radius, cfg.hub.height
    mt = cfg.main_tether
    r_tip = rad + mt.length
    tension = w**2 * (cfg.remote_unit.mass * r_tip + 0.5 * mt.linear_density * (r_tip**2 - rad**2))
    k = mt.count * rad * tension / 2
    jx, jt = mass * rad**2 / 2, mass * (3 * rad**2 + height**2) / 12
    root = np.sqrt((jx * w) ** 2 + 4 * jt * k)
    expected = sorted([abs((jx * w + root) / (2 * jt) - w), abs((jx * w - root) / (2 * jt) - w)])
    got = sorted(pick(small_modes, "hub tilt"))
    assert len(got) == 2
    np.testing.assert_allclose(got, expected, rtol=2e-3)


def test_no_constraint_modes_and_no_dependence_on_the_stabilization(small_modes):
    # 2 (3n - 6) eigenvalues (one mode per conjugate pair, each real one a mode); the Baumgarte terms
    # vanish on the constraint manifold, so a tenfold constraint_stabilization changes no frequency
    # beyond round-off of the largest (1e-9 relative).
    n = 4 + 12 * 2
    oscillating = int((small_modes.frequency > 1e-9 * small_modes.frequency.max()).sum())
    assert 2 * oscillating + (small_modes.sizes["mode"] - oscillating) == 2 * (3 * n - 6)
    assert small_modes.attrs["tangent_leak"] < 1e-8
    other = es.modes(small(**{"solver.constraint_stabilization": 10.0}))
    scale = float(small_modes.frequency.max())
    np.testing.assert_allclose(np.sort(other.frequency.values), np.sort(small_modes.frequency.values),
                               atol=1e-9 * scale)


@pytest.mark.slow
def test_a_run_started_along_the_bounce_rings_at_its_frequency(small_modes):
    # 0.05 m along the collective bounce: every tether's root tension oscillates at the mode's
    # frequency (a least-squares sine fit over 20 periods; tolerance 1e-3, the amplitude's
    # nonlinearity is ~1e-4 of the stretch) and all twelve stay in phase (spread 1e-3 of the swing).
    cfg = small(**{"output.duration": 900.0, "output.save_interval": 1.5, "output.progress": False})
    freq = pick(small_modes, "remote-unit bounce", 0)[0]
    run = es.simulate(cfg, y0=es.excited_state(cfg, "remote-unit bounce", 0.05))
    t = run.time.values
    tension = run.tension_main.values  # (time, tether) at the root
    swing = tension[:, 0] - tension[:, 0].mean()

    def misfit(p):
        return swing - p[0] * np.cos(p[1] * t) - p[2] * np.sin(p[1] * t)

    fit = scipy.optimize.least_squares(misfit, [swing[0], freq, 0.0])
    assert fit.x[1] == pytest.approx(freq, rel=1e-3)
    spread = np.max(np.abs(tension - tension[:, :1]))
    assert spread < 1e-3 * np.ptp(tension[:, 0])


@pytest.mark.slow
def test_floquet_about_the_equilibrium_agrees_with_the_eigenvalues():
    # about a state at rest the monodromy is exp(A T): its fastest growth is the largest real part
    # of the eigenvalues, the solar tide's sqrt(3) n-like instability of the sail's CM (2.8e-7 1/s),
    # by a time integration instead of an eigensolver; tolerance 1e-3 (RK4 at 1 / max|lambda|).
    cfg = small(**{"environment.thrust": False})
    ds = es.modes(cfg)
    fl = es.floquet(cfg, period=300.0)
    assert fl.attrs["max_growth_rate"] == pytest.approx(float(ds.growth_rate.max()), rel=1e-3)
    assert float(ds.growth_rate.max()) > 1e-7


@pytest.fixture(scope="module")
def bounce_floquet():
    cfg = small()
    return cfg, es.floquet(cfg, excite=("remote-unit bounce", 4.0))


@pytest.mark.slow
def test_hub_tilt_growth_from_floquet_matches_a_run(bounce_floquet):
    # the sail ringing in its collective bounce at 4 m (a third of the tips' stretch) pumps the hub
    # tilt near twice its frequency (Mathieu); the run's tilt rate grows from the orbital rate's
    # part across the hub axis (2e-7 rad/s, the seed) at the multiplier's rate. The fit of a beating
    # envelope over ~5 e-foldings: tolerance 10 %.
    cfg, fl = bounce_floquet
    tilt = fl.where(fl.label == "hub tilt", drop=True)
    rate = float(tilt.growth_rate[0])
    assert rate > 1e-3 and not fl.attrs["stable"]
    run_cfg = cfg.replace(**{"output.duration": 2400.0, "output.save_interval": 5.0, "output.progress": False})
    run = es.simulate(run_cfg, y0=es.excited_state(run_cfg, "remote-unit bounce", 4.0))
    t = run.time.values
    w = np.hypot(run.hub_omega_b.values[:, 1], run.hub_omega_b.values[:, 2])
    window = fl.attrs["period"] * 2
    starts = np.arange(0.0, t[-1] - window, window)
    env = np.array([w[(t >= a) & (t < a + window)].max() for a in starts])
    mid = starts + window / 2
    grow = (env > 30 * env[0]) & (env < 1e-3)
    assert grow.sum() >= 4
    measured = np.polyfit(mid[grow], np.log(env[grow]), 1)[0]
    assert measured == pytest.approx(rate, rel=0.1)


@pytest.mark.slow
def test_a_heavy_hub_is_stable_where_the_paper_hub_is_not(bounce_floquet):
    # a hub 100 times heavier moves its tilt (~1/sqrt(m)) far below half the bounce: no growth
    cfg, fl = bounce_floquet
    heavy = es.floquet(cfg.replace(**{"hub.mass": 1e5}), excite=("remote-unit bounce", 4.0))
    tilt = heavy.where(heavy.label == "hub tilt", drop=True)
    assert float(tilt.growth_rate.max()) < 1e-2 * float(fl.where(fl.label == "hub tilt", drop=True).growth_rate[0])


@pytest.mark.slow
def test_frequency_derivatives_match_finite_differences():
    # central differences with steps 1e-3 (hub mass) and 1e-4 (remote-unit mass) relative: truncation
    # ~1e-7, round-off of the frequencies ~1e-12 / step; tolerance 1e-5 relative
    cfg = small()
    sens = es.mode_sensitivity(cfg, ["hub.mass", "remote_unit.mass"])
    tilt = int(np.flatnonzero(sens.label.values == "hub tilt")[0])
    bounce = int(np.flatnonzero((sens.label.values == "remote-unit bounce") & (sens.harmonic.values == 0))[0])

    def both(ds):
        return np.array([pick(ds, "hub tilt")[0], pick(ds, "remote-unit bounce", 0)[0]])

    for key, step in (("hub.mass", 1.0), ("remote_unit.mass", 1.5e-4)):
        up = both(es.modes(cfg.replace(**{key: cfg[key] + step})))
        down = both(es.modes(cfg.replace(**{key: cfg[key] - step})))
        fd = (up - down) / (2 * step)
        ad = sens.d_frequency.sel(key=key).values[[tilt, bounce]]
        np.testing.assert_allclose(ad, fd, rtol=1e-5, atol=1e-9 * np.max(np.abs(fd)))


def test_campbell_follows_the_tilt_through_the_hub_mass():
    # the tracked tilt branch against the hub mass keeps the closed form of the tilt test at every
    # value (a wrong assignment jumps to another branch); its meeting with half the bounce is flagged
    cfg = small()
    masses = [400.0, 700.0, 1000.0, 1600.0]
    c = es.campbell(cfg, "hub.mass", masses, max_frequency=0.3)
    branch = int(np.flatnonzero(c.label.values == "hub tilt")[0])
    f = c.frequency.values[:, branch]
    assert np.all(np.diff(f) < 0)  # a heavier hub tilts more slowly
    np.testing.assert_allclose(f[1:] / f[:-1], np.sqrt(np.array(masses[:-1]) / masses[1:]), rtol=0.05)
    lows = c.resonance_modes.values[:, 0]
    highs = c.resonance_modes.values[:, 1]
    flagged = {(c.label.values[i], c.label.values[j]) for i, j in zip(lows, highs)}
    assert ("hub tilt", "remote-unit bounce") in flagged


def test_modes_refuse_a_deploying_sail_and_bad_options():
    with pytest.raises(es.ConfigError, match="deployment.enabled"):
        es.modes(es.default_config().replace(**{"deployment.enabled": True}))
    with pytest.raises(es.ConfigError, match="periods"):
        es.floquet(small(), periods=0)
    with pytest.raises(es.ConfigError, match="excite"):
        es.floquet(small(), excite=("wobble", 1.0))
    with pytest.raises(es.ConfigError, match="structural"):
        es.campbell(small(), "main_tether.count", [4, 6])


def test_cli_modes_prints_the_table_and_writes_the_file(tmp_path, capsys):
    out = tmp_path / "modes.nc"
    args = ["modes", "--set", "main_tether.elements=2", "--set", "aux_tether.enabled=false",
            "--set", "environment.thrust=false", "-o", str(out), "--top", "5"]
    assert cli_main(args) == 0
    text = capsys.readouterr().out
    assert "hub" in text or "remote-unit" in text
    import xarray as xr

    with xr.open_dataset(out, engine="h5netcdf") as ds:
        assert "frequency" in ds and ds.frequency.attrs["units"] == "rad/s"
    assert cli_main(["modes", "--top", "0", "-o", str(out)]) == 2


def test_the_modes_figures_draw(small_modes, tmp_path):
    from esail_jax import plot as ep
    import xarray as xr

    c = es.campbell(small(), "hub.mass", [800.0, 1200.0], max_frequency=0.3)
    tilt = int(np.flatnonzero(small_modes.label.values == "hub tilt")[0])
    grid = xr.Dataset({"max_growth_rate": (("a", "b"), [[0.0, 0.01], [0.02, 0.0]]),
                       "stable": (("a", "b"), [[True, False], [False, True]])},
                      coords={"a": [1.0, 2.0], "b": [3.0, 4.0]}, attrs={"threshold": 1e-6})
    figures = {"spectrum": ep.spectrum(small_modes), "shape": ep.mode_shape(small_modes, tilt),
               "campbell": ep.campbell_diagram(c, max_frequency=0.3), "map": ep.stability_figure(grid)}
    for name, fig in figures.items():
        path = ep.save(fig, tmp_path / f"{name}.png")
        assert path.stat().st_size > 10_000, name  # a drawn figure, not a blank canvas


@pytest.mark.slow
def test_a_stability_map_over_hub_mass_finds_the_heavy_hub_stable():
    # the map's hub-tilt growth per point: the paper's hub (1000 kg) ringing at 4 m grows (the
    # Floquet test above), a 100x heavier one does not; threshold 1e-3 1/s (an e-folding of 17 min)
    m = es.stability_map(small(), {"hub.mass": [1000.0, 1e5], "remote_unit.mass": [1.5]},
                         excite=("remote-unit bounce", 4.0), threshold=1e-3)
    tilt = m.growth_rate.sel(label="hub tilt").values[:, 0]
    assert tilt[0] > 1e-3 > tilt[1]
    assert m.max_growth_rate.values[0, 0] >= tilt[0]


# sails whose fastest mode is bounded by different things: uniform chains (consistent and lumped mass),
# one short element carrying a remote unit, tiny fast elements, heavy remote units on a fine ring
BOUNDED = {
    "4 x 8, consistent": {"main_tether.count": 4, "main_tether.elements": 8, "aux_tether.elements": 2},
    "4 x 8, lumped": {"main_tether.count": 4, "main_tether.elements": 8, "aux_tether.elements": 2,
                      "main_tether.mass_matrix": "lumped", "aux_tether.mass_matrix": "lumped"},
    "3 x 10 m of one element": {"main_tether.count": 3, "main_tether.length": 10.0, "main_tether.elements": 1,
                                "aux_tether.enabled": False, "hub.spin_rate": 0.1},
    "6 x 10 m of 5, 0.5 rad/s": {"main_tether.count": 6, "main_tether.length": 10.0, "main_tether.elements": 5,
                                 "hub.spin_rate": 0.5, "aux_tether.elements": 3},
    "4 x 6, 20 kg units": {"main_tether.count": 4, "main_tether.elements": 6, "remote_unit.mass": 20.0,
                           "aux_tether.elements": 6},
}


@pytest.mark.slow
@pytest.mark.parametrize("case", BOUNDED)
def test_the_frequency_bound_is_above_the_fastest_mode_and_close_to_it(case):
    """``linear.frequency_bound`` (what caps RK4's step) against the fastest of ``es.modes`` (the Jacobian's
    eigenvalues at the equilibrium, thrust and gravity off): never below it (a step past the true limit
    grows the mode), and within 10 % above (measured 2-8 %; the paper's sail 3.5 %). The element bound
    alone (Irons') was 400x too high on the one-element tethers, whose remote units bound the mode."""
    cfg = es.default_config().replace(**{"environment.thrust": False, "environment.gravity": False, **BOUNDED[case]})
    fastest = float(es.modes(cfg).frequency.max())
    model = model_from_config(cfg)
    bound = float(frequency_bound(assemble(model.structure, model.params), es.start(model).q))
    assert fastest <= bound <= 1.1 * fastest, bound / fastest


# deploying sails whose first phase has one or two elements out, consistent or lumped, with or without the ring
DEPLOYING = {
    "one element out": {"deployment.initial_length": 500.0},
    "two elements out": {"deployment.initial_length": 1200.0},
    "one out, lumped": {"deployment.initial_length": 600.0, "main_tether.mass_matrix": "lumped",
                        "aux_tether.mass_matrix": "lumped"},
    "one out, 20 kg units, no ring": {"deployment.initial_length": 700.0, "aux_tether.enabled": False,
                                      "remote_unit.mass": 20.0},
}


def _fastest_eigenvalue(system, state, t):
    """The largest ``|lambda|`` (1/s) of the vector field's Jacobian at ``state`` and ``t`` (s), on the full state."""
    shape, n = state.q.shape, state.q.size

    def field(x):
        rate = vector_field(t, State(x[:n].reshape(shape), x[n:].reshape(shape)), system)
        return jnp.concatenate([rate.q.ravel(), rate.qd.ravel()])

    jacobian = jax.jacfwd(field)(jnp.concatenate([state.q.ravel(), state.qd.ravel()]))
    return float(np.max(np.abs(np.linalg.eigvals(np.asarray(jacobian)))))


@pytest.mark.slow
def test_a_deploying_sails_step_limit_holds_through_its_first_phase():
    """The step limit of a deploying sail (``integrate.step_limit`` over a phase between node releases,
    from the bounds at its two ends) against the Jacobian's fastest eigenvalue at the phase's start,
    middle and end, from the state the run reaches there: never past the true limit (the root element
    lengthens and the remote units lose stowed aux tether while the reels pay out), and within 1.4x of
    it at the start (measured 1.02-1.19x; loosest with one element of 500-700 m out). The fastest eigenvalue
    falls through each phase (0.68 -> 0.41 rad/s with one element out, 14.9 -> 12.5 with two).
    The constraint stabilisation is off, so that no eigenvalue is the constraints' (1/s)."""
    for name, changes in DEPLOYING.items():
        cfg = es.default_config().replace(**{
            "deployment.enabled": True, "deployment.final_length": 2000.0, "main_tether.length": 2000.0,
            "main_tether.count": 4, "main_tether.elements": 4, "aux_tether.elements": 2,
            "environment.thrust": False, "environment.gravity": False, "solver.constraint_stabilization": 0.0,
            "output.duration": 3000.0, "output.progress": False, **changes})
        model = model_from_config(cfg)
        y0 = es.start(model)
        bounds, segments = deployment_segments(model.structure, model.params, model.controls.duration)
        first = int(np.flatnonzero(np.diff(np.asarray(bounds)) > 0)[0])  # the first phase of nonzero length
        t0, t1 = float(bounds[first]), float(bounds[first + 1])
        system = assemble(model.structure, model.params, jax.tree.map(lambda x: x[first], segments))
        limit = float(step_limit("rk4", system, y0.q, t0, t1))
        fastest = []
        for t in (t0, 0.5 * (t0 + t1), t1):
            state = y0 if t == 0.0 else es.solve(eqx.tree_at(lambda m: m.controls.duration, model, t), y0).final
            fastest.append(_fastest_eigenvalue(system, state, t))
        assert max(fastest) * limit <= 0.99 * IMAGINARY_LIMIT, (name, fastest, limit)
        assert 0.99 * IMAGINARY_LIMIT <= 1.4 * fastest[0] * limit, (name, fastest, limit)
