"""Tether deployment (docs/model.md section 8): conservation, node insertion, spin-down H / J(L).

One small deploying sail (4 tethers of capacity 3 elements, 100 m -> 300 m at
1 m/s, aux ring of 2 elements, gravity and thrust off, no control) compiled
once. Reel-out starts at 5 s, releases one node at 105 s and ends at 205 s.
Two tests build variants of their own (unequal aux elements with control;
a forward-mode derivative).
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import esail_jax as es
from esail_jax._model import dynamics, hub, initial, observables
from esail_jax._model.dynamics import State
from esail_jax._model.deployment import deployment_length, deployment_segments, insert_node, reel_stop, settled_system
from esail_jax._model.model import model_from_config
from esail_jax._model.gather import nodes
from esail_jax._model.mass import hub_block, hub_rows
from esail_jax._model.system import assemble

L0, L1, SPEED, START, DURATION = 100.0, 300.0, 1.0, 5.0, 215.0


def _config(**extra):
    return es.default_config().replace(**{
        "main_tether.count": 4, "main_tether.elements": 3, "aux_tether.elements": 2,
        "hub.mass": 50.0, "hub.spin_rate": 0.1,
        "deployment.enabled": True, "deployment.initial_length": L0, "deployment.final_length": L1,
        "initial.state": "unstretched",
        "deployment.speed": SPEED, "deployment.start": START,
        "environment.gravity": False, "environment.thrust": False,
        "output.duration": DURATION, "output.save_interval": 5.0, "output.progress": False,
        "solver.rtol": 1e-9, "solver.atol": 1e-9, "solver.method": "dopri8", **extra,
    })


def _start(cfg, kind):
    """The named start of ``cfg``'s deploying sail (on its first segment)."""
    built = model_from_config(cfg)
    _, segments = deployment_segments(built.structure, built.params, jnp.asarray(DURATION))
    return initial.start(assemble(built.structure, built.params, _segment(segments, 0)), kind)


@pytest.fixture(scope="module")
def run():
    # the start is passed in, so that `paying_out` below reuses this compiled solve
    return es.simulate(_config(), y0=_start(_config(), "unstretched"))


@pytest.fixture(scope="module")
def paying_out():
    """The same sail reeled out from t = 0, started from its spinning equilibrium paying out."""
    cfg = _config(**{"deployment.start": 0.0})
    return es.simulate(cfg, y0=_start(cfg, "equilibrium"))


@pytest.fixture(scope="module")
def model():
    built = model_from_config(_config())
    structure, params = built.structure, built.params
    bounds, segments = deployment_segments(structure, params, jnp.asarray(DURATION))
    return structure, params, np.asarray(bounds), segments


def _segment(segments, k):
    return jax.tree.map(lambda x: x[k], segments)


@pytest.mark.slow
def test_segments_and_lengths(model, run):
    structure, params, bounds, segments = model
    # start, insertion at 200 m (t = 105 s), end at 300 m (t = 205 s), zero-length padding
    for t in (START, 105.0, 205.0, DURATION):
        assert np.min(np.abs(bounds - t)) < 1e-9
    assert list(np.asarray(segments.active)[np.diff(bounds) > 0]) == [1, 1, 2, 3]
    t = run.time.values
    expected = L0 + SPEED * np.clip(t - START, 0.0, (L1 - L0) / SPEED)
    # the saved rest lengths are sums of a few exact float64 terms
    np.testing.assert_allclose(run.tether_length_main.values, expected[:, None] + 0 * run.tether_length_main.values,
                               rtol=1e-12)
    chord = 2.0 * (1.0 + expected) * np.sin(np.pi / 4)
    np.testing.assert_allclose(run.tether_length_aux.values[:, 0], chord, rtol=1e-12)


def _deployed(system, x):
    """``x`` (3, n) with the columns of reeled nodes (unused dummies) zeroed."""
    s = system.structure
    keep = jnp.tile(system.node_active[1:], s.count)
    return x.at[:, 4 : 4 + s.count * s.main_elements].multiply(keep)


def _perturbed_state(system):
    """A generic state: the unstretched start stretched 0.1% with a velocity disturbance."""
    y = initial.unstretched(system)
    bump = 1e-3 * jnp.sin(jnp.arange(y.qd.size).reshape(y.qd.shape))
    return State(y.q.at[:, 4:].multiply(1.001), _deployed(system, y.qd + bump.at[:, :4].set(0.0)))


@pytest.mark.parametrize("k", [1, 2])
def test_equations_conserve_mass_momentum_angular_momentum(model, k):
    """d/dt of mass, momentum and angular momentum along the vector field vanish (exactly).

    With no external force, ``d/dt (M q')`` must equal the momentum the reel
    hands over; the time derivative includes the changing mass. Round-off of
    terms ~|H| / 1 s: 1e-10 relative.
    """
    structure, params, _, segments = model
    system = assemble(structure, params, _segment(segments, k))
    y = _perturbed_state(system)
    t = float(segments.t_ref[k]) + 7.0
    field = dynamics.vector_field(t, y, system)

    def mass(t, y):
        return jnp.sum(system.at(t).first_moments * observables._point_mask(system))

    def momentum(t, y):
        return y.qd @ system.at(t).first_moments

    def ang(t, y):
        return observables.angular_momentum(y, system.at(t))

    h0 = ang(t, y)
    for fn, scale in ((mass, mass(t, y)), (momentum, 1.0), (ang, jnp.linalg.norm(h0))):
        _, rate = jax.jvp(fn, (t, y), (1.0, field))
        assert float(jnp.max(jnp.abs(rate))) < 1e-10 * float(scale), fn.__name__
    assert bool(jnp.all(jnp.isfinite(field.qd)))


@pytest.mark.parametrize("k", [1, 2])
def test_hub_rows_and_constraint_solve_inside_a_segment(model, k):
    """7 s into a segment (``M(t)`` no longer ``M(t_ref)``): the hub rows and block of ``M(t)^-1``
    equal the dense inverse's, and the accelerations satisfy the hub's acceleration constraints.

    ``M`` has condition 4e3-7e4 here (the hub against light elements and the reeled nodes'
    unit dummy masses): 1e-9 of the inverse's largest entry; the constraint equation's
    terms are O(|q'|^2) = 2e-2 m/s^2 here: 1e-10 of them.
    """
    structure, params, _, segments = model
    system0 = assemble(structure, params, _segment(segments, k))
    t = float(segments.t_ref[k]) + 7.0
    system_t = system0.at(t)
    mass = np.asarray(system_t.mass_action(jnp.eye(structure.n_points)))
    inv = np.linalg.inv(0.5 * (mass + mass.T))
    scale = np.abs(inv).max()
    np.testing.assert_allclose(np.asarray(hub_rows(system_t)), inv[:4], rtol=0, atol=1e-9 * scale)
    np.testing.assert_allclose(np.asarray(hub_block(system_t)), inv[:4, :4], rtol=0, atol=1e-9 * scale)
    y = _perturbed_state(system0)
    accel = dynamics.evaluate(t, y, system0).accel
    ph, phd = y.q[:, :4], y.qd[:, :4]
    jac = hub.constraint_jacobian(ph)
    beta = params.constraint_stabilization
    terms = (hub.jacobian_action(jac, accel[:, :4]), hub.constraint_curvature(phd),
             2.0 * beta * hub.jacobian_action(jac, phd), beta**2 * hub.constraints(ph, system0.d))
    size = max(float(jnp.max(jnp.abs(x))) for x in terms)
    assert float(jnp.max(jnp.abs(sum(terms)))) < 1e-10 * size


@pytest.mark.slow
def test_a_deployment_at_speed_zero_stands():
    """Speed 0 (allowed when the initial and final lengths agree): the sail stands fully deployed.

    The speed is traced, so it reuses the module's compiled solve; the reels
    stop at the start, so the whole run is the settled sail: lengths fixed
    to 1e-12 and angular momentum conserved to 1e-6, as in the reel-out run.
    (It once divided zero by zero and failed at t = 0.)
    """
    cfg = _config(**{"deployment.speed": 0.0, "deployment.initial_length": L1})
    standing = es.simulate(cfg, y0=_start(cfg, "unstretched"))
    assert standing.attrs["status"] == "ok" and float(standing.time[-1]) == DURATION
    np.testing.assert_allclose(standing.tether_length_main.values, L1, rtol=1e-12)
    h = standing.angular_momentum.values
    assert np.max(np.linalg.norm(h - h[0], axis=1)) < 1e-6 * np.linalg.norm(h[0])


@pytest.mark.slow
def test_the_settled_sail_is_the_deployed_one():
    """After the reels stop the run integrates a standing System; it is the last segment's, exactly.

    Three aux elements, so that the reel-out leaves them unequal (its end
    elements grew, the middle one did not): the settled sail keeps those
    lengths and masses, and its standing code gives the deploying code's
    accelerations and observables to round-off, 1e-12 of each one's
    largest entry.
    """
    built = model_from_config(_config(**{"aux_tether.elements": 3, "control.mode": "hub+remote"}))
    structure, params = built.structure, built.params
    bounds, segments = deployment_segments(structure, params, jnp.asarray(DURATION))
    last = _segment(segments, len(bounds) - 2)
    assert float(last.t_ref) == pytest.approx(float(reel_stop(params))) and float(last.rate) == 0.0
    deployed, settled = assemble(structure, params, last), settled_system(structure, params)
    assert not settled.structure.deployment
    aux = np.asarray(settled.l0_aux[0])
    assert aux[0] == aux[2] > aux[1] and np.sum(aux) == pytest.approx(2.0 * (1.0 + L1) * np.sin(np.pi / 4))
    np.testing.assert_array_equal(np.asarray(settled.l0_aux), np.asarray(deployed.l0_aux))
    y = _perturbed_state(settled)
    t = DURATION - 3.0
    a_deployed = dynamics.vector_field(t, y, deployed).qd
    a_settled = dynamics.vector_field(t, y, settled).qd
    assert float(jnp.max(jnp.abs(a_settled - a_deployed))) < 1e-12 * float(jnp.max(jnp.abs(a_deployed)))
    seen, expected = observables.observe(t, y, settled), observables.observe(t, y, deployed)
    for key in ("energy", "angular_momentum", "linear_momentum", "tension_main", "spin_rate", "r_cm_b"):
        scale = float(jnp.max(jnp.abs(expected[key])))
        assert float(jnp.max(jnp.abs(seen[key] - expected[key]))) <= 1e-12 * scale, key


def test_node_insertion_moves_with_the_paid_out_tether(model):
    """Releasing a node splits the root element along its chord, at the velocity of the material there.

    From the paying-out equilibrium of the one-element sail at the release
    (t = 105 s): the new node lies on the chord where its outer ``l_e``
    begins (1e-12), every other coordinate is unchanged (exactly), and its
    velocity is the paid-out tether's: that of the two-element sail's own
    paying-out equilibrium at the same time, to 1e-3 of the reel speed
    (measured 1.9e-5; the two equilibria differ by their strain). The root
    element's linear velocity field alone gives the node half the reel
    speed too little (measured 0.50): that is what made every release ring.
    """
    structure, params, bounds, segments = model
    before = assemble(structure, params, _segment(segments, 1))  # [5, 105] s, one element deployed
    after = assemble(structure, params, _segment(segments, 2))  # [105, 205] s, two
    t = 105.0
    y = initial.start(before.at(t), "equilibrium")
    new = insert_node(y, before, deployment_length(params, t), _segment(segments, 2).active)
    ne = structure.main_elements
    cols = 4 + ne * np.arange(structure.count) + ne - 2  # the released node of each tether
    others = np.setdiff1d(np.arange(y.q.shape[1]), cols)
    assert float(jnp.max(jnp.abs(new.q[:, others] - y.q[:, others]))) == 0.0
    assert float(jnp.max(jnp.abs(new.qd[:, others] - y.qd[:, others]))) == 0.0
    anchor = y.q[:, :4] @ before.anchor_coeffs
    chord = y.q[:, cols + 1] - anchor
    frac = 1.0 - L0 / (2 * L0)  # the root element is 2 l_e long at the release
    assert float(jnp.max(jnp.abs(new.q[:, cols] - anchor - frac * chord))) < 1e-12 * L1
    steady = initial.start(after.at(t), "equilibrium")
    miss = float(jnp.max(jnp.linalg.norm(new.qd[:, cols] - steady.qd[:, cols], axis=0)))
    assert miss < 1e-3 * SPEED, miss


@pytest.mark.slow
def test_run_conserves_angular_momentum_and_spins_down(run):
    """Over the run (two reel-outs, one insertion): |dH| / |H| < 1e-6 and w_t J(L) = H.

    The integrator's tolerance is 1e-9 over ~1e4 steps; H is conserved by the
    equations exactly (above), so 1e-6 bounds the integration error. The sail
    spin rate follows H / J(L) with J of the straight sail: within 2 % (the
    tethers stretch by ~0.5 %, and coning and libration move mass) while it
    reels out.
    """
    assert run.attrs["status"] == "ok"
    h = run.angular_momentum.values
    assert np.max(np.linalg.norm(h - h[0], axis=1)) < 1e-6 * np.linalg.norm(h[0])
    # exact until the release; there each tether's new node takes the outflow's momentum
    # (~ rho l_e speed / 2 per tether, along it), which cancels over the sail to its asymmetry
    # (measured 2e-5 of one tether's share)
    released = run.time.values >= 105.0
    assert np.max(np.abs(run.linear_momentum.values[~released])) < 1e-9
    share = float(model_from_config(_config()).params.main_linear_density) * L0 * SPEED / 2
    assert np.max(np.abs(run.linear_momentum.values[released])) < 1e-3 * share
    assert float(run.constraint_residual.max()) < 1e-10

    built = model_from_config(_config())
    structure, params = built.structure, built.params
    bounds, segments = deployment_segments(structure, params, jnp.asarray(DURATION))
    # during the reel-out within 2 %; 10 s after its abrupt stop the hub and
    # the ring still exchange momentum through the tethers (measured 4.6 %)
    for t, tol in ((0.0, 0.02), (50.0, 0.02), (100.0, 0.02), (150.0, 0.02), (DURATION, 0.06)):
        k = int(np.searchsorted(np.asarray(bounds), t, side="right") - 1)
        k = min(k, len(bounds) - 2)
        system = assemble(structure, params, _segment(segments, k)).at(t)
        q = initial._radial_positions(system, lambda arc: arc)
        omega_x = _deployed(system, jnp.cross(jnp.array([1.0, 0.0, 0.0])[:, None], q, axis=0))
        inertia = float(jnp.sum(omega_x * system.mass_action(omega_x)))
        w = float(run.spin_rate.sel(time=t, method="nearest"))
        assert abs(w * inertia - float(np.linalg.norm(h[0]))) < tol * float(np.linalg.norm(h[0])), t
    # the spin falls as the sail grows: J(300 m) / J(100 m) ~ 7
    assert float(run.spin_rate[-1]) < 0.25 * float(run.spin_rate[0])


@pytest.mark.parametrize("k", [0, 3])
def test_equilibrium_start_of_a_deploying_sail(model, k):
    """The spinning equilibrium of a part-deployed sail is a rigid rotation of the model's forces.

    Before the reel-out (one element of 100 m deployed) and after the node
    release (all three): at the equilibrium start every coordinate's
    acceleration is the centripetal ``-w^2 P q`` of rigid spin about ``Xb``
    (no thrust, gravity or control here), to 1e-9 of ``w^2 (r + L)``
    (measured 3e-14 and 2e-11; the root find's tolerance is 1e-10 of the
    force scale). The unstretched start
    fails this by the whole centrifugal load (its tethers carry none).
    Nodes still on the reel stay at their anchor, at rest.
    """
    structure, params, _, segments = model
    seg = _segment(segments, k)
    system = assemble(structure, params, seg)
    y = initial.start(system, "equilibrium")
    field = dynamics.vector_field(float(seg.t_ref), y, system)
    x_b = initial.body_axes(params.sail_angle)[0]
    perp = y.q - x_b[:, None] * (x_b @ y.q)[None, :]
    w = float(params.spin_rate)
    scale = w**2 * (1.0 + float(seg.length))
    error = _deployed(system, field.qd + w**2 * perp)
    assert float(jnp.max(jnp.abs(error))) < 1e-9 * scale
    stretch = float(jnp.max(jnp.abs(_deployed(system, y.q - initial.unstretched(system).q))))
    assert stretch > 1e-4 * float(seg.length)  # pre-stretched, not the unstretched start
    reeled = 1.0 - initial._deployed(system)
    anchors = jnp.repeat(y.q[:, :4] @ system.anchor_coeffs, structure.main_elements, axis=1)
    n_main = structure.count * structure.main_elements
    assert float(jnp.max(jnp.abs((y.q[:, 4 : 4 + n_main] - anchors) * reeled[4 : 4 + n_main]))) < 1e-12 * float(seg.length)
    assert float(jnp.max(jnp.abs(y.qd * reeled))) == 0.0


@pytest.mark.parametrize("k", [1, 2])
def test_equilibrium_start_during_the_reel_out_is_paying_out(model, k):
    """During the reel-out the equilibrium start moves with the reel: no snatch when it begins.

    Every deployed node moves out radially at the reel speed on top of the
    rigid spin, so the elements beyond the root keep their length (their
    strain rate vanishes to round-off) and the root element's chord grows at
    the reel speed, as its rest length does (1e-12 relative).
    """
    structure, params, _, segments = model
    seg = _segment(segments, k)
    system = assemble(structure, params, seg)
    y = initial.start(system, "equilibrium")
    assert float(seg.rate) == SPEED
    _, main, _ = nodes(y.q, structure, system.anchor_coeffs, system.active)
    _, main_d, _ = nodes(y.qd, structure, system.anchor_coeffs, system.active)
    xa, xb = main[:, :, :-1], main[:, :, 1:]
    va, vb = main_d[:, :, :-1], main_d[:, :, 1:]
    chord = jnp.linalg.norm(xb - xa, axis=0)
    growth = jnp.sum((xb - xa) * (vb - va), axis=0) / jnp.where(chord > 0, chord, 1.0)  # d|x_b - x_a|/dt
    root = structure.main_elements - int(seg.active)
    np.testing.assert_allclose(np.asarray(growth[:, root]), SPEED, rtol=1e-12)
    assert np.max(np.abs(growth[:, root + 1 :]), initial=0.0) < 1e-12 * SPEED
    assert np.max(np.abs(growth[:, :root]), initial=0.0) == 0.0  # on the reel


@pytest.mark.slow
def test_paying_out_start_keeps_the_tethers_taut(run, paying_out):
    """From the paying-out equilibrium no element goes slack while the reels run; from the nominal length they do.

    A reel-out that starts at full speed from a sail whose tethers are at
    rest snatches them slack within a fraction of a second (their 0.5 %
    stretch is paid out in 0.5 s); the paying-out start moves with the reel.
    (The reels' abrupt stop at 200 s is a snatch too: the remote units fly on
    and bounce, and the tethers are slack at the last saves of both runs.)
    The run conserves angular momentum as the fixture's does (1e-6).
    """
    assert paying_out.attrs["status"] == "ok"
    reeling = paying_out.time.values <= (L1 - L0) / SPEED
    assert np.max(paying_out.slack_elements.values[reeling]) == 0.0
    reeling = (run.time.values >= START) & (run.time.values <= START + (L1 - L0) / SPEED)
    assert np.max(run.slack_elements.values[reeling]) > 0.0
    h = paying_out.angular_momentum.values
    assert np.max(np.linalg.norm(h - h[0], axis=1)) < 1e-6 * np.linalg.norm(h[0])
    assert float(paying_out.tether_length_main[-1, 0]) == pytest.approx(L1, rel=1e-12)


def test_spinning_sail_inertia_against_the_flat_budget(monkeypatch):
    """``reproduce_deployment``'s two budgets: the spinning sail's inertia is the flat sail's plus its stretch and bow.

    The deployment example's sail at a reduced final length (4 tethers of
    2 elements, 2 km), in its spinning equilibrium at 0.0045 rad/s. Without
    the auxiliary ring the only difference from the flat sail is the stretch
    of the tethers, which moves the remote units (nearly all of the inertia)
    out by their strain ``T / EA``: the inertia grows by ``2 T / EA`` to 10 %
    (measured 4.08e-4 against 4.06e-4; linear elements integrate ``r^2``
    exactly, and the tether's own mass, 1.5 % of the remote unit's, strains
    less near the hub). With the ring its heavy chords bow outward under
    their centrifugal load: +2.7 %, 66x the stretch (bound 20x).
    """
    import importlib
    from pathlib import Path

    examples = Path(__file__).resolve().parents[1] / "examples"
    monkeypatch.syspath_prepend(str(examples))
    rd = importlib.import_module("reproduce_deployment")

    cfg = es.load_config(examples / "deployment_1km_10km.toml").replace(**{
        "main_tether.count": 4, "main_tether.elements": 2, "deployment.final_length": 2000.0})
    w, length = 0.0045, 2000.0
    bare = cfg.replace(**{"aux_tether.enabled": False})
    mt = bare.main_tether
    tip_tension = w**2 * bare.remote_unit.mass * (bare.hub.radius + length)
    strain = tip_tension / (mt.youngs_modulus * np.pi * mt.radius**2)
    ratio = rd.spinning_inertia(bare, [w])[0] / rd.spin_inertia(bare, length)
    assert abs((ratio - 1.0) / (2.0 * strain) - 1.0) < 0.1
    ringed = rd.spinning_inertia(cfg, [w])[0] / rd.spin_inertia(cfg, length)
    assert ringed - 1.0 > 20.0 * (ratio - 1.0)


@pytest.mark.slow
def test_forward_derivative_through_a_reel_out_and_its_stop_matches_finite_differences():
    """d(hub spin at 8 s) / d(hub gain) through a reel-out, the reels' stop and the settled sail,
    forward mode, against central differences.

    100 -> 160 m at 10 m/s from 0.5 s: two of the three elements on the reel
    at first, one released at 1.17 s, the last at the reels' stop (6.5 s),
    then 1.5 s of the settled sail (its own solve). The
    reeled elements have both nodes at the anchor, where ``|d|`` has an
    infinite slope; taken plainly, its ``0 * inf`` made every derivative of a
    deploying run NaN. rtol 1e-10: measured 7e-8 relative against the
    differences at h = 1e-3 (which agree with h = 1e-2 to 1.7e-6), so 1e-5.
    """
    cfg = _config(**{"deployment.start": 0.5, "deployment.final_length": 160.0, "deployment.speed": 10.0,
                     "output.duration": 8.0, "output.save_interval": 1.0,
                     "control.mode": "hub", "control.desired_spin_rate": 0.05, "control.gain_hub": 1.0,
                     "control.max_torque": 100.0, "solver.rtol": 1e-10, "solver.atol": 1e-10})
    f = es.observables_fn(cfg, wrt=["control.gain_hub"], adjoint="forward")
    loss = jax.jit(lambda v: f(v)["hub_spin_rate"][-1])
    v0 = f.values0
    derivative = float(jax.jacfwd(loss)(v0)["control.gain_hub"])
    h = 1e-3
    plus, minus = (float(loss({"control.gain_hub": v0["control.gain_hub"] + s})) for s in (h, -h))
    assert np.isfinite(derivative)
    assert abs(derivative - (plus - minus) / (2 * h)) < 1e-5 * abs(derivative)
