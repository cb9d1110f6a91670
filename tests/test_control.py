"""Spin-rate control (docs/model.md section 7, section 10 item 6).

Everything runs on one small sail: 4 main tethers of 10 m, one element each,
a one-element aux ring, gravity and thrust off (so the control is the only
external torque), started from its exact spinning equilibrium (built here
from the radial force balance of :func:`total_inertia`; passing it as
``y0`` keeps the equilibrium solver out of the compiled solve). Its only
free nodes are the remote units, whose axial mode (sqrt(EA / (L m_ru)) ~
4.5 rad/s) sets the step size: ~5 steps per simulated second.

The spin rate is 0.2 rad/s (w_des 0.22): hub and ring exchange angular
momentum through the tethers with a libration period of ~2 pi / (w sqrt(r/L
(1 + J_ring/J_hub))) ~ 65 s, so a controller time constant J_total / kappa
of ~300 s sees the sail as one rigid body, which is what the law
``J_total dw/dt = sat(kappa (w_des - w))`` assumes. (At the paper's 0.004
rad/s the same sail's libration period is ~50 min; the paper-scale runs are
examples/reproduce_control.py.)

Two structures are compiled for the whole module (mode "hub+remote" with
the hard clip and with the smooth saturation); every run has N_SAVES saved
times. The hub-only law is run with gain_remote = 0 (the remote force is
then exactly zero); that modes "hub" and "none" drop the other actuators is
checked on the vector field itself (a small jitted evaluation).
"""

import dataclasses
import math

import diffrax
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import esail_jax as es
from esail_jax._model import initial
from esail_jax._model.dynamics import State, evaluate
from esail_jax._model.observables import angular_momentum
from esail_jax._model.model import model_from_config
from esail_jax._drivers.simulate import solve
from esail_jax._model.system import assemble

N_SAVES = 201
W0, W_DES = 0.2, 0.22
TAU_MAX, F_MAX = 0.04, 0.01


def base_config(**overrides):
    """The module's small sail (see the module docstring)."""
    base = {
        "main_tether.count": 4,
        "main_tether.length": 10.0,
        "main_tether.elements": 1,
        "aux_tether.elements": 1,
        "hub.spin_rate": W0,
        "environment.gravity": False,
        "environment.thrust": False,
        "control.mode": "hub+remote",
        "control.desired_spin_rate": W_DES,
        "control.max_torque": TAU_MAX,
        "control.max_force": F_MAX,
        "solver.rtol": 1e-9,
        "solver.atol": 1e-9,
        "solver.method": "dopri8",
        "output.progress": False,
    }
    base.update(overrides)
    return es.default_config().replace(**base)


def equilibrium_state(cfg):
    """The sail's spinning equilibrium: RUs at the radius R of :func:`total_inertia`, rigid spin.

    The unstretched start scaled radially (only RU nodes are free: the aux
    tethers have no interior nodes), with the rigid-rotation velocities.
    """
    model = model_from_config(cfg)
    structure, params = model.structure, model.params
    system = assemble(structure, params)
    _, big_r = total_inertia(cfg)
    q = initial.unstretched(system).q
    r_tip = cfg.hub.radius + cfg.main_tether.length
    q = q.at[:, 4:].multiply(big_r / r_tip)
    return State(q, initial.rigid_velocity(q, initial.initial_omega(system)))


def run(cfg, duration, y0):
    """Solve ``cfg`` from ``y0`` for ``duration`` s with N_SAVES saves: (times, obs dict of numpy, stats)."""
    cfg = cfg.replace(**{"output.duration": duration, "output.save_interval": duration / (N_SAVES - 1)})
    model = model_from_config(cfg)
    ts = model.ts
    assert ts.shape == (N_SAVES,)
    sol = solve(model, y0)
    assert sol.result == diffrax.RESULTS.successful
    return ts, jax.tree.map(np.asarray, sol.observables), sol.stats


def total_inertia(cfg):
    """J_total (kg m^2) about the spin axis and the RU radius R (m), from the config alone.

    Hub ``m r^2 / 2``; each main tether its mass ``rho L`` spread uniformly
    from the hub radius r to R, ``rho L (R^3 - r^3) / (3 (R - r))``; each
    remote unit ``m_ru R^2``; each aux tether its mass ``rho_a c0`` on the
    straight stretched chord c between neighbouring RUs,
    ``rho_a c0 (h^2 + c^2 / 12)``, h the chord's distance from the axis. R is the equilibrium radius of the spinning sail: the RU's
    centrifugal force ``m_ru w^2 R`` plus its node's share of the tethers'
    centrifugal load (consistent mass) balances the main tether's tension
    and the inward pull ``2 T_aux sin(pi/m)`` of its two aux tethers, both
    with the model's Green-Lagrange law ``EA eps l / L0`` (R - r - L is
    0.022 m here; the aux pull takes 2% of it). This is the exact static
    equilibrium of the one-element discretisation.
    """
    hb, mt, at = cfg.hub, cfg.main_tether, cfg.aux_tether
    m, r, length, w = mt.count, hb.radius, mt.length, hb.spin_rate
    ea = mt.youngs_modulus * math.pi * mt.radius**2
    ea_aux = at.youngs_modulus * math.pi * at.radius**2
    sin = math.sin(math.pi / m)
    chord0 = 2.0 * (r + length) * sin  # the default aux length

    def tension(l, l0, stiffness):
        return stiffness * (l**2 - l0**2) / (2.0 * l0**2) * l / l0

    def residual(big_r):
        out = cfg.remote_unit.mass * w**2 * big_r - tension(big_r - r, length, ea)
        # the RU node's share of the main tether's centrifugal load (consistent mass)
        out += w**2 * mt.linear_density * length / 6.0 * (r + 2.0 * big_r)
        if at.enabled:
            chord = 2.0 * big_r * sin
            out -= 2.0 * sin * tension(chord, chord0, ea_aux)
            # each aux end's share of its chord's centrifugal load (consistent mass), radial part
            out += 2.0 * w**2 * at.linear_density * chord0 / 6.0 * big_r * (2.0 + math.cos(2.0 * math.pi / m))
        return out

    lo, hi = r + length, (r + length) * 1.01  # bisection: residual(lo) > 0 > residual(hi)
    for _ in range(100):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if residual(mid) > 0 else (lo, mid)
    big_r = 0.5 * (lo + hi)
    j = hb.mass * r**2 / 2.0
    j += m * mt.linear_density * length * (big_r**3 - r**3) / (3.0 * (big_r - r))  # mass rho L over [r, R]
    j += m * cfg.remote_unit.mass * big_r**2
    if at.enabled:
        chord = 2.0 * big_r * sin
        h = big_r * math.cos(math.pi / m)
        j += m * at.linear_density * chord0 * (h**2 + chord**2 / 12.0)  # mass rho_a c0
    return j, big_r


def saturated_law(t, w0, w_des, kappa, tau_max, j):
    """Solution of ``J dw/dt = clip(kappa (w_des - w), -tau_max, tau_max)`` (w0 < w_des)."""
    gap_sat = tau_max / kappa  # the torque saturates while the gap exceeds this
    gap0 = w_des - w0
    t_sat = max(gap0 - gap_sat, 0.0) * j / tau_max
    ramp = w0 + tau_max / j * t
    expo = w_des - min(gap0, gap_sat) * np.exp(-kappa * (t - t_sat) / j)
    return np.where(t < t_sat, ramp, expo), t_sat


@pytest.fixture(scope="module")
def cfg():
    return base_config()


@pytest.fixture(scope="module")
def y0(cfg):
    return equilibrium_state(cfg)


@pytest.fixture(scope="module")
def spin_up(cfg, y0):
    """Hub-only spin-up, gain 4 N m s: saturated for the first ~300 s, then exponential (rtol 1e-8)."""
    c = cfg.replace(**{"control.gain_hub": 4.0, "control.gain_remote": 0.0, "solver.rtol": 1e-8, "solver.atol": 1e-8})
    ts, obs, _ = run(c, 2100.0, y0)
    return c, ts, obs


@pytest.fixture(scope="module")
def windowed(cfg, y0):
    """Hub + remote units, both saturated throughout, active only in [150, 350) s of 600 s.

    F_max = 1e-3 N (gain 5) and tau_max = 0.04 N m (gain 20) stay at their
    limits all through the window (the gap falls from 0.02 to 0.0063 rad/s,
    above tau_max / kappa_c = 0.002 and F_max / kappa_t = 2e-4), so the
    total moment, 0.04 + 4 x 1e-3 x 11 = 0.084 N m (hub and RUs about
    equal), is nearly constant and well resolved by 3 s samples.
    """
    c = cfg.replace(**{
        "control.gain_hub": 20.0, "control.gain_remote": 5.0, "control.max_force": 1e-3,
        "control.start": 150.0, "control.stop": 350.0,
    })
    ts, obs, stats = run(c, 600.0, y0)
    return c, ts, obs, stats


@pytest.fixture(scope="module")
def smooth_run(cfg, y0):
    """Gains 5 with the tanh saturation (its own structure), always active, 300 s."""
    c = cfg.replace(**{"control.gain_hub": 5.0, "control.gain_remote": 5.0, "control.saturation": "smooth"})
    ts, obs, _ = run(c, 300.0, y0)
    return c, ts, obs


# ---------------------------------------------------------------- hub-only law


@pytest.mark.slow
def test_total_inertia_matches_the_angular_momentum(spin_up):
    """J_total from the config equals H_x / w at t = 0 to 1e-10.

    At the equilibrium start the whole sail rotates rigidly at w0 about Xb
    (= x here, no gravity, so no orbital rate), so H_x(0) / w0 is the
    system's inertia about the spin axis; the analytic J_total neglects only
    the main tethers' own centrifugal stretch (~2e-8, see
    :func:`total_inertia`, which also builds the start at the same R, so
    the two agree to round-off: this checks the mass matrix and the
    angular-momentum observable). A J_total that forgot the aux ring or the
    stretch would be off by 1e-3 and 2e-3.
    """
    c, _, obs = spin_up
    j, _ = total_inertia(c)
    h0 = obs["angular_momentum"][0]
    assert abs(h0[0] / W0 / j - 1.0) < 1e-10
    assert np.max(np.abs(h0[1:])) < 1e-9 * abs(h0[0])


def test_the_start_is_the_spinning_equilibrium(cfg, windowed):
    """Before the control starts, the root tension stays at its equilibrium value to 1e-6.

    The start of :func:`equilibrium_state` (RUs at the analytic R) must be a
    static equilibrium of the model's forces in the rotating frame: any
    imbalance would set the RU's 4.5 rad/s axial mode ringing (one part in
    1e-3 of the stretch would be 1e-3 of the tension).
    """
    c, ts, obs, _ = windowed
    _, big_r = total_inertia(c)
    mt = c.main_tether
    ea = mt.youngs_modulus * math.pi * mt.radius**2
    stretched = big_r - c.hub.radius
    tension = ea * (stretched**2 - mt.length**2) / (2.0 * mt.length**2) * stretched / mt.length
    before = ts < c.control.start
    np.testing.assert_allclose(obs["tension_main"][before], tension, rtol=1e-6)


@pytest.mark.slow
def test_hub_torque_changes_the_angular_momentum_by_its_integral(spin_up):
    """``dH_x/dt = tau_c`` with the control the only external torque.

    H_x(t) - H_x(0) against the trapezoid integral of the saved control
    torque (201 saves over 2100 s): relative to the total change, within
    2e-3 (measured 1.6e-4). The bound is the quadrature error: the torque is smooth except at
    the clip's corner and carries the 65 s libration ripple, sampled every
    10.5 s; a sign or factor error in the torque's application is O(1).
    """
    c, ts, obs = spin_up
    h = obs["angular_momentum"][:, 0]
    tau = obs["control_torque"]
    integral = np.concatenate([[0.0], np.cumsum(0.5 * (tau[1:] + tau[:-1]) * np.diff(ts))])
    change = h - h[0]
    assert change[-1] > 0.9 * total_inertia(c)[0] * (W_DES - W0)
    assert np.max(np.abs(change - integral)) < 2e-3 * change[-1]


@pytest.mark.slow
def test_hub_only_spin_up_follows_the_saturated_first_order_law(spin_up):
    """``J_total dw/dt = clip(kappa (w_des - w), +-tau_max)``: ramp, then exponential.

    With gain 4 and a 0.02 rad/s gap the 0.04 N m torque saturates until the
    gap is 0.01 (t_sat = 307 s, slope tau_max / J_total = 3.3e-5 rad/s^2),
    then the gap decays with J_total / kappa = 307 s. The mean spin rate
    H_x / J_total must follow the law within 1.5% of the initial gap
    (measured 0.5%), and the sail (w_t) and hub (w_c) rates within 5%
    (measured 1.8%, 2.6%): the controller reads the hub rate, which the
    torque's onset sets librating against the ring with amplitude
    ~ tau_max J_ring / (J_hub J_total omega_lib) ~ 5e-4 rad/s (2.4% of the
    gap). Also: the torque sits exactly at tau_max over the first 80%
    of the saturated phase, and the initial slope is the saturated one to 2%.
    """
    c, ts, obs = spin_up
    j, _ = total_inertia(c)
    kappa = c.control.gain_hub
    law, t_sat = saturated_law(ts, W0, W_DES, kappa, TAU_MAX, j)
    assert 250.0 < t_sat < 350.0
    gap = W_DES - W0
    w_mean = obs["angular_momentum"][:, 0] / j
    assert np.max(np.abs(w_mean - law)) < 0.015 * gap
    assert np.max(np.abs(obs["spin_rate"] - law)) < 0.05 * gap
    assert np.max(np.abs(obs["hub_spin_rate"] - law)) < 0.05 * gap
    early = ts < 0.8 * t_sat
    np.testing.assert_allclose(obs["control_torque"][early], TAU_MAX, rtol=1e-12)
    k = np.searchsorted(ts, 0.5 * t_sat)
    slope = (w_mean[k] - w_mean[0]) / ts[k]
    assert abs(slope / (TAU_MAX / j) - 1.0) < 0.02
    assert abs(w_mean[-1] - W_DES) < 0.01 * gap  # 5.8 time constants after t_sat: e^-5.8 / 2 of the gap


@pytest.mark.slow
def test_hub_only_torque_obeys_the_law_at_every_save(spin_up):
    """Saved control torque = clip(kappa (w_des - w_c)) of the saved hub rate, to 1e-12."""
    c, _, obs = spin_up
    expect = np.clip(c.control.gain_hub * (W_DES - obs["hub_spin_rate"]), -TAU_MAX, TAU_MAX)
    np.testing.assert_allclose(obs["control_torque"], expect, rtol=1e-12, atol=1e-15)
    assert np.all(obs["control_force"] == 0.0)  # gain_remote = 0


# ---------------------------------------------------------------- remote units


def test_remote_forces_give_the_torque_sum_b_x_f_about_the_spin_axis(cfg, y0):
    """``dH/dt . n = sum (b_i x F_i) . n + tau_c . n`` at a perturbed state, to 1e-9.

    d/dt of the angular momentum about the system CM (forward-mode along
    (q', q'') from the vector field) against the control torques computed
    from the Evaluation. The state is the equilibrium with the remote units
    pushed off the spin plane and the hub tilted, so b_i is not in the spin
    plane, |n x b_i| differs from |b_i| and the forces do not cancel: the
    moment is taken about the system CM (the net control force times the
    hub-CM offset is included). Also: each F_i is perpendicular to n and to
    b_i, with magnitude clip(kappa_t (w_des - w_t)); the hub torque is along Xb.
    """
    c = cfg.replace(**{"control.gain_hub": 0.3, "control.gain_remote": 0.3})
    model = model_from_config(c)
    structure, params = model.structure, model.params
    rng = np.random.default_rng(0)
    dq = jnp.asarray(0.3 * rng.standard_normal(y0.q[:, 4:].shape))
    dqd = jnp.asarray(0.01 * rng.standard_normal(y0.q[:, 4:].shape))

    @jax.jit
    def check(params, y0):
        system = assemble(structure, params)
        q, qd = y0.q.at[:, 4:].add(dq), y0.qd.at[:, 4:].add(dqd)
        state = State(q, qd)
        ev = evaluate(0.0, state, system)
        _, hdot = jax.jvp(lambda s: angular_momentum(s, system), (state,), (State(qd, ev.accel),))
        weights = system.first_moments.at[2:4].set(0.0)  # u, v are directions
        cm = q @ weights / jnp.sum(weights)
        b = ev.main[:, :, -1] - ev.hub[:, :1]
        torque = jnp.sum(jnp.cross(b, ev.control_force, axis=0), axis=1)
        torque = torque + jnp.cross(ev.hub[:, 0] - cm, jnp.sum(ev.control_force, axis=1)) + ev.control_torque
        return hdot, torque, ev, b, system.d

    hdot, torque, ev, b, d = check(params, y0)
    n = np.asarray(ev.spin_normal)
    f = np.asarray(ev.control_force)
    b = np.asarray(b)
    assert np.linalg.norm(np.sum(f, axis=1)) > 1e-2 * np.max(np.linalg.norm(f, axis=0))  # net force != 0
    assert abs(float(hdot @ n) - float(torque @ n)) < 1e-9 * np.max(np.abs(torque))
    np.testing.assert_allclose(np.asarray(hdot), np.asarray(torque), atol=1e-9 * np.max(np.abs(torque)))
    np.testing.assert_allclose(n @ f, 0.0, atol=1e-15)
    np.testing.assert_allclose(np.sum(b * f, axis=0), 0.0, atol=1e-14)
    expect = 0.3 * (W_DES - float(ev.sail_spin_rate))
    assert 0.0 < expect < F_MAX  # the linear part of the law
    np.testing.assert_allclose(np.linalg.norm(f, axis=0), abs(expect), rtol=1e-12)
    bn = np.linalg.norm(np.cross(n, b.T), axis=1)
    np.testing.assert_allclose(np.sum(np.cross(b.T, f.T) @ n), expect * np.sum(bn), rtol=1e-10)
    x_b = np.asarray(ev.hub[:, 1] - ev.hub[:, 0]) / float(d)
    tau = np.asarray(ev.control_torque)
    np.testing.assert_allclose(np.cross(tau, x_b), 0.0, atol=1e-15)


def test_remote_torque_integrates_to_the_angular_momentum_change(windowed):
    """Over the active window, ΔH_x = ∫ (tau_c + sum_i f_i |n x b_i|) dt within 1e-3.

    Gravity and thrust off, no coning: the RUs stay in the spin plane at
    radius R (the equilibrium radius; the faster spin stretches it by
    < 3e-4 relative, and the 1e-3 N tangential force swings each tether by
    1.5e-3 rad), so each RU's moment about n is f_i R. Both actuators stay
    saturated, so the moment is nearly constant; hub torque and RU moment
    are about equal, so dropping or mis-scaling either is a ~50% error.
    """
    c, ts, obs, _ = windowed
    _, big_r = total_inertia(c)
    moment = obs["control_torque"] + big_r * np.sum(obs["control_force"], axis=1)
    inside = (ts >= c.control.start) & (ts < c.control.stop)
    t, m = ts[inside], moment[inside]
    assert t[0] == c.control.start
    # trapezoid over the saves in [start, stop), then the last save's value up to stop
    integral = np.sum(0.5 * (m[1:] + m[:-1]) * np.diff(t)) + m[-1] * (c.control.stop - t[-1])
    h = obs["angular_momentum"][:, 0]
    change = h[ts >= c.control.stop][0] - h[inside][0]  # H is constant from stop on
    remote_share = big_r * np.sum(obs["control_force"][inside], axis=1)
    assert np.max(np.abs(remote_share)) > 0.5 * TAU_MAX  # the remote units' share is not small
    assert abs(change - integral) < 1e-3 * abs(change)


@pytest.fixture(scope="module")
def windowed_by_configuration(cfg, windowed):
    """The windowed run at alpha = 0 for each spin-plane configuration (I, II, III), computed on demand."""
    runs = {"II": windowed[2]}

    def get(configuration):
        if configuration not in runs:
            c = windowed[0].replace(**{"attitude.configuration": configuration})
            runs[configuration] = run(c, 600.0, equilibrium_state(c))[1]
        return runs[configuration]

    return get


@pytest.mark.parametrize("alpha, sense, configuration", [
    (150.0, 1.0, "II"), (-120.0, -1.0, "II"), (180.0, 1.0, "II"), (95.0, -1.0, "II"),
    (135.0, 1.0, "I"), (-150.0, -1.0, "III"),
])
def test_control_is_the_same_at_every_sail_angle_and_spin_sense(windowed, windowed_by_configuration,
                                                               alpha, sense, configuration):
    """The windowed run turned to sail angle ``alpha`` and with the spin reversed (``sense`` -1) is the same run.

    Gravity and thrust off, nothing depends on the attitude; reversing the
    spin and the target is the mirror image of the sail (its tethers
    relabelled). So the spin rates, the hub torque and the remote-unit
    forces are ``sense`` times the alpha = 0 run's of the same spin-plane
    configuration at every save, within 1e-6 of their swing (the step
    sequences differ at the solver's rtol of 1e-9). Before the spin sense
    was defined once, the remote units pushed against the spin beyond 90 deg
    (a saturated force of the wrong sign, a 100 % error). Also
    ``sail_angle`` = |alpha| and ``sun_side`` = sign(cos alpha).
    """
    c0 = windowed[0]
    obs0 = windowed_by_configuration(configuration)
    c = c0.replace(**{
        "attitude.sail_angle_deg": alpha, "attitude.configuration": configuration,
        "hub.spin_rate": sense * W0, "control.desired_spin_rate": sense * W_DES,
    })
    _, obs, _ = run(c, 600.0, equilibrium_state(c))
    for name in ("spin_rate", "hub_spin_rate", "control_torque", "control_force"):
        swing = np.ptp(obs0[name])
        assert swing > 0, name
        np.testing.assert_allclose(sense * obs[name], obs0[name], rtol=0, atol=1e-6 * swing, err_msg=name)
    np.testing.assert_allclose(obs["sail_angle"][0], math.radians(abs(alpha)), atol=1e-12)
    assert np.all(obs["sun_side"] == np.sign(math.cos(math.radians(alpha))))
    assert np.max(obs["nutation_angle"]) < 1e-6


# ---------------------------------------------------------------- saturation


def test_saturation_is_respected_at_every_saved_time_clip(windowed):
    """|tau_c| <= tau_max and |F_i| <= F_max at every save (hard clip), and both limits are reached.

    Inside the window the saved force also equals clip(kappa_t (w_des - w_t)) to 1e-12.
    """
    c, ts, obs, _ = windowed
    tau, f = obs["control_torque"], obs["control_force"]
    f_max = c.control.max_force
    assert np.all(np.abs(tau) <= TAU_MAX * (1 + 1e-12))
    assert np.all(np.abs(f) <= f_max * (1 + 1e-12))
    assert np.isclose(np.max(np.abs(tau)), TAU_MAX, rtol=1e-12)
    assert np.isclose(np.max(np.abs(f)), f_max, rtol=1e-12)
    expect = np.clip(c.control.gain_remote * (W_DES - obs["spin_rate"]), -f_max, f_max)
    on = (ts >= c.control.start) & (ts < c.control.stop)
    np.testing.assert_allclose(f[on], np.repeat(expect[on, None], 4, axis=1), rtol=1e-12, atol=1e-16)


@pytest.mark.slow
def test_saturation_is_respected_at_every_saved_time_smooth(smooth_run):
    """tanh saturation: |tau_c| < tau_max, |F_i| < F_max strictly, and = limit tanh(kappa gap / limit)."""
    c, ts, obs = smooth_run
    tau, f = obs["control_torque"], obs["control_force"]
    assert np.all(np.abs(tau) < TAU_MAX) and np.all(np.abs(f) < F_MAX)
    assert np.max(np.abs(tau)) > 0.9 * TAU_MAX and np.max(np.abs(f)) > 0.9 * F_MAX
    np.testing.assert_allclose(
        tau, TAU_MAX * np.tanh(c.control.gain_hub * (W_DES - obs["hub_spin_rate"]) / TAU_MAX), rtol=1e-12, atol=1e-16
    )
    np.testing.assert_allclose(
        f, np.repeat(F_MAX * np.tanh(c.control.gain_remote * (W_DES - obs["spin_rate"]) / F_MAX)[:, None], 4, axis=1),
        rtol=1e-12, atol=1e-16,
    )
    w = obs["spin_rate"]
    assert abs(w[-1] - W_DES) < 0.05 * (W_DES - W0)


# ---------------------------------------------------------------- window, modes, recompilation


def test_no_control_outside_the_window(windowed):
    """Zero torque and force before start and from stop on; nonzero inside.

    Outside the window H_x is constant to 5e-9 relative (the solver's rtol
    is 1e-9; the saved values wander by ~4e-10); inside it grows by the
    window's saturated torque, 0.084 N m x 200 s = 17 kg m^2/s (7% of H_x).
    """
    c, ts, obs, stats = windowed
    before, after = ts < c.control.start, ts >= c.control.stop
    inside = ~before & ~after
    for name in ("control_torque", "control_force"):
        assert np.all(obs[name][before] == 0.0) and np.all(obs[name][after] == 0.0)
        assert np.all(np.abs(obs[name][inside]).reshape(inside.sum(), -1).max(axis=1) > 0.0)
    h = obs["angular_momentum"][:, 0]
    assert np.max(np.abs(h[before] - h[0])) < 5e-9 * h[0]
    assert np.max(np.abs(h[after] - h[after][0])) < 5e-9 * h[0]
    _, big_r = total_inertia(c)
    torque = TAU_MAX + c.main_tether.count * c.control.max_force * big_r
    assert h[after][0] - h[0] > 0.9 * torque * (c.control.stop - c.control.start)


def test_modes_select_the_actuators(cfg, y0):
    """Mode "none": no torque, no force; "hub": torque only; "hub+remote": both (same gains).

    Evaluated at the rigidly spinning start (w_c = w_t = w0), so the
    expected magnitudes are kappa (w_des - w0) exactly (rel. 1e-12 / 1e-10).
    """
    c = cfg.replace(**{"control.gain_hub": 0.3, "control.gain_remote": 0.3})
    model = model_from_config(c)
    structure, params = model.structure, model.params

    def controls(mode):
        s = dataclasses.replace(structure, control_mode=mode)

        @jax.jit
        def f(params, y0):
            ev = evaluate(1.0, y0, assemble(s, params))
            return ev.control_torque, ev.control_force

        return [np.asarray(x) for x in f(params, y0)]

    tau, force = controls("none")
    assert np.all(tau == 0.0) and np.all(force == 0.0)
    tau, force = controls("hub")
    assert np.isclose(np.linalg.norm(tau), 0.3 * (W_DES - W0), rtol=1e-12) and np.all(force == 0.0)
    tau, force = controls("hub+remote")
    assert np.isclose(np.linalg.norm(tau), 0.3 * (W_DES - W0), rtol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(force, axis=0), 0.3 * (W_DES - W0), rtol=1e-10)


def test_a_new_gain_value_does_not_recompile(cfg, y0, windowed):
    """A second run of the same structure with new gains, limits and window reuses the compiled solve.

    Checks the jit cache of :func:`esail_jax._drivers.simulate.solve` (one entry per
    trace) and that the new values took effect.
    """
    _, _, obs_a, _ = windowed
    size = solve._cached._cache_size()
    c = cfg.replace(**{
        "control.gain_hub": 3.0, "control.gain_remote": 1.0, "control.max_force": 5e-4,
        "control.start": 50.0, "control.stop": 250.0,
    })
    ts, obs_b, _ = run(c, 300.0, y0)
    assert solve._cached._cache_size() == size
    assert np.max(np.abs(obs_b["control_force"])) <= 5e-4 * (1 + 1e-12)
    assert np.any(obs_b["control_force"][(ts >= 50.0) & (ts < 150.0)] != 0.0)
    assert np.all(obs_b["control_force"][ts >= 250.0] == 0.0)
    assert not np.allclose(obs_a["control_torque"], obs_b["control_torque"])
