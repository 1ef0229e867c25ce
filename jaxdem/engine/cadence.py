"""Checks at a cadence (``spec.check_every`` = k > 1): the bound that keeps the lists
valid between checks, and the record it keeps (``State.cadence``).  The blocks
themselves run in :func:`jaxdem.engine.step.cadence_rollout`.

A block of k steps: the check step (the rebuild decision, made with a bound on the
motion until the next check), k - 2 plain steps, and a last step that re-inserts.
The pair and wall lists hold while no grain has moved skin/2 since their build
(jax-md's criterion, checked every step by :func:`jaxdem.engine.step.needs_rebuild`).  At the check step
each grain i has moved d_i since the build; the check rebuilds now if
    d_i + max(2 [(k-1) dt |v_i| + ((k-1) dt)^2 |a_i| / 2],  2 s_i)  >  skin/2
for some grain, with s_i its path over the previous block: twice what constant
acceleration would carry it, and twice what it ran last time.  Through the block
each grain's path p_i accumulates, and at its end the flag ``cadence.broken`` is
raised (sticky) if d_i + p_i ever passed skin/2: the lists may then have missed a
contact, and the host reruns the chunk checking every step (jaxdem.engine.run.simulate,
jaxdem.studies.sweep.run_batch).  Exits are counted every step, so none is missed; a grain
that waits for re-insertion waits for the block's last step (up to k - 1 steps).
"""

from __future__ import annotations

import jax.numpy as jnp

from jaxdem.engine import neighbors as nb
from jaxdem.engine.neighbors import layout, uses_cell_list
from jaxdem.engine.state import Cadence, replace


def _displacement(spec, st):
    """(layout, each grain's displacement since the lists' build, in the cell box)."""
    lay = layout(spec)
    p = nb.box_positions(lay, st.pos, st.active)
    return lay, jnp.sqrt(jnp.sum((p - st.nbrs.reference_position) ** 2, axis=-1))


def bound_need(spec, params, st):
    """The check step's rebuild decision (see above), for one scene."""
    lay, d = _displacement(spec, st)
    h = (spec.check_every - 1) * params.dt
    v = jnp.sqrt(jnp.sum(st.vel * st.vel, axis=1))
    a = jnp.sqrt(jnp.sum(st.force * st.force, axis=1)) / st.mass
    reach = 2.0 * jnp.maximum(h * v + 0.5 * h * h * a, st.cadence.path)
    return jnp.any(st.active & (d + reach > 0.5 * lay.skin)) | jnp.any(d > 0.5 * lay.skin)


def block_start(spec, st):
    """After the check step's rebuild decision: d_i (0 where the lists were just built)
    and a new path.  (Measured again after the rebuild, whichever copies of a batch it
    rebuilt: once per block.)"""
    _, d = _displacement(spec, st)
    c = st.cadence
    return replace(st, cadence=type(c)(base=d, path=jnp.zeros_like(c.path), broken=c.broken))


def add_path(spec, params, st):
    """A step without a rebuild decision: each grain's path grows by its drift (inactive
    grains do not move)."""
    c = st.cadence
    path = c.path + jnp.where(st.active, params.dt * jnp.sqrt(jnp.sum(st.vel * st.vel, axis=1)), 0.0)
    return replace(st, cadence=type(c)(base=c.base, path=path, broken=c.broken))


def block_end(spec, st):
    """The flag goes up if some grain's bound d_i + p_i passed skin/2 in the block (p_i
    only grows, so its end is its largest), or is not finite."""
    c = st.cadence
    broken = c.broken | ~jnp.all(c.base + c.path <= 0.5 * layout(spec).skin)
    return replace(st, cadence=type(c)(base=c.base, path=c.path, broken=broken))


def uses_cadence(spec) -> bool:
    """Does a chunk of this scene check at a cadence (``check_every`` > 1, a cell list)?"""
    return (spec.check_every == "auto" or spec.check_every > 1) and uses_cell_list(spec)


def auto_check_every(spec, dt, v_max, every, cap=50):
    """k for ``check_every = "auto"`` (LAMMPS's ``neigh_modify every`` reasoning): the
    steps a grain at the fastest expected speed ``v_max`` takes to move skin/2, floor(skin
    / (2 v_max dt)), at most ``cap``, cut down to the largest divisor of the record
    interval ``every`` (steps) so that no step runs outside a block; >= 1."""
    bound = int(min(cap, max(1.0, 0.5 * spec.skin / max(float(v_max) * float(dt), 1e-300))))
    return max(k for k in range(1, bound + 1) if every % k == 0)


def with_cadence(spec, st):
    """st with a fresh cadence record if its chunks check at a cadence (flag down)."""
    if uses_cadence(spec):
        lead = st.pos.shape[:-1]  # (N,) or (B, N) for a batch
        z = jnp.zeros(lead, st.pos.dtype)
        st = replace(st, cadence=Cadence(base=z, path=z, broken=jnp.zeros(lead[:-1], bool)))
    return st
