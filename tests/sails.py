"""The sails the tests share: one definition each, so that modules with the same
structure and save count share one compiled solve in a pytest process."""

import esail_jax as es

SMALL = {
    "main_tether.count": 4, "main_tether.length": 1000.0, "main_tether.elements": 4,
    "aux_tether.elements": 2, "output.progress": False, "solver.rtol": 1e-7, "solver.atol": 1e-7,
    "initial.state": "unstretched", "solver.method": "dopri8",
}
"""4 tethers x 4 elements of 1 km, a 2-element aux ring: the dynamics, failure and checkpoint tests
(Dopri8: from unstretched tethers the axial waves must be resolved, where order 8 pays)."""

TINY_GRADIENT = {
    "main_tether.count": 3, "main_tether.length": 1000.0, "main_tether.elements": 2,
    "aux_tether.elements": 2, "attitude.sail_angle_deg": 30.0,
    "control.mode": "hub+remote", "control.max_torque": 0.004, "control.max_force": 0.004,
    "control.saturation": "smooth", "solver.tension_model": "smooth", "solver.smooth_strain_width": 1e-5,
    "initial.state": "unstretched", "solver.adaptive": False, "solver.dt0": 0.05, "solver.method": "tsit5",
    "output.progress": False, "solver.max_steps": 64,
}
"""3 tethers x 2 elements of 1 km, hub + remote control, smooth switches (tanh saturation
well inside its bend at these gains), fixed Tsit5 steps of 0.05 s: the gradient and tuning
tests. ``solver.max_steps`` is small because reverse mode allocates its checkpoints from it."""


def small_sail(**overrides):
    """:data:`SMALL` on the default config, with dotted ``overrides``."""
    return es.default_config().replace(**{**SMALL, **overrides})


def tiny_gradient_sail(**overrides):
    """:data:`TINY_GRADIENT` on the default config, with dotted ``overrides``."""
    return es.default_config().replace(**{**TINY_GRADIENT, **overrides})
