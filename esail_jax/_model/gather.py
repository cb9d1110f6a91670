"""Gather and scatter: generalized coordinates to every node of the sail, and nodal forces back.

Coordinates ``Q`` (k, n) hold the hub's four NCF points, each main tether's
free nodes and each aux tether's interior nodes (the column order of
:mod:`esail_jax._model.system`); the anchor nodes are ``p @ anchor_coeffs``
and the aux end nodes are the remote units. :func:`scatter` is the
transpose of :func:`nodes`.
"""

import jax.numpy as jnp

from .smallops import small_matmul

__all__ = ["chain_forces", "cut_points", "nodes", "scatter"]


def nodes(q, structure, anchor_coeffs, active=None):
    """Split coordinates ``q`` (k, n) into hub (k, 4), main (k, m, Ne+1), aux (k, m_aux, Na+1).

    Works for positions, velocities and accelerations alike (the map is linear).
    ``active`` (Ne+1,) marks deployed main nodes; the others are on the reel,
    at the anchor (their coordinates are unused).
    """
    s = structure
    m, ne, na = s.count, s.main_elements, s.aux_elements
    k = q.shape[0]
    p = q[:, :4]
    anchors = small_matmul(p, anchor_coeffs)
    free = q[:, 4 : 4 + m * ne].reshape(k, m, ne)
    if active is not None:
        free = jnp.where(active[1:] > 0, free, anchors[:, :, None])
    main = jnp.concatenate([anchors[:, :, None], free], axis=2)
    if not s.aux:
        return p, main, jnp.zeros((k, 0, na + 1), q.dtype)
    ru = main[:, :, -1]
    inner = q[:, 4 + m * ne : 4 + m * ne + m * (na - 1)].reshape(k, m, na - 1)
    aux = jnp.concatenate([ru[:, :, None], inner, jnp.roll(ru, -1, axis=1)[:, :, None]], axis=2)
    return p, main, aux


def cut_points(q, structure):
    """The cut ends ``A``, ``B`` (k, c, 2) of coordinates ``q`` (k, n): its last ``2 c`` columns."""
    c = structure.cuts
    return q[:, structure.n_points - 2 * c :].reshape(q.shape[0], c, 2)


def scatter(f_hub, f_main, f_aux, structure, anchor_coeffs, active=None, f_cut=None):
    """Generalized force (k, n) from nodal forces on hub points, main and aux nodes, and the cut ends.

    The transpose of :func:`nodes` (and :func:`cut_points`): anchor forces
    reach the hub through the anchor coefficients (with those on reeled
    nodes), aux end forces reach the remote-unit nodes; ``f_cut`` (k, c, 2)
    the forces on the cut ends (zero when None).
    """
    out = _scatter(f_hub, f_main, f_aux, structure, anchor_coeffs, active)
    if not structure.cuts:
        return out
    k = f_hub.shape[0]
    cut = jnp.zeros((k, 2 * structure.cuts), f_hub.dtype) if f_cut is None else f_cut.reshape(k, -1)
    return jnp.concatenate([out, cut], axis=1)


def _scatter(f_hub, f_main, f_aux, structure, anchor_coeffs, active):
    s = structure
    k = f_hub.shape[0]
    if active is None:
        at_anchor = f_main[:, :, 0]
        main_free = f_main[:, :, 1:]
    else:
        at_anchor = f_main[:, :, 0] + jnp.sum(f_main[:, :, 1:] * (1.0 - active[1:]), axis=2)
        main_free = f_main[:, :, 1:] * active[1:]
    hub_part = f_hub + small_matmul(at_anchor, anchor_coeffs.T)
    if not s.aux:
        return jnp.concatenate([hub_part, main_free.reshape(k, -1)], axis=1)
    tips = f_aux[:, :, 0] + jnp.roll(f_aux[:, :, -1], 1, axis=1)
    main_free = main_free.at[:, :, -1].add(tips)
    return jnp.concatenate(
        [hub_part, main_free.reshape(k, -1), f_aux[:, :, 1:-1].reshape(k, -1)], axis=1
    )


def chain_forces(fa, fb):
    """Nodal forces (k, t, e+1) of a chain from element end forces ``fa``, ``fb`` (k, t, e)."""
    pad = jnp.zeros_like(fa[:, :, :1])
    return jnp.concatenate([fa, pad], axis=2) + jnp.concatenate([pad, fb], axis=2)
