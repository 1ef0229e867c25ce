"""Locality: the grains in cell order for the length of a chunk (``spec.reorder``).

The pair pass gathers each slot's two grains and scatters its forces back; with the
grains stored in the order of the cells they sit in, a slot's two grains, and the next
slot's, lie close together in memory.  Scrambled, the N = 20 000 bed ran 9 765 against
9 081 us/step in lattice order (docs/benchmarks.md).

The host loop (:func:`jaxdem.engine.run.simulate`, :func:`jaxdem.studies.sweep.run_batch`) puts the state
in cell order at the start of each chunk and back in its own order at its end, so
everything outside a chunk (records, callbacks, checkpoints, errors, the returned state)
sees the grains in the order they came in.  Not at each rebuild inside the step: the
permutation touches the whole state, and a ``lax.cond`` whose operand is the whole
state made XLA:CPU copy it every step (jaxdem.engine.step.maybe_rebuild).  Grains move little
within a chunk compared with a cell, so the order stays local through it.

The lists are rebuilt at the new indices, and each spring of the history law follows
its pair: a pair (i, j) is stored with i < j, so a pair whose order the permutation
swaps takes its spring with the sign flipped (the spring is j's displacement as i sees
it, eq. 3.18, and changes sign with the roles)."""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np

from jaxdem.engine.neighbors import Pairs, box_positions, layout, uses_cell_list
from jaxdem.engine.state import replace

#: the per-grain observables a record holds in grain order (jaxdem.engine.run.OBSERVABLES)
PER_GRAIN = ("pos", "vel", "omega", "force", "torque", "active")


def uses_reorder(spec) -> bool:
    return bool(spec.reorder) and uses_cell_list(spec)


@functools.partial(jax.jit, static_argnums=0)
def cell_order(spec, st):
    """perm with st'[k] = st[perm[k]]: the grains sorted by the cell they sit in (cells of
    the cutoff + skin, x slowest, z fastest), the inactive ones last, ties by index."""
    lay = layout(spec)
    p = box_positions(lay, st.pos, st.active)
    h = lay.rc + lay.skin
    n = np.maximum(np.ceil(lay.box / h).astype(np.int64), 1)
    c = jnp.clip((p / h).astype(jnp.int32), 0, jnp.asarray(n - 1, jnp.int32))
    key = (c[:, 0] * int(n[1]) + c[:, 1]) * int(n[2]) + c[:, 2]
    key = jnp.where(st.active, key, int(np.prod(n)))
    return jnp.argsort(key, stable=True).astype(jnp.int32)


@functools.partial(jax.jit, static_argnums=0)
def permute(spec, params, st, perm):
    """st with its grains in the order ``perm`` (st'[k] = st[perm[k]]) and its lists
    rebuilt for the new indices; the springs follow their pairs."""
    from jaxdem.engine import step as stp

    N = spec.n
    inv = _inverse(perm)
    take = lambda a: None if a is None else a[perm]  # noqa: E731
    cad = st.cadence
    if cad is not None:
        cad = type(cad)(base=cad.base[perm], path=cad.path[perm], broken=cad.broken)
    new = replace(st, pos=take(st.pos), vel=take(st.vel), omega=take(st.omega), force=take(st.force),
                  torque=take(st.torque), radius=take(st.radius), mass=take(st.mass), material=take(st.material),
                  active=take(st.active), wall_history=take(st.wall_history), cadence=cad)
    # the old pairs under their new indices (pads, i = j = N, stay pads), i < j again
    old = st.pairs
    pad = old.i >= N
    a = jnp.where(pad, N, inv[jnp.minimum(old.i, N - 1)])
    b = jnp.where(pad, N, inv[jnp.minimum(old.j, N - 1)])
    swap = a > b
    mapped = Pairs(i=jnp.minimum(a, b), j=jnp.maximum(a, b), overflow=old.overflow, static=old.static)
    hist = st.history
    if hist is not None:
        hist = jnp.where(swap[:, None], -hist, hist)
    ops = (new.pos, new.active, new.radius, new.mass, None, new.nbrs, mapped, hist, new.wall_lists)  # no clumps
    nbrs, pairs, hist, wlists = stp.rebuild_lists(spec, params, ops)
    return replace(new, nbrs=nbrs, pairs=pairs, history=hist, wall_lists=wlists)


def to_cell_order(spec, params, st, batched=False):
    """(st in cell order, perm); for a batch, one perm per copy (B, N)."""
    if batched:
        perm = jax.vmap(lambda s: cell_order(spec, s))(st)
        return jax.vmap(lambda p, s, q: permute(spec, p, s, q))(params, st, perm), perm
    perm = cell_order(spec, st)
    return permute(spec, params, st, perm), perm


def back(spec, params, st, perm, batched=False):
    """The state put back in the order it had before :func:`to_cell_order`."""
    if batched:
        return jax.vmap(lambda p, s, q: permute(spec, p, s, q))(params, st, jax.vmap(_inverse)(perm))
    return permute(spec, params, st, _inverse(perm))


def _inverse(perm):
    """inv with inv[perm[k]] = k."""
    return jnp.zeros_like(perm).at[perm].set(jnp.arange(perm.shape[-1], dtype=perm.dtype))


def guard_back(guard, perm):
    """The runtime guard's record with its grain named by its own index, not its index in
    cell order."""
    p = int(guard.particle)
    return dataclasses.replace(guard, particle=int(np.asarray(perm)[p]) if p >= 0 else p)


def records_back(out, perm):
    """A chunk's records (numpy, leading axis: the records) with the per-grain ones put
    back in the grains' own order."""
    perm = np.asarray(perm)
    for k in PER_GRAIN:
        if k in out:
            v = out[k]
            w = np.empty_like(v)
            w[:, perm] = v
            out[k] = w
    return out
