"""Per-tether voltage: the E-sail's own attitude actuator (docs/model.md section 7).

Each main tether's voltage scales its thrust per unit length through eq. (28).
A *voltage law* maps :class:`VoltageInputs` (time, each tether's spin
phase, the sail angle and its error, the spin rate and its error) to the
voltages (m,) V; they are then bounded to ``[0, max_voltage]``. Laws:

* ``"constant"`` — every tether at ``main_tether.voltage`` (the paper);
* ``"sail_angle"`` — :func:`sail_angle_law`, the Toivanen & Janhunen
  (J. Propul. Power 29(1), 2013) modulation of each tether's thrust with its
  spin phase that holds a commanded sail angle;
* any callable ``law(inputs) -> (m,) V`` written with ``jax.numpy``
  (``es.simulate(cfg, voltage_law=law)``); it is static (a new function
  compiles anew), so gains to tune belong in the config keys it reads from
  ``inputs.params``.

Why the law holds the sail angle and not the spin rate: the thrust on a
straight tether along ``t`` is along ``v - (v.t) t``, so its torque about
the hub, ``r t x f``, is perpendicular to the wind ``v``. Whatever the
voltages, the angular momentum along the wind, ``J w cos(alpha)``, does
not change: turning the sail away from the Sun spins it up. The spin rate
is the remote units' or the hub's to control (``[control]``).
"""

import equinox as eqx
import jax
import jax.numpy as jnp

from . import environment
from .constants import ELEMENTARY_CHARGE, PROTON_MASS


class VoltageInputs(eqx.Module):
    """What a voltage law sees at time ``t`` (SI; angles in rad).

    ``phase`` (m,): each tether's angle about the spin normal ``n``, from the
    Sun line's projection on the spin plane (``pi/2`` leads it in the spin
    sense); ``sail_angle``: between ``n`` and the Sun line, in [0, pi];
    ``spin_rate``: the sail's ``w_t`` about ``n``; the errors are commanded
    minus current; ``cross_speed`` (m,): the wind speed across each
    tether's hub-to-remote-unit line (m/s); ``plasma`` (3,): wind speed (m/s),
    electron density (m^-3) and temperature (eV) at the sail; ``params``: the
    run's :class:`~esail_jax._model.system.Params`.
    """

    t: jax.Array
    phase: jax.Array
    sail_angle: jax.Array
    sail_angle_error: jax.Array
    spin_rate: jax.Array
    spin_rate_error: jax.Array
    cross_speed: jax.Array
    plasma: jax.Array
    params: object


def voltage_for_thrust(fraction, voltage, speed, density, temperature_ev, wire_radius):
    """The voltage (V) at which a wire's thrust (28) is ``fraction`` of its thrust at ``voltage``.

    Eq. (28) at wind speed ``speed`` across the wire (m/s): ``f ~ 1 / sqrt(expm1(x))``
    with ``x = m_p v^2 ln(r0 / r_w) / (e V)``, so
    ``V = V0 x0 / log1p(expm1(x0) / fraction^2)``, exact for a straight wire.
    ``fraction`` in (0, 1] gives a voltage in (0, V0]; 0 gives 0.
    """
    r0 = environment.debye_diameter(density, temperature_ev)
    x0 = PROTON_MASS * speed**2 * jnp.log(r0 / wire_radius) / (ELEMENTARY_CHARGE * voltage)
    safe = jnp.where(fraction > 0, fraction, 1.0)
    v = voltage * x0 / jnp.log1p(jnp.expm1(x0) / safe**2)
    return jnp.where(fraction > 0, v, 0.0)


def sail_angle_law(inputs, smooth=False):
    """Toivanen-Janhunen sail-angle hold: thrust fraction ``1 - m + m sat(c_i)`` per tether.

    ``c_i = -k e sign(w cos alpha) sin(phase_i)`` with ``e`` the sail-angle
    error (rad), ``k`` = ``voltage_control.gain`` (1/rad), ``m`` the thrust
    margin, ``sat`` a clip to [-1, 1] (``smooth``: tanh). The extra thrust
    on the tethers a quarter turn behind the Sun line's projection gives a
    torque along that projection, and the spin turns it (a gyroscope) into a
    change of the sail angle towards the command, at a rate proportional to
    ``k e m |cos alpha| / |w|`` while ``k e`` is small. Returns voltages (m,) V.
    """
    p = inputs.params
    sense = jnp.sign(inputs.spin_rate * jnp.cos(inputs.sail_angle))
    c = -p.voltage_gain * inputs.sail_angle_error * sense * jnp.sin(inputs.phase)
    c = jnp.tanh(c) if smooth else jnp.clip(c, -1.0, 1.0)
    fraction = 1.0 - p.thrust_margin + p.thrust_margin * c
    _, density, temperature = inputs.plasma
    return voltage_for_thrust(fraction, p.voltage, inputs.cross_speed, density, temperature, p.main_radius)


def spin_phase(ru, n, sun_dir, y_b):
    """Spin phases (m,) rad of remote units ``ru`` (3, m) about ``n`` (3,), from ``sun_dir`` projected on the spin plane.

    When the Sun line is along ``n`` (sail angle 0) the reference falls back
    to the projection of ``y_b`` (3,), the hub's Yb axis: any in-plane
    direction will do, the sail-angle law's modulation vanishes there.
    """
    proj = sun_dir - (sun_dir @ n) * n
    norm2 = proj @ proj
    fallback = y_b - (y_b @ n) * n
    e1 = jnp.where(norm2 > 1e-18, proj, fallback)
    e1 = e1 / jnp.sqrt(e1 @ e1)
    e2 = jnp.cross(n, e1)
    return jnp.arctan2(e2 @ ru, e1 @ ru)


def sail_angle(n, sun_dir):
    """Angle (rad) between the spin normal ``n`` and the Sun line ``sun_dir`` (3,), gradient-safe at 0 and pi."""
    c = n @ sun_dir
    s2 = jnp.sum(jnp.cross(n, sun_dir) ** 2)
    s = jnp.sqrt(jnp.where(s2 > 0, s2, 1.0)) * (s2 > 0)
    return jnp.arctan2(s, c)


def tether_voltages(law, t, ru, ru_rate, masses, n, w_t, sun_dir, y_b, wind, plasma, params, smooth=False):
    """Main-tether voltages (m,) V under ``law`` (``"constant"``, ``"sail_angle"`` or a callable), bounded.

    ``ru`` (3, m) remote units from the hub CM, ``ru_rate`` their velocities,
    ``masses`` (m,) theirs, ``n`` spin normal, ``w_t`` sail spin rate (rad/s),
    ``sun_dir`` unit Sun-to-sail direction, ``y_b`` the hub's Yb axis (phase
    fallback), ``wind`` (3,) the wind velocity (m/s), ``plasma`` (3,) speed,
    density, temperature. The sail angle the law sees is that of the remote
    units' angular momentum, which moves only under torque: the spin plane's
    normal ``n`` also nutates (period ~ half a spin for a flat sail), and a
    law that chases that wobble feeds it.
    """
    p = params
    if law == "constant":
        return jnp.full(ru.shape[1], p.voltage)
    h = jnp.sum(masses * jnp.cross(ru, ru_rate, axis=0), axis=1)
    h2 = h @ h
    axis = jnp.where(h2 > 0, h / jnp.sqrt(jnp.where(h2 > 0, h2, 1.0)), n)  # a sail at rest: its plane's normal
    alpha = sail_angle(axis, sun_dir)
    along = (wind @ ru) / jnp.sqrt(jnp.sum(ru * ru, axis=0))
    inputs = VoltageInputs(
        t=t, phase=spin_phase(ru, n, sun_dir, y_b), sail_angle=alpha,
        sail_angle_error=p.commanded_sail_angle - alpha, spin_rate=w_t,
        spin_rate_error=p.desired_spin_rate - w_t,
        cross_speed=jnp.sqrt(jnp.maximum(wind @ wind - along**2, 1.0)), plasma=plasma, params=p,
    )
    v = sail_angle_law(inputs, smooth) if law == "sail_angle" else law(inputs)
    v = jnp.broadcast_to(jnp.asarray(v, jnp.float64), (ru.shape[1],))
    return jnp.clip(v, 0.0, p.max_voltage)
