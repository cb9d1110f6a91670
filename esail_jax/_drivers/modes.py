"""The sail's linear modes, their Campbell diagram, Floquet stability, and their derivatives.

All of it is the vector field linearised in the frame co-rotating with
the spinning equilibrium, on the hub's constraint manifold
(:mod:`esail_jax._model.linear`): JAX gives the Jacobians exactly, the
host takes the eigenvalues (LAPACK through SciPy) and packages them.

* :func:`modes` — eigenvalues and mode shapes about the equilibrium, each
  labelled by what moves (kinetic-energy share per group of the sail).
* :func:`campbell` — the modes against one key, tracked by shape, with
  crossings and near-twice-frequency pairs (parametric resonance) flagged.
* :func:`floquet` — the multipliers of the linearisation about the motion
  from the configured start over one period (a monodromy matrix by
  forward mode through fixed-step RK4); :func:`stability_map` over two keys.
* :func:`mode_sensitivity` — derivatives of frequencies and growth rates
  with respect to config keys (first-order eigenvalue perturbation with the
  exact derivative of the Jacobian).
"""

from __future__ import annotations

import dataclasses
import functools
import math
import warnings
from collections.abc import Mapping, Sequence

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import scipy.linalg
import scipy.optimize
import xarray as xr

from .. import config as config_mod
from .._model import initial, linear
from .._model.model import Model, model_from_config
from .._model.system import assemble
from .._runtime import precision
from ..config import Config, ConfigError
from .gradients import observables_fn
from .simulate import solve

__all__ = ["GROUPS", "ModesWarning", "campbell", "excited_state", "floquet", "mode_sensitivity", "modes", "stability_map"]

GROUPS = ("hub translation", "hub spin", "hub tilt", "main axial", "main in-plane", "main out-of-plane",
          "remote-unit bounce", "remote-unit in-plane", "remote-unit out-of-plane", "aux ring")
"""The groups a mode's kinetic energy is shared among; a mode is labelled by its largest
(or ``rigid translation`` / ``rigid rotation`` when the whole sail moves as one body)."""

DIRECTIONS = ("axial", "in_plane", "out_of_plane")
RIGID_SHARE = 0.99  # a mode this much a rigid motion of the whole sail is labelled rigid
PHASES = 8  # samples of the spin period whose Jacobians are averaged when the thrust turns with the sail
RESIDUAL = 1e-3  # an equilibrium residual (of the centripetal acceleration) above this is warned about
RETURN = 1e-2  # a Floquet start whose state after the period is this far (relative) from it is warned about
STEP_SCALE = 1.0  # Floquet's RK4 step times the fastest mode's |lambda|: RK4 amplitude error (h w)^6 / 72 a step


class ModesWarning(UserWarning):
    """A linearisation whose reference is not what the analysis assumes (not at rest, not periodic)."""


# --------------------------------------------------------------------------
# The linearisation (jitted)


def _equilibrium_point(system):
    """The spinning equilibrium as a flattened rotating-frame state (6n,) and the frame's rate (3,)."""
    omega = linear.frame_rate(system)
    y0 = initial.equilibrium(system)
    return linear.flat(linear.to_rotating(0.0, y0, omega)), omega


def _spin_period(omega):
    return 2.0 * jnp.pi / jnp.sqrt(omega @ omega)


def _averaged_jacobian(system, x0, omega, phases):
    """The reduced Jacobian (2r, 2r) averaged over ``phases`` equally spaced times of the spin period."""
    period = _spin_period(omega)
    times = jnp.where(jnp.isfinite(period), period, 0.0) * jnp.arange(phases) / phases  # a sail at rest: t = 0
    basis = linear.tangent_basis(x0)
    mats, leaks = jax.lax.map(lambda t: linear.reduced_jacobian(t, x0, basis, system, omega), times)
    return jnp.mean(mats, axis=0), jnp.max(leaks)


@eqx.filter_jit
def _linearised(model: Model, phases: int) -> dict:
    """The reduced Jacobian about the equilibrium and what labelling needs."""
    system = assemble(model.structure, model.params)
    x0, omega = _equilibrium_point(system)
    jac, leak = _averaged_jacobian(system, x0, omega, phases)
    n = x0.shape[0] // 6
    accel = linear.rotating_field(0.0, x0, system, omega)[3 * n :].reshape(n, 3)
    q = x0[: 3 * n].reshape(n, 3)
    centripetal = jnp.cross(omega, jnp.cross(omega, q))
    # the tethers' force residual (the hub's shows as a drift of the whole sail, which the rigid modes absorb)
    residual = jnp.max(jnp.abs((system.mass @ accel)[4:])) / jnp.max(jnp.abs(system.mass[4:, 4:] @ centripetal[4:]))
    return {"jacobian": jac, "leak": leak, "x0": x0, "omega": omega, "basis": linear.tangent_basis(x0),
            "mass": system.mass, "residual": residual,
            "inertia": system.inertia_b, "hub_mass": model.params.hub_mass}


def _phases(cfg: Config) -> int:
    """Jacobians averaged: several when the thrust (fixed in space) turns in the spinning frame."""
    return PHASES if cfg.environment.thrust else 1


# --------------------------------------------------------------------------
# Labels: kinetic-energy shares, rigid motion, nodal harmonic


@dataclasses.dataclass(frozen=True)
class _Layout:
    """Column groups of one structure's coordinates and its equilibrium directions (host side)."""

    count: int
    elements: int
    q0: np.ndarray  # (n, 3) equilibrium positions
    mass: np.ndarray  # (n, n)
    inertia: np.ndarray  # (3, 3) hub, body axes
    hub_mass: float
    axis: np.ndarray  # (3,) the spin axis Xb
    radial: np.ndarray  # (m, Ne, 3) unit radial direction at each main node

    @classmethod
    def of(cls, cfg, lin):
        m, ne = cfg.main_tether.count, cfg.main_tether.elements
        n = lin["mass"].shape[0]
        q0 = np.asarray(lin["x0"][: 3 * n]).reshape(n, 3)
        axis = q0[1] - q0[0]
        axis /= np.linalg.norm(axis)
        nodes = q0[4 : 4 + m * ne].reshape(m, ne, 3)
        perp = nodes - np.einsum("mei,i->me", nodes, axis)[..., None] * axis
        radial = perp / np.linalg.norm(perp, axis=-1, keepdims=True)
        return cls(m, ne, q0, np.asarray(lin["mass"]), np.asarray(lin["inertia"]),
                   float(lin["hub_mass"]), axis, radial)

    @functools.cached_property
    def directions(self):
        """Unit vectors (m, Ne, 3 directions, 3) of the local axial, in-plane and out-of-plane directions."""
        axis = np.broadcast_to(self.axis, self.radial.shape)
        return np.stack([self.radial, np.cross(axis, self.radial), axis], axis=2)

    @functools.cached_property
    def rigid_fields(self):
        """The six rigid motions of the whole sail (6, n, 3): translations, then rotations about the hub CM."""
        arms = self.q0 - self.q0[0]
        arms[2:4] = self.q0[2:4]
        moves = np.ones(len(self.q0))
        moves[2:4] = 0.0
        trans = [np.outer(moves, e) for e in np.eye(3)]
        turns = [np.cross(e, arms) for e in np.eye(3)]
        return np.stack(trans + turns)


def _energy_shares(layout, shape):
    """Kinetic-energy shares (len(GROUPS),) of a complex position shape (n, 3), summing to 1."""
    m, ne = layout.count, layout.elements
    mx = layout.mass @ shape
    per_col = np.real(np.sum(np.conj(shape) * mx, axis=1))
    total = np.sum(per_col)
    out = dict.fromkeys(GROUPS, 0.0)
    # the hub: its energy split as a rigid body's, translation / spin / tilt
    hub = np.sum(per_col[:4])
    d = np.linalg.norm(layout.q0[1] - layout.q0[0])
    e = [(layout.q0[1] - layout.q0[0]) / d, layout.q0[2], layout.q0[3]]
    de = [(shape[1] - shape[0]) / d, shape[2], shape[3]]
    w = 0.5 * sum(np.cross(a, b) for a, b in zip(e, de))
    jx, jt = layout.inertia[0, 0], layout.inertia[1, 1]
    spin = w @ layout.axis
    parts = np.array([layout.hub_mass * np.vdot(shape[0], shape[0]).real, jx * abs(spin) ** 2,
                      jt * (np.vdot(w, w).real - abs(spin) ** 2)])
    parts = hub * parts / max(np.sum(parts), 1e-300)
    out["hub translation"], out["hub spin"], out["hub tilt"] = parts
    # main tethers: local directions; the last node carries the remote unit
    dirs = layout.directions
    x = shape[4 : 4 + m * ne].reshape(m, ne, 3)
    f = mx[4 : 4 + m * ne].reshape(m, ne, 3)
    comp = np.real(np.conj(np.einsum("mekj,mej->mek", dirs, x)) * np.einsum("mekj,mej->mek", dirs, f))
    tether, tips = np.sum(comp[:, :-1], axis=(0, 1)), np.sum(comp[:, -1], axis=0)
    for k, name in enumerate(("main axial", "main in-plane", "main out-of-plane")):
        out[name] = tether[k]
    for k, name in enumerate(("remote-unit bounce", "remote-unit in-plane", "remote-unit out-of-plane")):
        out[name] = tips[k]
    out["aux ring"] = np.sum(per_col[4 + m * ne :])
    return np.array([out[g] for g in GROUPS]) / total


def _rigid_share(layout, shape):
    """Mass-weighted share (translation, rotation) of a position shape (n, 3) that is rigid motion of the sail."""
    fields = layout.rigid_fields
    mf = np.einsum("ij,kjl->kil", layout.mass, fields)
    gram = np.einsum("kil,hil->kh", fields, mf)
    rhs = np.einsum("kil,il->k", mf, shape)
    coef = np.linalg.solve(gram, rhs)
    norm = np.real(np.sum(np.conj(shape) * (layout.mass @ shape)))
    part = lambda sl: np.real(np.conj(coef[sl]) @ gram[sl, sl] @ coef[sl]) / norm  # noqa: E731
    return part(slice(0, 3)), part(slice(3, 6))


def _harmonic(layout, shape):
    """The nodal harmonic (-m/2, m/2] of the main tethers' local shape: 0 all tethers in phase."""
    m, ne = layout.count, layout.elements
    x = shape[4 : 4 + m * ne].reshape(m, ne, 3)
    local = np.einsum("mekj,mej->mek", layout.directions, x)
    power = np.sum(np.abs(np.fft.fft(local, axis=0)) ** 2, axis=(1, 2))
    k = int(np.argmax(power))
    return k - m if k > m // 2 else k


def _label(shares, rigid):
    if sum(rigid) >= RIGID_SHARE:
        return "rigid translation" if rigid[0] >= rigid[1] else "rigid rotation"
    return GROUPS[int(np.argmax(shares))]


def _describe(layout, shapes):
    """Labels, energy shares (k, groups), rigid shares (k,) and harmonics (k,) of position shapes (k, n, 3)."""
    shares = np.array([_energy_shares(layout, s) for s in shapes])
    rigid = [_rigid_share(layout, s) for s in shapes]
    labels = [_label(sh, rg) for sh, rg in zip(shares, rigid)]
    return labels, shares, np.array([sum(r) for r in rigid]), np.array([_harmonic(layout, s) for s in shapes])


def _clusters(lam, rel=1e-6):
    """Slices of runs of nearly equal eigenvalues in ``lam`` (sorted by frequency)."""
    start = 0
    while start < len(lam):
        stop = start + 1
        while stop < len(lam) and abs(lam[stop] - lam[start]) <= rel * max(abs(lam[start]), 1e-12):
            stop += 1
        yield slice(start, stop)
        start = stop


def _adapted(lin, layout, lam, vectors):
    """Reduced eigenvectors (2r, k) with each cluster's basis made mass-orthonormal and symmetry-adapted.

    The eigenvectors LAPACK returns for a cluster of nearly equal eigenvalues
    (the sail's m-fold symmetry makes many; the out-of-plane family sits
    within 1e-4 of the spin rate) are an arbitrary, and where the cluster is
    nearly defective nearly parallel, basis of its invariant subspace. Within
    each cluster this takes a mass-orthonormal basis of the same span, then
    the eigenvectors of the shift by one tether restricted to it, so that
    each mode has one nodal harmonic (all tethers in phase, or a wave round
    the sail).
    """
    out = vectors.copy()
    chol = np.linalg.cholesky(np.kron(layout.mass, np.eye(3)))
    m, ne = layout.count, layout.elements
    dirs = layout.directions
    for sl in _clusters(lam):
        if sl.stop - sl.start < 2:
            continue
        block = vectors[:, sl]
        pos = _positions(lin, block).reshape(sl.stop - sl.start, -1).T  # (3n, c)
        _, r = np.linalg.qr(chol.T @ pos)
        block = block @ np.linalg.inv(r)  # mass-orthonormal positions
        local = np.einsum("mekj,cmej->cmek", dirs, _positions(lin, block)[:, 4 : 4 + m * ne].reshape(-1, m, ne, 3))
        flat = local.reshape(len(local), -1).T
        shifted = np.roll(local, -1, axis=1).reshape(len(local), -1).T
        shift = np.linalg.lstsq(flat, shifted, rcond=None)[0]
        _, combos = np.linalg.eig(shift)
        out[:, sl] = block @ combos
    return out


def _normalised(shape):
    """A complex shape scaled so that its largest component is 1 (real)."""
    flat = shape.ravel()
    big = flat[np.argmax(np.abs(flat))]
    return shape / big if abs(big) > 0 else shape


# --------------------------------------------------------------------------
# Eigenvalues on the host


def _kept(eigenvalues):
    """Indices of one eigenvalue per conjugate pair (Im > 0) and every real one, by frequency then growth."""
    scale = max(np.max(np.abs(eigenvalues)), 1e-300)
    tol = 1e-9 * scale
    keep = np.flatnonzero((eigenvalues.imag > tol) | (np.abs(eigenvalues.imag) <= tol))
    order = np.lexsort((eigenvalues.real[keep], np.abs(eigenvalues.imag[keep])))
    return keep[order]


def _positions(lin, vectors):
    """Position shapes (k, n, 3) of reduced eigenvectors (2r, k)."""
    n = lin["mass"].shape[0]
    full = np.asarray(lin["basis"]) @ vectors
    return full[: 3 * n].T.reshape(-1, n, 3)


def _frequency_vars(lam):
    """The per-mode variables of eigenvalues ``lam`` (k,) 1/s."""
    freq = np.abs(lam.imag)
    with np.errstate(divide="ignore", invalid="ignore"):
        period = np.where(freq > 0, 2 * np.pi / freq, np.inf)
        zeta = np.where(np.abs(lam) > 0, -lam.real / np.abs(lam), 0.0)
    return {
        "frequency": (("mode",), freq, {"units": "rad/s", "long_name": "natural frequency in the co-rotating frame"}),
        "frequency_hz": (("mode",), freq / (2 * np.pi), {"units": "Hz", "long_name": "natural frequency"}),
        "period": (("mode",), period, {"units": "s", "long_name": "period (inf: a zero or real eigenvalue)"}),
        "growth_rate": (("mode",), lam.real, {"units": "1/s",
                                               "long_name": "real part of the eigenvalue (> 0 grows)"}),
        "damping_ratio": (("mode",), zeta, {"units": "1", "long_name": "-Re(lambda) / |lambda|"}),
    }


def _model_of(cfg: Config) -> Model:
    precision.require()
    if cfg.deployment.enabled:
        raise ConfigError("deployment.enabled = true: the modes are those of a standing sail; "
                          "set deployment.enabled = false (the deployed length is main_tether.length)")
    if cfg.fault:
        raise ConfigError(f"{len(cfg.fault)} [[fault]] table(s): the modes are those of the intact sail about its "
                          "equilibrium; remove the faults")
    return model_from_config(cfg)


def modes(cfg: Config | None = None) -> xr.Dataset:
    """The linear modes of the sail about its spinning equilibrium, in the co-rotating frame.

    The Jacobian of the vector field (thrust, gravity, control and the aux
    ring included, as the config has them) about the equilibrium
    (``initial.state = "equilibrium"``'s pre-stretched state) on the hub's
    constraint manifold: ``2 (3n - 6)`` eigenvalues, no constraint modes.
    With the thrust on, the wind turns once a spin period in this frame, so
    the Jacobian is periodic; it is averaged over :data:`PHASES` times of
    the period (the periodic part is :func:`floquet`'s). One mode per
    conjugate pair, sorted by frequency.

    Returns:
        An ``xarray.Dataset`` over ``mode``: ``frequency`` (rad/s),
        ``frequency_hz``, ``period`` (s), ``growth_rate`` (1/s, the real
        part), ``damping_ratio``, ``label`` (what moves most, :data:`GROUPS`
        or ``rigid ...``), ``energy`` (mode, group) kinetic-energy shares,
        ``rigid_share``, ``harmonic`` (the nodal harmonic across the main
        tethers, 0: all in phase) and ``main_shape_real`` /
        ``main_shape_imag`` (mode, tether, node, direction): each main node's
        displacement in its axial, in-plane and out-of-plane directions,
        scaled so that the largest component is 1. Its attributes say the
        equilibrium residual and how well the tangent space is kept.
    """
    cfg = config_mod.default_config() if cfg is None else cfg
    model = _model_of(cfg)
    lin = jax.device_get(_linearised(model, _phases(cfg)))
    ds = _modes_dataset(cfg, lin)
    _warn_if_moving(cfg, ds)
    return ds


def _warn_if_moving(cfg, ds):
    """A ModesWarning when the equilibrium of ``ds`` is not at rest in the co-rotating frame."""
    if ds.attrs["equilibrium_residual"] > RESIDUAL:
        warnings.warn(
            f"the equilibrium is not at rest in the co-rotating frame (its force residual is "
            f"{ds.attrs['equilibrium_residual']:.2g} of the largest centripetal force{': the thrust' if cfg.environment.thrust else ''}); "
            "these are the modes of the linearisation"
            + (" averaged over the spin, its periodic part is floquet's" if cfg.environment.thrust else ""),
            ModesWarning, stacklevel=3)


def _eig(jacobian):
    lam, left, right = scipy.linalg.eig(np.asarray(jacobian), left=True, right=True)
    return lam, left, right


def _mode_vectors(cfg, lin, eig=None):
    """The kept eigenvalues (k,), their symmetry-adapted reduced eigenvectors (2r, k) and the layout;
    ``eig``: the Jacobian's :func:`_eig`, if already taken."""
    lam, _, right = _eig(lin["jacobian"]) if eig is None else eig
    keep = _kept(lam)
    layout = _Layout.of(cfg, lin)
    return lam[keep], _adapted(lin, layout, lam[keep], right[:, keep]), layout


def _modes_dataset(cfg, lin, vectors=None):
    """The :func:`modes` Dataset of a linearisation; ``vectors``: its :func:`_mode_vectors`, if already taken."""
    lam, vecs, layout = _mode_vectors(cfg, lin) if vectors is None else vectors
    shapes = _positions(lin, vecs)
    labels, shares, rigid, harmonic = _describe(layout, shapes)
    m, ne = layout.count, layout.elements
    local = np.array([np.einsum("mekj,mej->mek", layout.directions,
                                _normalised(s)[4 : 4 + m * ne].reshape(m, ne, 3)) for s in shapes])
    dims = ("mode", "tether", "node", "direction")
    data = {
        **_frequency_vars(lam),
        "label": (("mode",), np.array(labels, dtype=object), {"long_name": "what moves most"}),
        "energy": (("mode", "group"), shares, {"units": "1", "long_name": "share of the kinetic energy"}),
        "rigid_share": (("mode",), rigid, {"units": "1", "long_name": "share that is rigid motion of the sail"}),
        "harmonic": (("mode",), harmonic, {"units": "1", "long_name": "nodal harmonic across the main tethers"}),
        "main_shape_real": (dims, local.real, {"units": "1", "long_name": "main-node displacement, real part"}),
        "main_shape_imag": (dims, local.imag, {"units": "1", "long_name": "main-node displacement, imaginary part"}),
    }
    coords = {"mode": np.arange(len(lam)), "group": list(GROUPS), "tether": np.arange(m),
              "node": np.arange(1, ne + 1), "direction": list(DIRECTIONS)}
    attrs = {
        "frame": "co-rotating with the spinning equilibrium",
        "spin_rate": float(np.linalg.norm(lin["omega"])),
        "equilibrium_residual": float(lin["residual"]),  # the tethers' |M a| / |M w x (w x q)|, largest entries
        "tangent_leak": float(lin["leak"]),
        "phases_averaged": _phases(cfg),
        "config": cfg.to_toml() if hasattr(cfg, "to_toml") else "",
    }
    return xr.Dataset(data, coords=coords, attrs=attrs)


# --------------------------------------------------------------------------
# Floquet: the monodromy matrix of the linearisation about a periodic motion


def _subspace(vectors):
    """A real orthonormal basis (2r, k') of the span of complex reduced vectors (2r, k) and their conjugates."""
    q, _ = np.linalg.qr(np.concatenate([vectors.real, vectors.imag], axis=1))
    return q


@eqx.filter_jit
def _monodromy(model: Model, sub: jax.Array, offset: jax.Array) -> dict:
    """The monodromy matrix over ``model.controls.duration`` (s) in the rotating frame, on the manifold.

    ``sub`` (2r, k): the reduced directions perturbed (the identity for the
    whole tangent space); ``offset`` (2r,): the start's chart coordinates
    about the configured start (zero, or a mode's shape). Returns
    ``sub^+ B^+ dx(T)/dx(0) B sub`` (k, k) with ``B`` the tangent basis at
    the start, by forward mode through the model's fixed-step solve.
    """
    system = assemble(model.structure, model.params)
    y0 = initial.start(system, model.options.initial_state)
    omega = linear.frame_rate(system)
    x0 = linear.chart(linear.flat(linear.to_rotating(0.0, y0, omega)))(offset)
    to_state = linear.chart(x0)
    t1 = model.controls.duration

    def flow(y):
        start = linear.to_inertial(0.0, linear.unflat(to_state(sub @ y)), omega)
        end = linear.flat(linear.to_rotating(t1, solve(model, start).final, omega))
        return end, end

    jac, end = jax.jacfwd(flow, has_aux=True)(jnp.zeros(sub.shape[1]))  # the reference solve once
    basis = linear.tangent_basis(x0)
    reduced = linear.left_inverse(basis) @ jac
    return {"monodromy": jnp.linalg.pinv(sub) @ reduced, "basis": basis, "x0": x0, "mass": system.mass,
            "omega": omega, "inertia": system.inertia_b, "hub_mass": model.params.hub_mass,
            "end_offset": jnp.linalg.norm(end - x0) / jnp.linalg.norm(x0)}


def _floquet_model(model: Model, period: float, periods: int, steps: int, max_steps: int) -> Model:
    """``model`` integrated with fixed RK4 steps over ``periods`` periods, differentiable in forward mode.

    ``max_steps`` is static (it sizes the compiled loop): :func:`floquet` rounds it up to a power of
    two, so that the points of a :func:`stability_map` share a few compiled programs."""
    options = dataclasses.replace(model.options, method="rk4", adaptive=False, adjoint="forward",
                                  max_steps=int(max_steps))
    duration = period * periods
    controls = eqx.tree_at(lambda c: (c.duration, c.dt0, c.start), model.controls,
                           (jnp.asarray(duration), jnp.asarray(duration / steps), jnp.asarray(0.0)))
    return Model(structure=model.structure, options=options, params=model.params, controls=controls,
                 ts=jnp.asarray([duration]))


def _bounce_period(ds: xr.Dataset) -> float:
    """The period (s) of the remote units' collective bounce (harmonic 0) among ``modes``' modes."""
    pick = ds.where((ds.label == "remote-unit bounce") & (ds.harmonic == 0), drop=True)
    if pick.sizes["mode"] == 0:
        pick = ds.isel(mode=[int(ds.energy.sel(group="remote-unit bounce").argmax())])
    return float(pick.period[0])


def _excitation(cfg, lin, vectors, ds, index, amplitude):
    """Chart coordinates (2r,) of the equilibrium displaced along mode ``index`` (real part, at rest), its
    largest node displacement ``amplitude`` m, or ``"unstretched"``: the remote units' stretch from the
    tethers' nominal length (the swing the paper's start gives the bounce). ``index`` may be a label (:data:`GROUPS`): the lowest
    mode of that label with all tethers in phase (harmonic 0), or else the lowest of that label."""
    if isinstance(index, str):
        if index not in GROUPS:
            raise ConfigError(f"excite: mode {index!r}: a mode index or one of {', '.join(GROUPS)}")
        found = np.flatnonzero(ds.label.values == index)
        if found.size == 0:
            raise ConfigError(f"excite: this sail has no mode labelled {index!r}")
        in_phase = found[ds.harmonic.values[found] == 0]
        index = int(in_phase[0] if in_phase.size else found[0])
    if not (isinstance(index, (int, np.integer)) and 0 <= index < ds.sizes["mode"]):
        raise ConfigError(f"excite: mode {index!r} must be an index of modes() (0 .. {ds.sizes['mode'] - 1})")
    if amplitude == "unstretched":
        layout = vectors[2]
        tips = layout.q0[4 : 4 + layout.count * layout.elements].reshape(layout.count, layout.elements, 3)[:, -1]
        radius = np.linalg.norm(tips - np.outer(tips @ layout.axis, layout.axis), axis=1)
        amplitude = float(np.mean(radius) - cfg.hub.radius - cfg.main_tether.length)
    if not (isinstance(amplitude, (int, float)) and math.isfinite(amplitude)):
        raise ConfigError(f"excite: amplitude {amplitude!r} must be a finite number of metres or 'unstretched'")
    vec = vectors[1][:, index]
    shape = _positions(lin, vec[:, None])[0]
    vec = vec / shape.ravel()[np.argmax(np.abs(shape))]
    half = len(vec) // 2
    return np.concatenate([amplitude * vec.real[:half], np.zeros(half)]), index


@eqx.filter_jit
def _displaced(model: Model, offset: jax.Array):
    system = assemble(model.structure, model.params)
    x0, omega = _equilibrium_point(system)
    state = linear.to_inertial(0.0, linear.unflat(linear.chart(x0)(offset)), omega)
    return state.q, state.qd


def excited_state(cfg: Config, mode: int | str, amplitude: float | str):
    """The equilibrium displaced along mode ``mode`` of :func:`modes` (its real part, at rest in the
    co-rotating frame), its largest node displacement ``amplitude`` m: a start for ``es.simulate(cfg, y0=...)``."""
    from .._model.dynamics import State

    model = _model_of(cfg)
    lin = jax.device_get(_linearised(model, _phases(cfg)))
    vectors = _mode_vectors(cfg, lin)
    ds = _modes_dataset(cfg, lin, vectors)
    q, qd = _displaced(model, jnp.asarray(_excitation(cfg, lin, vectors, ds, mode, amplitude)[0]))
    return State(q, qd)


def floquet(
    cfg: Config | None = None,
    *,
    period: float | None = None,
    periods: int = 1,
    max_frequency: float | None = None,
    excite: tuple[int | str, float | str] | None = None,
    threshold: float = 1e-6,
) -> xr.Dataset:
    """Floquet multipliers of the linearised motion from the configured start over one period.

    The motion from ``initial.state`` is integrated over ``periods`` times
    ``period`` with fixed RK4 steps of ``1 / max|lambda|`` (the fastest
    mode of :func:`modes`), and its monodromy matrix, in the co-rotating
    frame on the constraint manifold, is taken by forward mode. A multiplier
    ``mu`` gives the growth rate ``ln|mu| / T`` (1/s) over ``T = periods
    period``. Exact for a periodic motion; for a nearly periodic one (the
    start's motion does not return exactly: ``end_offset``) it is the growth
    over ``T``, and more periods average it.

    Arguments:
        period: s; default the spin period from the equilibrium (the thrust
            turns once a period in the spinning frame), or the remote units'
            collective bounce from the unstretched start (the motion that
            start rings with).
        periods: how many periods the monodromy spans.
        excite: ``(mode, amplitude)``: start instead from the equilibrium
            displaced along that mode of :func:`modes` (its real part, at
            rest), its largest node displacement ``amplitude`` m (or
            ``"unstretched"``: the remote units' stretch beyond the
            tethers' nominal length, the swing the paper's start gives the
            bounce); ``mode`` an index or a label (its lowest in-phase
            mode, e.g. ``"remote-unit bounce"``). The default period is
            then that mode's. The Floquet analysis of the
            sail ringing in one mode (with ``initial.state = "equilibrium"``).
        max_frequency: rad/s; perturb only the span of the modes of
            :func:`modes` up to this frequency (a Galerkin projection, much
            cheaper on a large sail), default every direction.
        threshold: growth rate (1/s) above which a multiplier counts as unstable.

    Returns:
        A Dataset over ``multiplier`` (one per conjugate pair, fastest
        growth first): ``magnitude``, ``angle`` (rad), ``growth_rate``
        (1/s), ``e_folding`` (s), ``label``, ``energy``; attributes
        ``period``, ``step``, ``max_growth_rate``, ``stable``, ``end_offset``
        and ``resolved_frequency``: RK4 damps a mode of frequency ``w`` by
        about ``(w h)^6 / (72 h)`` 1/s, so the growth rates of modes above
        this frequency are biased low by more than ``threshold``.
    """
    cfg = config_mod.default_config() if cfg is None else cfg
    if not (isinstance(periods, int) and periods >= 1):
        raise ConfigError(f"periods = {periods!r}: must be an integer >= 1")
    if period is not None and not (isinstance(period, (int, float)) and math.isfinite(period) and period > 0):
        raise ConfigError(f"period = {period!r}: must be a positive number of seconds")
    if max_frequency is not None and not max_frequency > 0:
        raise ConfigError(f"max_frequency = {max_frequency!r}: must be > 0 rad/s")
    model = _model_of(cfg)
    lin = jax.device_get(_linearised(model, _phases(cfg)))
    vectors = _mode_vectors(cfg, lin)
    lam, right = vectors[0], vectors[1]
    fastest = float(np.max(np.abs(lam)))
    offset = np.zeros(right.shape[0])
    if excite is not None:
        if cfg.initial.state != "equilibrium":
            raise ConfigError("excite: a mode is excited about the equilibrium; set initial.state = 'equilibrium'")
        ds = _modes_dataset(cfg, lin, vectors)
        offset, index = _excitation(cfg, lin, vectors, ds, *excite)
        excite_index, excite_amplitude = index, float(np.max(np.abs(_positions(lin, offset[:, None]))))
        if period is None:
            period = float(ds.period[index])
            if not math.isfinite(period):
                raise ConfigError(f"excite: mode {index} does not oscillate (period inf); give period=")
    if period is None:
        if cfg.initial.state == "equilibrium":
            rate = float(np.linalg.norm(lin["omega"]))
            if rate == 0.0:
                raise ConfigError("period: the sail does not spin (hub.spin_rate = 0 and no orbital rate); give period=")
            period = 2 * np.pi / rate
        else:
            period = _bounce_period(_modes_dataset(cfg, lin, vectors))
    total = period * periods
    steps = max(int(np.ceil(total * fastest / STEP_SCALE)), 1)
    h = total / steps
    if max_frequency is None:
        sub = np.eye(right.shape[0])
    else:
        pick = np.abs(lam.imag) <= max_frequency
        sub = _subspace(right[:, pick])
    fmodel = _floquet_model(model, period, periods, steps, 2 ** int(np.ceil(np.log2(steps + 2))))
    out = jax.device_get(_monodromy(fmodel, jnp.asarray(sub), jnp.asarray(offset)))
    mu, vecs = scipy.linalg.eig(out["monodromy"])
    vecs = sub @ vecs
    keep = np.flatnonzero(mu.imag >= -1e-12 * np.max(np.abs(mu)))
    growth = np.log(np.abs(mu[keep])) / total
    order = keep[np.argsort(-growth)]
    mu, vecs = mu[order], vecs[:, order]
    growth = np.log(np.abs(mu)) / total
    layout = _Layout.of(cfg, out)
    labels, shares, _, harmonic = _describe(layout, _positions(out, vecs))
    resolved = (72.0 * h * threshold) ** (1.0 / 6.0) / h
    with np.errstate(divide="ignore"):
        efold = np.where(growth > 0, 1.0 / np.where(growth > 0, growth, 1.0), np.inf)
    data = {
        "magnitude": (("multiplier",), np.abs(mu), {"units": "1", "long_name": "|mu|"}),
        "angle": (("multiplier",), np.angle(mu), {"units": "rad", "long_name": "arg(mu)"}),
        "growth_rate": (("multiplier",), growth, {"units": "1/s", "long_name": "ln|mu| / T"}),
        "e_folding": (("multiplier",), efold, {"units": "s", "long_name": "1 / growth rate (inf: no growth)"}),
        "label": (("multiplier",), np.array(labels, dtype=object), {"long_name": "what moves most"}),
        "harmonic": (("multiplier",), harmonic, {"units": "1", "long_name": "nodal harmonic across the main tethers"}),
        "energy": (("multiplier", "group"), shares, {"units": "1", "long_name": "share of the kinetic energy"}),
    }
    max_growth = float(np.max(growth))
    attrs = {"period": float(period), "periods": int(periods), "step": float(h), "steps": int(steps),
             "max_growth_rate": max_growth, "stable": int(max_growth <= threshold), "threshold": float(threshold),
             "end_offset": float(out["end_offset"]), "resolved_frequency": float(resolved),
             "directions": int(sub.shape[1]), "start": cfg.initial.state if excite is None else
             f"equilibrium displaced along mode {excite_index} by {excite_amplitude:.6g} m",
             "config": cfg.to_toml()}
    if attrs["end_offset"] > RETURN:
        warnings.warn(f"the motion from the start does not return after {total:.6g} s (it ends "
                      f"{attrs['end_offset']:.2g} of the state away): the multipliers are growth over that time, "
                      "not those of a periodic motion", ModesWarning, stacklevel=2)
    return xr.Dataset(data, coords={"multiplier": np.arange(len(mu)), "group": list(GROUPS)}, attrs=attrs)


# --------------------------------------------------------------------------
# The Campbell diagram: the modes against one key


def _mac(a, b, mass):
    """Modal assurance (ka, kb) between position shapes (ka, n, 3) and (kb, n, 3), mass weighted."""
    ma = np.einsum("ij,kjl->kil", mass, a)
    cross = np.abs(np.einsum("kil,hil->kh", np.conj(ma), b)) ** 2
    na = np.real(np.einsum("kil,kil->k", np.conj(a), ma))
    nb = np.real(np.einsum("kil,kil->k", np.conj(b), np.einsum("ij,kjl->kil", mass, b)))
    return cross / np.outer(na, nb)


def _varied(cfg: Config, key: str, values, least: int = 2) -> list[Config]:
    """One config per value of a non-structural ``key`` (ConfigError for a structural key or too few values)."""
    config_mod.varied_key(key, shared_step=False)
    values = list(values)
    if len(values) < least:
        raise ConfigError(f"values: give at least {least} value{'s' if least > 1 else ''} of {key}")
    return [cfg.replace(**{key: v}) for v in values]


def campbell(cfg: Config | None, key: str, values: Sequence[float], *, max_frequency: float | None = None,
             within: float = 0.05) -> xr.Dataset:
    """The modes' frequencies against one config key, each mode followed by its shape.

    One :func:`modes` per value (one compile: ``key`` must not be
    structural); the rigid motions of the whole sail are left out. Modes are matched from one value to the next by their
    mass-weighted modal assurance (an assignment over all pairs), so a
    branch keeps its identity through a crossing. Flagged: ``crossing``
    (two branches swap order between two values) and ``resonance`` (a
    branch's frequency within ``within`` of twice another's: the principal
    parametric resonance of the slower one when the faster one rings).

    Arguments:
        key: a dotted config key (e.g. ``"hub.spin_rate"``).
        values: its values, in the config's units.
        max_frequency: rad/s; keep the branches below this at the first value.
        within: relative tolerance of the twice-frequency flag.

    Returns:
        A Dataset over ``(value, mode)``: ``frequency`` (rad/s),
        ``growth_rate`` (1/s); ``label`` and ``harmonic`` per branch (at the
        first value); ``crossing_value`` / ``crossing_modes`` over
        ``crossing`` and ``resonance_value`` / ``resonance_modes`` /
        ``resonance_ratio`` over ``resonance`` (the slower branch first).
    """
    cfg = config_mod.default_config() if cfg is None else cfg
    if not 0 < within < 1:
        raise ConfigError(f"within = {within!r}: must be in (0, 1)")
    cfgs = _varied(cfg, key, values)
    phases = _phases(cfg)
    freqs, growths, labels, harmonics, prev = [], [], None, None, None
    for c in cfgs:
        lin = jax.device_get(_linearised(_model_of(c), phases))
        vectors = _mode_vectors(c, lin)
        lam, shapes = vectors[0], _positions(lin, vectors[1])
        if prev is None:
            ds0 = _modes_dataset(c, lin, vectors)
            keep_mode = ~ds0.label.str.startswith("rigid").values
            if max_frequency is not None:
                keep_mode &= ds0.frequency.values <= max_frequency
            order = np.flatnonzero(keep_mode)
            labels, harmonics = ds0.label.values[order], ds0.harmonic.values[order]
        else:
            cost = -_mac(prev, shapes, np.asarray(lin["mass"]))
            _, order = scipy.optimize.linear_sum_assignment(cost)
        lam, shapes = lam[order], shapes[order]
        freqs.append(np.abs(lam.imag))
        growths.append(lam.real)
        prev = shapes
    freq, growth = np.array(freqs), np.array(growths)
    vals = np.asarray(values, dtype=float)
    tol = 1e-6 * np.max(freq)
    gap = freq[:, :, None] - freq[:, None, :]
    clear = np.abs(gap) > tol  # a degenerate pair (the sail's symmetry) does not cross by round-off
    swapped = (np.sign(gap[:-1]) != np.sign(gap[1:])) & clear[:-1] & clear[1:]
    crossings = [(0.5 * (vals[v] + vals[v + 1]), i, j) for v, i, j in zip(*np.nonzero(swapped)) if i < j]
    resonances = []
    for v in range(len(vals)):
        f = freq[v]
        low = np.flatnonzero(f > tol)
        for i in low:
            close = np.flatnonzero(np.abs(f - 2 * f[i]) <= within * 2 * f[i])
            for j in close:
                resonances.append((vals[v], i, j, f[j] / f[i]))
    data = {
        "frequency": (("value", "mode"), freq, {"units": "rad/s", "long_name": "frequency in the co-rotating frame"}),
        "growth_rate": (("value", "mode"), growth, {"units": "1/s", "long_name": "real part of the eigenvalue"}),
        "label": (("mode",), np.asarray(labels, dtype=object), {"long_name": "what moves most (first value)"}),
        "harmonic": (("mode",), np.asarray(harmonics), {"units": "1", "long_name": "nodal harmonic (first value)"}),
        "crossing_value": (("crossing",), np.array([c[0] for c in crossings], float), {"long_name": f"{key} between the two values"}),
        "crossing_modes": (("crossing", "pair"), np.array([c[1:] for c in crossings], int).reshape(-1, 2), {}),
        "resonance_value": (("resonance",), np.array([r[0] for r in resonances], float), {"long_name": key}),
        "resonance_modes": (("resonance", "pair"), np.array([r[1:3] for r in resonances], int).reshape(-1, 2),
                            {"long_name": "slower, faster branch"}),
        "resonance_ratio": (("resonance",), np.array([r[3] for r in resonances], float), {"units": "1"}),
    }
    coords = {"value": vals, "mode": np.arange(freq.shape[1])}
    return xr.Dataset(data, coords=coords, attrs={"key": key, "within": float(within), "config": cfg.to_toml()})


# --------------------------------------------------------------------------
# Design sensitivities


@eqx.filter_jit
def _jacobian_derivative(f, values, phases):
    """The reduced Jacobian's derivative with respect to each of ``values`` (dict of (2r, 2r))."""

    def jacobian(v):
        system = assemble(f.structure, f.params_for(v))
        x0, omega = _equilibrium_point(system)
        return _averaged_jacobian(system, x0, omega, phases)[0]

    return jax.jacfwd(jacobian)(values)


def _cluster_derivative(lam, left, right, d_jac, i, rel=1e-7):
    """d lambda_i (complex) from ``d_jac``: the mean over the cluster of eigenvalues equal to it (symmetry)."""
    near = np.flatnonzero(np.abs(lam - lam[i]) <= rel * max(abs(lam[i]), 1e-300) + 1e-14)
    w, v = left[:, near], right[:, near]
    return np.trace(np.linalg.solve(np.conj(w.T) @ v, np.conj(w.T) @ d_jac @ v)) / len(near)


def mode_sensitivity(cfg: Config | None, wrt: Sequence[str] | str) -> xr.Dataset:
    """Derivatives of every mode's frequency and growth rate with respect to config keys.

    ``d lambda = w^H (dA/dp) v / (w^H v)`` with the exact derivative of the
    reduced Jacobian ``A`` (forward mode through the equilibrium, whose
    derivative is the implicit function theorem's) and ``A``'s left and
    right eigenvectors. A repeated eigenvalue (the sail's symmetry repeats
    many) splits under a change of design; its cluster's mean moves by the
    trace formula, which is what is returned for each mode of the cluster.

    Returns:
        The :func:`modes` Dataset with ``d_frequency`` and ``d_growth_rate``
        (mode, key): rad/s and 1/s per unit of each key (its config unit).
    """
    cfg = config_mod.default_config() if cfg is None else cfg
    model = _model_of(cfg)
    f = observables_fn(cfg, wrt=wrt)
    names = f.names
    d_jac = jax.device_get(_jacobian_derivative(f, f.values0, _phases(cfg)))
    lin = jax.device_get(_linearised(model, _phases(cfg)))
    lam, left, right = _eig(lin["jacobian"])  # one eigendecomposition for the modes and their derivatives
    keep = _kept(lam)
    dlam = np.array([[_cluster_derivative(lam, left, right, np.asarray(d_jac[k]), i) for k in names] for i in keep])
    sign = np.where(lam[keep].imag >= 0, 1.0, -1.0)[:, None]
    ds = _modes_dataset(cfg, lin, _mode_vectors(cfg, lin, (lam, left, right)))
    _warn_if_moving(cfg, ds)
    return ds.assign_coords(key=list(names)).assign(
        d_frequency=(("mode", "key"), sign * dlam.imag, {"units": "rad/s per key unit"}),
        d_growth_rate=(("mode", "key"), dlam.real, {"units": "1/s per key unit"}),
    )


# --------------------------------------------------------------------------
# A stability map over two keys


def stability_map(cfg: Config | None, grid: Mapping[str, Sequence[float]], **floquet_options) -> xr.Dataset:
    """:func:`floquet`'s growth rates over a grid of two config keys.

    ``grid``: ``{key_a: values_a, key_b: values_b}``; every point is one
    :func:`floquet` call with ``floquet_options`` (the compiled programs are
    shared: neither key may be structural). ``excite`` names a mode index
    or label (``("remote-unit bounce", "unstretched")``: each point's
    collective bounce at its own stretch).

    Returns:
        A Dataset over the two keys: ``max_growth_rate`` (1/s), ``e_folding``
        (s, inf where nothing grows), ``stable`` (growth at most
        ``threshold``), ``fastest``: the label of the fastest-growing multiplier, and
        ``growth_rate`` (key_a, key_b, label): the fastest growth among the
        multipliers of each label (-inf where a point has none).
    """
    cfg = config_mod.default_config() if cfg is None else cfg
    if len(grid) != 2:
        raise ConfigError(f"grid: give exactly two keys, got {len(grid)}")
    (ka, va), (kb, vb) = grid.items()
    names = ("rigid translation", "rigid rotation", *GROUPS)
    rows_a = _varied(cfg, ka, va, least=1)
    by_label = np.full((len(va), len(vb), len(names)), -np.inf)
    labels = np.empty((len(va), len(vb)), dtype=object)
    for i, ca in enumerate(rows_a):
        for j, c in enumerate(_varied(ca, kb, vb, least=1)):
            out = floquet(c, **floquet_options)
            for k, name in enumerate(names):
                pick = out.growth_rate.values[out.label.values == name]
                if pick.size:
                    by_label[i, j, k] = pick.max()
            labels[i, j] = str(out.label.values[0])
    growth = by_label.max(axis=2)
    threshold = out.attrs["threshold"]
    with np.errstate(divide="ignore"):
        efold = np.where(growth > 0, 1.0 / np.where(growth > 0, growth, 1.0), np.inf)
    dims = (ka, kb)
    return xr.Dataset(
        {"max_growth_rate": (dims, growth, {"units": "1/s"}), "e_folding": (dims, efold, {"units": "s"}),
         "stable": (dims, growth <= threshold), "fastest": (dims, labels, {"long_name": "label of the fastest growth"}),
         "growth_rate": ((ka, kb, "label"), by_label, {"units": "1/s", "long_name": "fastest growth per label"})},
        coords={ka: np.asarray(va, float), kb: np.asarray(vb, float), "label": list(names)},
        attrs={"threshold": float(threshold), "config": cfg.to_toml()},
    )
