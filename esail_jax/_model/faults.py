"""Faults in flight: a main tether cut, a remote unit's thruster stuck, a tether's voltage lost (docs/faults.md).

Which faults a run has, and their kinds, are static (``Structure.faults``);
their times, tethers, places and values are traced (``Params.fault_*``), so
a sweep over a cut's time, tether or place compiles once.

A cut of tether ``k`` inside element ``e`` at fraction ``xi`` from its hub
end refines that element at the cut point and splits the node there in two:
element ``e`` becomes the inner piece, from node ``e`` to a new end ``A``
(rest length ``xi l0``), and a new outer piece runs from a new end ``B`` to
node ``e + 1`` (``(1 - xi) l0``). Both ends start where the material point
was, with its velocity: the refined mesh holds the same linear position and
velocity fields, so mass, momentum, angular momentum and kinetic energy are
unchanged by the cut, exactly. A cut at a node (``xi = 1``) needs no outer
piece: element ``e`` ends at ``A`` and node ``e + 1`` keeps the rest.

``A`` and ``B`` are coordinates of the run from its start (the last
``2 c`` columns of ``Q``, ``c`` the number of cuts), dormant until the cut:
a unit dummy mass, no force, at rest. The run is solved piece by piece
between the faults' times (:func:`solve_faulted`); at each time the state is
split (a cut) or the thruster's force read (a stuck thruster), and the
system of the next piece assembled with the faults in effect
(:mod:`esail_jax._model.fault_run`).
"""

import equinox as eqx
import jax
import jax.numpy as jnp

from .gather import chain_forces

__all__ = ["Faults", "cut_columns", "dormant", "element_ends", "faults_in_effect", "gather_forces", "of_kind",
           "one_hot", "piece_lengths"]


class Faults(eqx.Module):
    """The faults in effect in one piece of a run (arrays; zero-sized without faults).

    Cuts (``c`` of them):
    ``hit`` (c, m, Ne) one-hot of the severed element once it is cut (0
    before), ``fraction`` (c,) where along it, ``inside`` (c,) 1 once a cut
    inside an element has made its outer piece. Per tether or remote unit:
    ``powered`` (m, Ne) 1 for the elements at the hub's voltage (0 beyond a
    cut), ``in_sail`` (m,) 1 for the remote units still joined to the hub (a
    cut tether's without an aux ring is not: the spin estimate and the
    control leave it out), ``volt_lost`` / ``volt_value`` (m,) a lost
    voltage (V), ``stuck`` / ``stuck_force`` (m,) a stuck thruster's force
    (N, along the spin direction).
    """

    hit: jax.Array
    fraction: jax.Array
    inside: jax.Array
    powered: jax.Array
    in_sail: jax.Array
    volt_lost: jax.Array
    volt_value: jax.Array
    stuck: jax.Array
    stuck_force: jax.Array


def one_hot(index, size):
    """``(arange(size) == index)`` as floats, for traced float indices (..., size)."""
    return (jnp.arange(size) == jnp.round(index)[..., None]).astype(jnp.float64)


def of_kind(structure, kind):
    """Indices (k,) int32 of the faults of one kind, in ``[[fault]]`` order."""
    return jnp.asarray([i for i, k in enumerate(structure.faults) if k == kind], jnp.int32)


def faults_in_effect(structure, params, on=None, frozen=None):
    """The :class:`Faults` of a piece: ``on`` (F,) which faults have happened (default none), ``frozen`` (F,)
    the force (N) each stuck thruster with no given force had at its time."""
    s, p = structure, params
    kinds = s.faults
    count, ne = s.count, s.main_elements
    on = jnp.zeros(len(kinds)) if on is None else on
    frozen = jnp.zeros(len(kinds)) if frozen is None else frozen
    tether = one_hot(p.fault_tether, count)  # (F, m)
    cut, volt, stuck = (of_kind(s, kind) for kind in ("cut", "voltage_loss", "stuck_thruster"))
    element = one_hot(p.fault_element[cut], ne)  # (c, Ne)
    cut_on = on[cut]
    hit = cut_on[:, None, None] * tether[cut][:, :, None] * element[:, None, :]
    fraction = p.fault_fraction[cut]
    inside = cut_on * (fraction < 1.0)
    beyond = jnp.cumsum(element, axis=1) - element  # elements past the severed one
    dead = cut_on[:, None, None] * tether[cut][:, :, None] * beyond[:, None, :]
    powered = 1.0 - jnp.sum(dead, axis=0)
    lost_ru = jnp.sum(cut_on[:, None] * tether[cut], axis=0)
    in_sail = jnp.ones(count) if s.aux else 1.0 - lost_ru
    volt_lost = jnp.sum(on[volt][:, None] * tether[volt], axis=0)
    volt_value = jnp.sum((on[volt] * p.fault_value[volt])[:, None] * tether[volt], axis=0)
    force = jnp.where(p.fault_given[stuck] > 0, p.fault_value[stuck], frozen[stuck])
    stuck_on = jnp.sum(on[stuck][:, None] * tether[stuck], axis=0)
    stuck_force = jnp.sum((on[stuck] * force)[:, None] * tether[stuck], axis=0)
    return Faults(hit=hit, fraction=fraction, inside=inside, powered=powered, in_sail=in_sail,
                  volt_lost=volt_lost, volt_value=volt_value, stuck=stuck_on, stuck_force=stuck_force)


def piece_lengths(l0_main, faults):
    """Rest lengths (m) after the cuts in effect: the main elements (m, Ne), each severed one its inner
    piece, and the outer pieces (c,) (0 for a cut at a node, or one that has not happened)."""
    severed = jnp.sum(faults.hit * (1.0 - faults.fraction)[:, None, None], axis=0)
    outer = jnp.sum(faults.hit * l0_main[None], axis=(1, 2)) * (1.0 - faults.fraction) * faults.inside
    return l0_main * (1.0 - severed), outer


def element_ends(main, points, faults):
    """Element end nodes with the cuts in effect: main ``(xa, xb)`` (k, m, Ne), outer pieces ``(pa, pb)`` (k, c).

    ``main`` (k, m, Ne+1) the main chains, ``points`` (k, c, 2) the cut ends
    ``A``, ``B``. A severed element ends at ``A``; an outer piece runs from
    ``B`` to the severed element's outer node (0 where it does not exist).
    """
    xa, xb = main[:, :, :-1], main[:, :, 1:]
    hit = faults.hit
    if not hit.shape[0]:
        return (xa, xb), (points[:, :, 0], points[:, :, 1])
    at_a = jnp.einsum("cte,kc->kte", hit, points[:, :, 0])
    xb = xb * (1.0 - jnp.sum(hit, axis=0)) + at_a
    outer = jnp.einsum("cte,kte->kc", hit, main[:, :, 1:])
    return (xa, xb), (points[:, :, 1], outer)


def gather_forces(fa, fb, ga, gb, faults):
    """Nodal forces from element end forces with the cuts in effect: main (k, m, Ne+1) and cut ends (k, c, 2).

    ``fa``, ``fb`` (k, m, Ne) on the main elements' ends (a severed
    element's second end is ``A``), ``ga``, ``gb`` (k, c) on the outer
    pieces' (``B`` and the severed element's outer node). The transpose of
    :func:`element_ends`.
    """
    hit = faults.hit
    if not hit.shape[0]:
        return chain_forces(fa, fb), jnp.zeros(fa.shape[:1] + (0, 2), fa.dtype)
    on_a = jnp.einsum("cte,kte->kc", hit, fb)
    fb = fb * (1.0 - jnp.sum(hit, axis=0)) + jnp.einsum("cte,kc->kte", hit, gb)
    return chain_forces(fa, fb), jnp.stack([on_a, ga], axis=2)


def cut_columns(structure):
    """Column indices (c, 2) of the cut ends ``A``, ``B`` in ``Q``."""
    first = structure.n_points - 2 * structure.cuts
    return first + jnp.arange(2 * structure.cuts).reshape(-1, 2)


def dormant(structure, faults):
    """Coordinate mask (n,): 1 for the cut ends not yet in use (a dummy unit mass, no force, at rest)."""
    mask = jnp.zeros(structure.n_points)
    if not structure.cuts:
        return mask
    cut_on = jnp.sum(faults.hit, axis=(1, 2))
    return mask.at[cut_columns(structure).ravel()].set(jnp.stack([1.0 - cut_on, 1.0 - faults.inside], 1).ravel())
