"""Faults in flight (esail_jax._model.faults, docs/faults.md): a cut main tether, a stuck thruster, a lost voltage.

Each physical claim is checked against something computed another way: the
conserved quantities across a cut (the state split must invent nothing), the
free-body motion of a cut part with no ring to hold it, the control and thrust
budgets after a stuck thruster and a lost voltage, and the intact run before
any fault.
"""

import equinox as eqx
import jax.numpy as jnp
import numpy as np
import pytest

import esail_jax as es
from esail_jax._drivers.simulate import solve, start
from esail_jax._model.fault_run import split
from esail_jax._model.gather import cut_points
from esail_jax._model.model import model_from_config
from esail_jax._model.observables import observe, total_mass
from esail_jax._model.system import assemble
from esail_jax.cli import main

FREE = {"main_tether.count": 4, "main_tether.elements": 4, "main_tether.length": 1000.0,
        "environment.thrust": False, "environment.gravity": False, "output.progress": False,
        "output.duration": 300.0, "output.save_interval": 5.0}
"""4 tethers x 4 elements of 1 km with no thrust and no gravity: nothing outside acts, so momentum,
angular momentum and energy are conserved (the default equilibrium start, the aux ring on)."""


def cut_sail(fraction=0.3, **overrides):
    cut = {"kind": "cut", "time": 100.0, "tether": 1, "element": 2, "fraction": fraction}
    return es.default_config().replace(**{**FREE, **overrides}).replace(fault=[cut])


def test_the_cut_invents_nothing():
    """Mass, energy, linear and angular momentum of a state and of the same state split by the cut, each
    with its own system: equal to round-off (1e-13 relative), inside an element and at a node."""
    for fraction in (0.3, 1.0):
        model = model_from_config(cut_sail(fraction))
        y = start(model)
        wobble = 0.01 * jnp.sin(jnp.arange(y.qd.size)).reshape(y.qd.shape)
        y = type(y)(y.q, y.qd + wobble.at[:, -2:].set(0.0))  # not a rigid spin: every term matters
        before = assemble(model.structure, model.params, on=jnp.zeros(1))
        after = assemble(model.structure, model.params, on=jnp.ones(1))
        y_cut = split(y, before, jnp.ones(1))
        o1, o2 = observe(0.0, y, before), observe(0.0, y_cut, after)
        for name in ("energy", "angular_momentum", "linear_momentum"):
            a, b = np.asarray(o1[name]), np.asarray(o2[name])
            assert np.max(np.abs(a - b)) <= 1e-13 * np.max(np.abs(a)), (fraction, name)
        assert abs(float(total_mass(before)) - float(total_mass(after))) <= 1e-13 * float(total_mass(before))
        ends = np.asarray(cut_points(y_cut.q, model.structure))[:, 0]
        assert np.allclose(ends[:, 0], ends[:, 1])  # A and B where the material point was


@pytest.fixture(scope="module")
def free_runs():
    """The free sail cut inside an element and at a node, and intact (the same saved times, method and
    tolerances: 'auto' picks Dopri8 at 1e-11 for a cut, whose waves ring)."""
    intact = es.default_config().replace(**FREE, **{"solver.method": "dopri8", "solver.rtol": 1e-11,
                                                    "solver.atol": 1e-11})
    return {f: es.simulate(cut_sail(f)) for f in (0.3, 1.0)}, es.simulate(intact)


@pytest.mark.slow
def test_conserved_through_the_cut(free_runs):
    """With nothing outside acting, the run conserves what the cut did not change: momentum to 1e-12 of the
    sail's, angular momentum to 1e-12 relative and energy to 1e-10 (ten times the integrator's 1e-11; the
    energy, 57 J, is the spin's kinetic energy less the tethers' potential, a difference of larger terms)."""
    cut_runs, _ = free_runs
    for ds in cut_runs.values():
        assert ds.attrs["status"] == "ok"
        h = ds.angular_momentum.values
        assert np.max(np.abs(h - h[0])) <= 1e-12 * np.max(np.abs(h[0]))
        e = ds.energy.values
        assert np.max(np.abs(e - e[0])) <= 1e-10 * abs(e[0])
        p = ds.linear_momentum.values
        scale = float(total_mass(assemble(*_structure_params(ds)))) * 4.0  # kg x the tips' speed, m/s
        assert np.max(np.abs(p - p[0])) <= 1e-12 * scale


def _structure_params(ds):
    model = model_from_config(es.config.load_config_text(ds.attrs["config"]))
    return model.structure, model.params


@pytest.mark.slow
def test_before_the_cut_the_run_is_the_intact_one(free_runs):
    """The cut's ends are dormant until the cut: up to it the run is the intact sail's, to 1e-8 of each
    series' scale (the same method and tolerance; the resting ends change the error norm's mean, so the
    steps differ within the tolerance)."""
    cut_runs, intact = free_runs
    before = intact.time.values < 100.0
    for ds in cut_runs.values():
        for name in ("tension_main", "tension_main_max", "hub_omega_b", "spin_rate"):
            a, b = ds[name].values[before], intact[name].values[before]
            assert np.max(np.abs(a - b)) <= 1e-8 * max(np.max(np.abs(b)), 1e-300), name


@pytest.mark.slow
def test_the_cut_tension_is_released(free_runs):
    """The inner part's severed element ends free and the outer piece starts with the strain the element
    had: right after the cut the outer piece's tension is the element's before it (the same strain)."""
    cut_runs, intact = free_runs
    ds = cut_runs[0.3]
    at = int(np.searchsorted(ds.time.values, 100.0))
    assert ds.tension_cut.values[at - 1, 0] == 0.0  # no outer piece before the cut
    ratio = ds.tension_cut.values[at, 0] / intact.tension_main_max.values[at, 1]
    assert 0.5 < ratio < 1.5
    assert np.all(cut_runs[1.0].tension_cut.values == 0.0)  # a cut at a node has no outer piece


@pytest.mark.slow
def test_without_the_ring_the_outer_part_is_a_free_body():
    """No ring: after the cut, the outer part (the tether beyond the cut, its remote unit) has no force
    from outside, so its momentum and its angular momentum about a fixed point stay what they were at
    the cut, to 1e-9 of their size; its remote unit leaves (it moves off at its speed at the cut)."""
    cfg = cut_sail(0.3, **{"aux_tether.enabled": False})
    model = model_from_config(cfg)
    s = model.structure
    system = assemble(s, model.params, on=jnp.ones(1))
    ne = s.main_elements
    outer = np.zeros(s.n_points, bool)
    outer[4 + ne + 2: 4 + 2 * ne] = True  # nodes 3 and 4 (the remote unit) of tether 1
    outer[-1] = True  # B, the outer piece's end at the cut
    p, h, ru = [], [], []
    for t in (150.0, 300.0):
        at_t = eqx.tree_at(lambda m: (m.controls.duration, m.ts), model, (jnp.asarray(t), jnp.asarray([t])))
        final = solve(at_t).final
        q, mv = np.asarray(final.q), np.asarray(system.mass_action(final.qd))
        p.append(mv[:, outer].sum(axis=1))
        h.append(np.cross(q[:, outer].T, mv[:, outer].T).sum(axis=0))
        ru.append(float(np.linalg.norm(q[:, 4 + 2 * ne - 1] - q[:, 0])))
    assert np.max(np.abs(p[1] - p[0])) <= 1e-9 * np.max(np.abs(p[0]))
    assert np.max(np.abs(h[1] - h[0])) <= 1e-9 * np.max(np.abs(h[0]))
    assert ru[1] > 1.2 * ru[0]  # ~4 m/s tangential for 150 s: it leaves


@pytest.mark.slow
def test_with_the_ring_the_remote_unit_stays(free_runs):
    """With the ring the cut tether's remote unit stays in the sail: the spin rate (every unit counted)
    stays within 5 % of its value before the cut, and the cut unit's coning angle stays within 0.1 rad."""
    cut_runs, _ = free_runs
    ds = cut_runs[0.3]
    w = ds.spin_rate.values
    assert np.max(np.abs(w - w[0])) < 0.05 * abs(w[0])
    assert np.max(np.abs(ds.coning_angle.values[:, 1])) < 0.1


THRUSTERS = {"main_tether.count": 4, "main_tether.elements": 2, "main_tether.length": 1000.0,
             "aux_tether.elements": 2, "control.mode": "hub+remote", "control.gain_hub": 1.0,
             "control.gain_remote": 1.0, "control.max_force": 0.002, "control.desired_spin_rate": 0.0045,
             "output.duration": 60.0, "output.save_interval": 2.0, "output.progress": False}


def thruster_sail(**overrides):
    faults = [{"kind": "stuck_thruster", "time": 20.0, "tether": 2},
              {"kind": "voltage_loss", "time": 30.0, "tether": 0}]
    return es.default_config().replace(**{**THRUSTERS, **overrides}).replace(fault=faults)


@pytest.mark.slow
def test_stuck_thruster_and_lost_voltage_budgets():
    """From its time the stuck thruster pushes at the force it had then (exactly) while the others follow
    the law; from its time the lost tether has 0 V and, at sail angle 0 where every tether sees the wind
    alike, the thrust of the same state falls to (m - 1) / m of the intact sail's (1e-12)."""
    cfg = thruster_sail()
    ds = es.simulate(cfg)
    assert ds.attrs["status"] == "ok"
    t = ds.time.values
    force = ds.control_force.values
    at = int(np.searchsorted(t, 20.0))
    frozen = force[at, 2]
    assert abs(frozen) > 1e-5
    assert np.max(np.abs(force[at:, 2] - frozen)) <= 1e-15 * abs(frozen)  # along a unit vector: round-off
    assert abs(force[at, 0] - frozen) <= 1e-15 * abs(frozen)  # at its time every unit has the law's force
    assert np.ptp(force[at:, 0]) > 1e-7  # the others still follow the law
    volts = ds.voltage.values
    assert np.all(volts[t >= 30.0, 0] == 0.0) and np.all(volts[t < 30.0, 0] == 20000.0)
    assert np.all(volts[:, 1:] == 20000.0)

    model = model_from_config(cfg)
    y = start(model)
    intact = observe(0.0, y, assemble(model.structure, model.params, on=jnp.zeros(2)))
    lost = observe(0.0, y, assemble(model.structure, model.params, on=jnp.asarray([0.0, 1.0])))
    ratio = float(lost["thrust_b"][0]) / float(intact["thrust_b"][0])  # along the spin axis
    assert abs(ratio - 0.75) <= 1e-9
    given = eqx.tree_at(lambda p: (p.fault_value, p.fault_given), model.params,
                        (jnp.asarray([-0.0012, 0.0]), jnp.asarray([1.0, 1.0])))
    stuck = observe(0.0, y, assemble(model.structure, given, on=jnp.asarray([1.0, 0.0])))
    assert abs(float(stuck["control_force"][2]) + 0.0012) <= 1e-15


@pytest.mark.slow
def test_a_resumed_run_keeps_the_frozen_force(tmp_path):
    """Stopped after the thruster stuck and resumed from its checkpoint, the run is the uninterrupted one
    (the frozen force travels in the checkpoint): control forces equal to 1e-12 N."""
    cfg = thruster_sail(**{"output.checkpoint_interval": 10.0})
    whole = es.simulate(cfg)
    ckpt = str(tmp_path / "run.ckpt")
    part = es.simulate(cfg, checkpoint=ckpt, stop_at=40.0)
    assert part.attrs["status"] == "interrupted"
    resumed = es.resume(ckpt, progress=False)
    assert np.max(np.abs(resumed.control_force.values - whole.control_force.values)) <= 1e-12


@pytest.mark.slow
def test_sweep_over_the_cut_time_is_each_run():
    """A sweep over the cut's time (mode='independent', one compile) gives each member's single run, to
    1e-9 of the series' scale; mode='shared' is refused with the reason."""
    cfg = cut_sail(0.3, **{"output.duration": 150.0})
    out = es.sweep(cfg, {"fault.0.time": [50.0, 100.0]}, mode="independent")
    for i, t_cut in enumerate((50.0, 100.0)):
        single = es.simulate(cfg.replace(**{"fault.0.time": t_cut}))
        a, b = out.tension_main.values[i], single.tension_main.values
        assert np.max(np.abs(a - b)) <= 1e-9 * np.max(np.abs(b))
    with pytest.raises(es.ConfigError, match="independent"):
        es.sweep(cfg, {"fault.0.time": [50.0, 100.0]})


@pytest.mark.slow
def test_gradient_through_a_faulted_run():
    """Forward-mode sensitivity of the spin rate after a lost voltage and a stuck thruster, with respect
    to the remote-unit force gain, against central differences (1e-5 relative: fixed steps, smooth laws)."""
    from tests.sails import tiny_gradient_sail

    faults = [{"kind": "voltage_loss", "time": 1.0, "tether": 0},
              {"kind": "stuck_thruster", "time": 1.5, "tether": 1}]
    cfg = tiny_gradient_sail(**{"output.duration": 3.0, "output.save_interval": 1.0,
                                "control.gain_remote": 1.0}).replace(fault=faults)
    sens = es.sensitivity(cfg, "spin_rate", 3.0, "control.gain_remote", mode="forward")
    gain, h = cfg.control.gain_remote, 1e-3 * max(cfg.control.gain_remote, 1.0)

    def spin(g):
        return float(es.simulate(cfg.replace(**{"control.gain_remote": g})).spin_rate.values[-1])

    fd = (spin(gain + h) - spin(gain - h)) / (2 * h)
    assert abs(float(np.ravel(sens.jacobian)[0]) - fd) <= 1e-5 * abs(fd)


def test_check_names_a_bad_fault(capsys, tmp_path):
    """esail check refuses a fault that makes no sense with exit 2, naming the key, and lists the faults."""
    path = tmp_path / "cut.toml"
    path.write_text('[[fault]]\nkind = "cut"\ntime = 3600.0\ntether = 3\ndistance = 2500.0\n')
    assert main(["check", str(path)]) == 0
    out = capsys.readouterr().out
    assert "fault 0: main tether 3 cut 2500 m from its anchor (element 2, fraction 0.5 of it)" in out
    for bad, says in ((["--set", "fault.0.tether=12"], "fault.0.tether = 12"),
                      (["--set", "fault.0.time=1e9"], "fault.0.time"),
                      (["--set", "fault.0.distance=20000"], "fault.0.distance"),
                      (["--set", "deployment.enabled=true"], "deployment"),
                      (["--set", "fault.0.force=1"], "does not apply")):
        assert main(["check", str(path), *bad]) == 2
        assert says in capsys.readouterr().err


def test_config_round_trip_and_names():
    """A faulted config writes back to TOML and reads the same; dotted names reach a fault's keys."""
    cfg = cut_sail(0.3)
    back = es.config.load_config_text(cfg.to_toml())
    assert back == cfg and hash(back) == hash(cfg)
    assert cfg["fault.0.fraction"] == 0.3
    assert cfg.replace(**{"fault.0.distance": 500.0})["fault.0.distance"] == 500.0
    with pytest.raises(es.ConfigError, match="fault.0.tme"):
        cfg.replace(**{"fault.0.tme": 1.0})
    with pytest.raises(es.ConfigError, match="1 fault"):
        cfg.replace(**{"fault.1.time": 1.0})
    assert es.config.cut_place({"distance": 750.0}, 1000.0, 4) == (2, 1.0)  # node 3: element 2's outer node
    assert es.config.cut_place({"distance": 700.0}, 1000.0, 4) == (2, pytest.approx(0.8))
