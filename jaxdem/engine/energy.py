"""The scene's energy (kinetic, rotational, gravitational, elastic) and the thermo observables
of a state (active grains, kinetic energy, contacts, largest overlap)."""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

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
    if st.bodies is not None:  # rigid clumps: the bodies' energies (jaxdem.engine.clump_step)
        from jaxdem.engine.clump_step import energy as clump_energy

        ke, rot, pe_g = clump_energy(spec, params, st)
    else:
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


@functools.partial(jax.jit, static_argnums=0)
def _contact_counts(spec, params, st):
    pairs = walls = jnp.zeros((), jnp.int32)
    worst = jnp.zeros((), st.pos.dtype)
    if spec.has_pairs:
        consts = functools.partial(Constants, params)
        c, _, ps, *_ = pair_contacts(spec, consts, Grains.of(st), st.pos.T, st.vel.T, pair_list(spec, st), spec.n)
        touch = c.mask & (c.xi > 0)
        pairs = jnp.sum(touch, dtype=jnp.int32)
        worst = jnp.max(jnp.where(touch, c.xi / (2.0 * jnp.minimum(ps.Ri, ps.Rj)), 0.0), initial=0.0)
    for kw in range(len(spec.walls)):
        c, *_ = wall_contact(spec, params, st, kw, st.pos.T, st.vel.T, st.t)
        touch = c.mask & (c.xi > 0)
        walls = walls + jnp.sum(touch, dtype=jnp.int32)
        worst = jnp.maximum(worst, jnp.max(jnp.where(touch, c.xi / (2.0 * st.radius), 0.0), initial=0.0))
    from jaxdem.engine.clump_step import grain_view

    vel, act, _, mass = grain_view(st)  # a clump counts once, at its centre of mass
    ke = 0.5 * jnp.sum(jnp.where(act, mass, 0.0)[:, None] * vel**2)
    return jnp.sum(act, dtype=jnp.int32), ke, pairs, walls, worst


def thermo(spec, params, st) -> dict:
    """What a thermo line shows of a state, as host numbers: the time, the active grains,
    their translational kinetic energy (in the solver's frame: relative to the channel
    when ``scene.frame = "drive"``), the grain-grain contacts (pairs that overlap), the
    grain-wall contacts and the largest overlap as a fraction of the smaller diameter
    (the measure of ``guard.max_overlap``).  Computed apart from the step (one jitted
    evaluation at a chunk's end), so the step does no more work for it."""
    n, ke, pairs, walls, worst = (np.asarray(v) for v in _contact_counts(spec, params, st))
    return {"t": float(np.asarray(st.t)), "active": int(n), "ke": float(ke), "contacts": int(pairs),
            "wall_contacts": int(walls), "max_overlap": float(worst)}
