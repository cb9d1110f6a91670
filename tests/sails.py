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


TINY_COMBINATIONS = {
    "main_tether.count": 3, "main_tether.length": 500.0, "main_tether.elements": 2, "aux_tether.elements": 2,
    "control.gain_hub": 2.0, "control.gain_remote": 1.0, "control.gain_nutation": 1.0,
    "deployment.initial_length": 300.0, "deployment.final_length": 500.0, "deployment.speed": 1.0,
    "attitude.sail_angle_deg": 30.0, "output.duration": 0.1, "output.save_interval": 0.05,
    "solver.dt0": 0.01, "output.progress": False,
}
"""3 tethers x 2 elements of 500 m with a ring of 2-element aux tethers, every gain on, a reel-out
of 300 -> 500 m; 0.1 s in steps of 0.01 s (fixed) or from 0.01 s (adaptive): every combination of
the switches (tests/test_combinations.py, benchmarks/fuzz_configs.py)."""


def small_sail(**overrides):
    """:data:`SMALL` on the default config, with dotted ``overrides``."""
    return es.default_config().replace(**{**SMALL, **overrides})


def tiny_gradient_sail(**overrides):
    """:data:`TINY_GRADIENT` on the default config, with dotted ``overrides``."""
    return es.default_config().replace(**{**TINY_GRADIENT, **overrides})
