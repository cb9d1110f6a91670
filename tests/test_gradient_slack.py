"""Derivatives across slack/taut transitions: counted, reported, warned about.

The case: 4 main tethers of 100 m (one element each), the aux ring, hub
spin control (gain 1 N m s), sail angle 30 deg, spin plane 0.2 m off the
hub CM, rtol 1e-10; d spin_rate(300 s) / d (control.gain_hub,
main_tether.length) in forward mode against central differences
(relative step 1e-4) of the same compiled solve, all points in one
vmapped call per start (one compile each).

* From the spinning equilibrium no element changes between slack and taut;
  the derivatives match the differences to 1e-5 (measured: 3e-6 and 3e-7;
  the differences' own error is ~1e-7, the solver's rtol over a 1e-4 step).
* From the unstretched start every element starts on the tension switch
  (zero strain), and hundreds of slack/taut transitions follow: the count
  is non-zero from the first step. The forward-mode derivative of the gain
  (7.0e-7) matches no difference quotient, and those do not settle either
  (1.8e-6 here, 2.1e-8 from unbatched solves with the same step): the
  discrete solution is not differentiable there, which is why
  :func:`esail_jax._drivers.gradients.warn_slack` warns. Asserted: off by > 10 %.
"""

import warnings

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import esail_jax as es
from esail_jax._drivers.gradients import SlackCrossingWarning, observables_fn, slack_message, warn_slack

KEYS = ("control.gain_hub", "main_tether.length")
H_REL = 1e-4
T = 300.0


def case(start):
    return es.default_config().replace(**{
        "main_tether.count": 4, "main_tether.length": 100.0, "main_tether.elements": 1,
        "control.mode": "hub", "control.gain_hub": 1.0, "attitude.sail_angle_deg": 30.0,
        "attitude.spin_plane_offset": 0.2, "solver.rtol": 1e-10, "solver.atol": 1e-10,
        "initial.state": start, "output.progress": False, "solver.method": "dopri8",
    })


@eqx.filter_jit
def _batched(f, values, tangents):
    def one(v, dv):
        def readout(v):
            sol = f.solve(v)
            return sol.observables["spin_rate"][-1], (sol.crossings, sol.first_crossing)

        return jax.jvp(readout, (v,), (dv,), has_aux=True)

    return jax.vmap(one)(values, tangents)


def derivatives(start):
    """``(forward-mode, central differences, crossings, first crossing)`` for each key, one compile."""
    f = observables_fn(case(start), ts=jnp.array([0.0, T]), wrt=KEYS, duration=T, adjoint="forward")
    v0 = {k: float(v) for k, v in f.values0.items()}
    rows, tangents = [], []
    for k in KEYS:  # a tangent along k at the base point
        rows.append(dict(v0))
        tangents.append({j: float(j == k) for j in KEYS})
    for k in KEYS:  # the difference points
        for sign in (1.0, -1.0):
            rows.append({**v0, k: v0[k] * (1.0 + sign * H_REL)})
            tangents.append({j: 0.0 for j in KEYS})
    def stack(dicts):
        return {k: jnp.asarray([d[k] for d in dicts]) for k in KEYS}

    value, tangent, (count, first) = _batched(f, stack(rows), stack(tangents))
    n = len(KEYS)
    ad = np.asarray(tangent[:n])
    up, down = np.asarray(value[n::2]), np.asarray(value[n + 1::2])
    fd = (up - down) / (2.0 * H_REL * np.abs([v0[k] for k in KEYS]))
    return ad, fd, int(count[0]), float(first[0]), f.structure


@pytest.mark.slow
def test_from_the_equilibrium_no_crossing_and_the_derivatives_are_right():
    ad, fd, count, first, structure = derivatives("equilibrium")
    assert count == 0 and first == np.inf
    np.testing.assert_allclose(ad, fd, rtol=1e-5)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        warn_slack(structure, count, first)  # nothing to say


@pytest.mark.slow
def test_from_the_unstretched_start_crossings_are_counted_and_warned_about():
    ad, fd, count, first, structure = derivatives("unstretched")
    assert count > 0
    assert 0.0 < first <= 0.1  # the first step leaves the switch
    assert abs(ad[0] - fd[0]) > 0.1 * abs(fd[0])  # the warning is warranted
    with pytest.warns(SlackCrossingWarning, match=f"crosses {count} slack/taut transitions") as record:
        warn_slack(structure, count, first)
    message = str(record[0].message)
    for remedy in ("initial.state", "tension_model", "horizon"):
        assert remedy in message
    assert slack_message(count, first, smooth_tension=True) is None  # the smooth ramp has no kink
