"""The neighbour-list rebuild by the fused kernel (neighbors.cc), for
:func:`jaxdem.engine.step.rebuild_lists` when ``spec.kernel == "fused"``.

It gives what :func:`jaxdem.engine.neighbors.rebuild` and
:func:`jaxdem.engine.neighbors.pairs_from_dense` give on the XLA path (jax-md's Dense cell
list, then its i < j entries as a sorted half list): the same Dense list with its rows
sorted, the same half list, and jax-md's neighbour-list overflow bit where a row has
more neighbours than the list's width.  A rebuild of the micro-sorter's list took 290 us
through jax-md's update on one core (some tens of XLA kernels over every candidate of 27
cells), once every ~40 steps at 10 Hz: 40 % of the step.  The lists are discrete (no
derivative flows through them), so the kernel needs no derivative rule.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from jaxdem.engine import neighbors as nb
from jaxdem.engine.kernels import build


def rebuild(layout, pos, active, nbrs, capacity: int, overflow, body=None):
    """(the Dense list rebuilt at pos, the half list of ``capacity`` slots with the sticky
    ``overflow`` bit); ``body``: each sphere's clump (N,), or None."""
    from jaxdem.engine.jaxmd_light import modules

    partition = modules()[0]
    build.load()
    p = nb.box_positions(layout, pos, active)
    N, M = p.shape[0], nbrs.idx.shape[-1]
    dtype = p.dtype
    box = jnp.asarray(np.asarray(layout.box), dtype)
    cut = jnp.asarray([(layout.rc + layout.skin) ** 2], dtype)
    bod = body.astype(jnp.int32) if body is not None else np.zeros((1,), np.int32)
    i32 = lambda *s: jax.ShapeDtypeStruct(s, jnp.int32)  # noqa: E731
    target = "jaxdem_rebuild_f64" if dtype == jnp.float64 else "jaxdem_rebuild_f32"
    idx, occ, hi, hj, n_pairs = jax.ffi.ffi_call(
        target, (i32(N, M), i32(1), i32(capacity), i32(capacity), i32(1)), vmap_method="broadcast_all")(
        p, box, cut, bod, has_body=np.int64(body is not None))
    err = nbrs.error.update(partition.PartitionErrorCode.NEIGHBOR_LIST_OVERFLOW, occ[0] > M)
    new = dataclasses.replace(nbrs, idx=idx, reference_position=p, error=err)
    return new, nb.Pairs(hi, hj, jnp.asarray(overflow) | (n_pairs[0] > capacity))
