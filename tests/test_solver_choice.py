"""solver.method = "auto" and unset tolerances (config.solver_choice): which method and tolerances
each kind of case gets, that the run, the summary and `esail check` say so, that an explicit RK4
where the axial waves ring is warned about, and that the choice keeps a ringing sail's energy where
RK4 at the old default loses it."""

import pytest

import esail_jax as es
from esail_jax.cli import main
from esail_jax.config import HUB_CONTROL_TOLERANCE, RINGING_TOLERANCE, TOLERANCE, solver_choice
from esail_jax._model.model import model_from_config


def _cfg(**changes):
    return es.default_config().replace(**changes)


@pytest.mark.parametrize(("changes", "method", "tol"), [
    ({}, "rk4", TOLERANCE),
    ({"control.mode": "hub+remote"}, "rk4", TOLERANCE),
    ({"control.mode": "hub"}, "dopri8", HUB_CONTROL_TOLERANCE),
    ({"initial.state": "unstretched"}, "dopri8", RINGING_TOLERANCE),
    ({"deployment.enabled": True}, "dopri8", RINGING_TOLERANCE),
    ({"deployment.enabled": True, "initial.state": "unstretched", "control.mode": "hub"}, "dopri8", RINGING_TOLERANCE),
])
def test_auto_choice(changes, method, tol):
    choice = solver_choice(_cfg(**changes))
    assert (choice.method, choice.rtol, choice.atol) == (method, tol, tol)
    assert choice.reason.startswith("chosen by 'auto'")
    model = model_from_config(_cfg(**changes))
    assert model.options.method == method
    assert float(model.controls.rtol) == float(model.controls.atol) == tol


def test_what_is_given_is_kept():
    choice = solver_choice(_cfg(**{"solver.method": "tsit5", "solver.rtol": 1e-6, "initial.state": "unstretched"}))
    assert (choice.method, choice.rtol, choice.atol) == ("tsit5", 1e-6, RINGING_TOLERANCE)
    assert choice.reason.startswith("as set by solver.method")
    given = solver_choice(_cfg(**{"solver.rtol": 1e-7, "solver.atol": 1e-9}))
    assert (given.method, given.rtol, given.atol) == ("rk4", 1e-7, 1e-9)
    assert "unset" not in given.reason


@pytest.mark.parametrize("changes", [{"initial.state": "unstretched"}, {"deployment.enabled": True}])
def test_explicit_rk4_where_waves_ring_is_warned(changes):
    ringing = [w for w in _cfg(**{"solver.method": "rk4", **changes}).warnings() if "RK4 damps" in w]
    assert len(ringing) == 1 and next(iter(changes)) in ringing[0]
    assert not [w for w in _cfg(**changes).warnings() if "RK4 damps" in w]  # auto: no warning
    assert not [w for w in _cfg(**{"solver.method": "rk4"}).warnings() if "RK4 damps" in w]


def test_check_says_which_method_runs(tmp_path, capsys):
    path = tmp_path / "case.toml"
    path.write_text('[initial]\nstate = "unstretched"\n')
    assert main(["check", str(path)]) == 0
    first = capsys.readouterr().out.splitlines()[0]
    assert first.startswith("# integrated with dopri8 at rtol 1e-11, atol 1e-11, chosen by 'auto'")
    assert "initial.state = 'unstretched'" in first


RINGING = {
    "main_tether.count": 3, "main_tether.length": 10.0, "main_tether.elements": 1, "aux_tether.enabled": False,
    "environment.thrust": False, "environment.gravity": False, "initial.state": "unstretched",
    "hub.spin_rate": 0.1, "output.duration": 300.0, "output.save_interval": 1.0, "output.progress": False,
}
"""Three 10 m tethers of one element from unstretched, spinning at 0.1 rad/s, no thrust, gravity or
control: each tether snaps slack and taut again every 1.4 s (its axial mode, 4.5 rad/s) for the whole
run, and the total energy is conserved by the equations."""


@pytest.mark.slow
def test_default_keeps_the_ringing_energy_that_rk4_loses():
    """Relative energy change over 300 s (about 210 periods): measured 1e-11 at the default (Dopri8 at
    1e-11) and 3e-7 with RK4 at 1e-8; the bounds sit 100x and 10x from those. The ringing holds
    about 1e-3 of the energy (the rest is the spin), so RK4 loses about 3e-4 of it."""
    auto = es.simulate(_cfg(**RINGING))
    rk4 = es.simulate(_cfg(**RINGING, **{"solver.method": "rk4", "solver.rtol": 1e-8, "solver.atol": 1e-8}))
    assert auto.attrs["method"] == "dopri8" and auto.attrs["rtol"] == RINGING_TOLERANCE
    assert "method: dopri8 at rtol 1e-11" in es.summary(auto)
    assert "RK4 damps" in rk4.attrs["config_warnings"] and "warning: solver.method = 'rk4'" in es.summary(rk4)
    assert "config_warnings" not in auto.attrs
    assert float(auto.tension_main.min()) == 0.0 and float(auto.tension_main.max()) > 0.3  # it snaps
    drift = {name: abs(float(ds.energy[-1] - ds.energy[0]) / float(ds.energy[0])) for name, ds in
             (("auto", auto), ("rk4", rk4))}
    assert drift["auto"] < 1e-9, drift
    assert drift["rk4"] > 3e-8, drift


def _face_on(**overrides):
    """4 face-on tethers of 8 elements with the ring, 600 s from the spinning equilibrium (the default
    config's tolerance otherwise)."""
    return es.default_config().replace(**{
        "main_tether.count": 4, "main_tether.elements": 8, "aux_tether.elements": 2,
        "output.duration": 600.0, "output.save_interval": 10.0, "output.progress": False, **overrides})


@pytest.mark.slow
@pytest.mark.parametrize("method", ["rk4", "dopri8"])
@pytest.mark.parametrize("damping", [0.0, 0.5])
def test_at_the_stability_limit_few_steps_are_rejected(method, damping):
    """A face-on sail from the equilibrium steps at the method's stability limit
    (``integrate.step_limit``): under 2 % of its steps are rejected over 600 s. Measured, limited
    against free: RK4 3 052 steps (11 rejected) against 3 624 (690), Dopri8 2 300 (0) against 2 658
    (458); with damping 0.5 s (the fastest mode overdamped, ``tau w = 7``: its real root sets the
    limit) RK4 20 986 (0) against 22 469 (3 715), Dopri8 11 315 (0) against 13 157 (3 074)."""
    ds = es.simulate(_face_on(**{"solver.method": method, "main_tether.damping": damping,
                                 "aux_tether.damping": damping}))
    assert ds.attrs["method"] == method and ds.attrs["status"] == "ok"
    assert ds.attrs["num_rejected_steps"] < 0.02 * ds.attrs["num_steps"], (
        ds.attrs["num_rejected_steps"], ds.attrs["num_steps"])
