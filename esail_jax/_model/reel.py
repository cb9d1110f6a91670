"""The geometry of a deploying sail: segments of fixed deployed elements, their lengths, masses and rates."""

import equinox as eqx
import jax
import jax.numpy as jnp

from .. import config
from .mass import MassParts

__all__ = ["Segment", "chord", "deployed_chain", "deployed_parts", "element_length"]


class Segment(eqx.Module):
    """A stretch of a deployment with a fixed number of deployed elements.

    ``t_ref`` (s) its start, ``length`` (m) the main-tether length then,
    ``rate`` (m/s) its growth, ``active`` the deployed elements per tether.
    """

    t_ref: jax.Array
    length: jax.Array
    rate: jax.Array
    active: jax.Array


def element_length(structure, params):
    """Nominal element length (m) of a deploying tether: final length / capacity."""
    return params.deployment_final_length / structure.main_elements


def deployed_chain(structure, params, length, active):
    """Element rest lengths (m, Ne) and node mask (Ne+1,) of ``active`` deployed elements.

    The deployed elements are the outer ``active`` ones; the root element (next
    to the anchor) takes the rest, ``length - (active - 1) l_e``, in
    ``[l_e, 2 l_e)`` so that it is never stiffer than a full one.
    """
    ne = structure.main_elements
    le = element_length(structure, params)
    e = jnp.arange(ne)
    root = ne - active
    l0 = jnp.where(e > root, le, jnp.where(e == root, length - (active - 1) * le, 0.0))
    node_active = jnp.concatenate([jnp.ones(1), (jnp.arange(1, ne + 1) > root).astype(l0.dtype)])
    return jnp.broadcast_to(l0, (structure.count, ne)), node_active


def chord(structure, params, length):
    """RU-to-RU chord (m) of main tethers of ``length``: ``2 (r + L) sin(pi / m)``."""
    return config.aux_chord(params.hub_radius, length, structure.count)


def deployed_parts(structure, params, coeffs, segment):
    """Lengths and masses of a deploying sail in ``segment``, and their rates: ``(parts, rate_parts, aux_rate_a)``.

    The main tethers' root elements grow at the reel speed; the aux tethers
    leave reels in the remote units, so their two end elements grow by half
    the chord's growth each (``aux_rate_a`` (m_aux, Na) m/s of it at each
    element's first end), and the remote units lose the aux tether they pay
    out; the main reels at the anchors lose what they pay out.
    """
    s, p = structure, params
    m, na = s.count, s.aux_elements
    zeros_m = jnp.zeros(m)
    l0_main, node_active = deployed_chain(s, p, segment.length, segment.active)
    root = (jnp.arange(s.main_elements) == s.main_elements - segment.active)
    l0_main_rate = jnp.broadcast_to(root * segment.rate, l0_main.shape)
    sin = jnp.sin(jnp.pi / m)
    at_a, at_b = 0.5 * (jnp.arange(na) == 0), 0.5 * (jnp.arange(na) == na - 1)
    grown = chord(s, p, segment.length) - chord(s, p, p.deployment_initial_length)
    shape = (s.aux_count, na)
    l0_aux = jnp.broadcast_to(chord(s, p, p.deployment_initial_length) / na + grown * (at_a + at_b), shape)
    aux_rate_a = jnp.broadcast_to(2.0 * sin * segment.rate * at_a, shape)
    l0_aux_rate = jnp.broadcast_to(2.0 * sin * segment.rate * (at_a + at_b), shape)
    stowed = p.aux_linear_density * (chord(s, p, p.deployment_final_length) - chord(s, p, segment.length))
    ru_mass = zeros_m + p.remote_unit_mass + (stowed if s.aux else 0.0)
    ru_mass_rate = zeros_m - (p.aux_linear_density * 2.0 * sin * segment.rate if s.aux else 0.0)
    reel_mass = zeros_m + p.main_linear_density * (p.deployment_final_length - segment.length)
    reel_mass_rate = zeros_m - p.main_linear_density * segment.rate
    d = p.hub_height
    parts = MassParts(s, p, d, coeffs, l0_main, l0_aux, ru_mass, reel_mass, node_active)
    rate_parts = MassParts(s, p, d, coeffs, l0_main_rate, l0_aux_rate, ru_mass_rate, reel_mass_rate, node_active)
    return parts, rate_parts, aux_rate_a
