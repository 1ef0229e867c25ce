"""The scene's energy: kinetic, rotational, gravitational and elastic."""

from __future__ import annotations

import functools

import jax.numpy as jnp

from jaxdem.engine.contact.geometry import Constants
from jaxdem.engine.contact.table import NORMAL
from jaxdem.engine.pairs import Grains, pair_contacts, pair_list
from jaxdem.engine.state import inertia
from jaxdem.engine.wall_pass import wall_contact


def energy(spec, params, st):
    """Kinetic, rotational, gravitational and elastic energy (dict of scalars).

    The gravitational energy is -m g.x; in the driven frame the pseudo-force is not
    included (it is time dependent).  The elastic energy sums each law's potential
    (eqs. 3.6, 3.7, 3.10) over the pairs (each once: the half list) and the walls."""
    act = st.active
    m = jnp.where(act, st.mass, 0.0)
    ke = 0.5 * jnp.sum(m[:, None] * st.vel**2)
    rot = 0.5 * jnp.sum((inertia(st) * act)[:, None] * st.omega**2) if spec.rotation else jnp.zeros_like(ke)
    pe_g = -jnp.sum(m[:, None] * params.gravity[None, :] * st.pos)
    law = NORMAL[spec.normal]
    el = jnp.zeros_like(ke)
    if spec.has_pairs:
        consts = functools.partial(Constants, params)
        c, k, *_ = pair_contacts(spec, consts, Grains.of(st), st.pos.T, st.vel.T, pair_list(spec, st), spec.n)
        el = el + jnp.sum(law.energy(c, k))  # each pair once (half list)
    for kw in range(len(spec.walls)):
        c, k, *_ = wall_contact(spec, params, st, kw, st.pos.T, st.vel.T, st.t)
        el = el + jnp.sum(law.energy(c, k))
    return {"kinetic": ke, "rotational": rot, "gravity": pe_g, "elastic": el, "total": ke + rot + pe_g + el}
