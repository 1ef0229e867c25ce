"""Neighbour search: jax-md's cell-list ``partition.neighbor_list`` or all pairs.

Both give a Dense ``(N, M)`` index array whose padding value is N.

* The rebuild decision is ours, not jax-md's: the list is built with
  ``dr_threshold=0`` (so jax-md's ``update`` always rebuilds) and a cutoff that already
  includes the skin, and we call it only when some grain moved more than skin/2 since the
  last build.  For a batch the test is one ``any`` over all copies, followed by one
  ``lax.cond`` - under ``vmap`` a per-copy ``lax.cond`` would become a select and rebuild
  every copy every step.
* Overflow (neighbour or cell capacity) is a sticky bit in the list; the host checks it
  after each chunk, reallocates with more room and reruns the chunk (``run.py``).
* Inactive grains are parked on a lattice in an empty layer above the domain, so they
  neither crowd a cell nor become anyone's neighbour.
* ``import jax_md`` is lazy: it costs seconds and is needed only for the cell path.
"""

from __future__ import annotations

import dataclasses
import functools

import numpy as np
import jax.numpy as jnp

from .contact.table import NORMAL


def cutoff(spec, max_radius: float) -> float:
    """Largest centre distance at which two grains interact."""
    return 2.0 * max_radius * NORMAL[spec.normal].range_factor


class Layout:
    """The static geometry of the cell-list box (hashable, derived from the spec)."""

    def __init__(self, spec, max_radius):
        self.rc = float(cutoff(spec, max_radius))
        self.skin = float(spec.skin)
        lo = np.asarray(spec.domain_lo, dtype=np.float64)
        hi = np.asarray(spec.domain_hi, dtype=np.float64)
        s = (self.rc + self.skin) * 1.01  # parking lattice spacing: no parked neighbours
        ext = hi - lo
        nx = max(int(ext[0] // s), 1)
        ny = max(int(ext[1] // s), 1)
        layers = -(-spec.n // (nx * ny))
        self.lo = lo
        self.box = np.array([ext[0], ext[1], ext[2] + (layers + 1) * s])
        i = np.arange(spec.n)
        park = np.stack(
            [(i % nx + 0.5) * s, ((i // nx) % ny + 0.5) * s, ext[2] + (i // (nx * ny) + 1.0) * s], axis=1
        )
        self.park = park  # in box coordinates
        self.key = (tuple(self.box), self.rc, self.skin, float(spec.capacity_multiplier), spec.n)


@functools.lru_cache(maxsize=64)
def _fns(key):
    from jax_md import partition, space  # lazy: heavy import

    box, rc, skin, mult, n = key
    displacement, _ = space.free()
    return partition.neighbor_list(
        displacement,
        np.asarray(box),
        r_cutoff=rc + skin,
        dr_threshold=0.0,
        capacity_multiplier=mult,
        format=partition.NeighborListFormat.Dense,
    )


def box_positions(layout: Layout, pos, active):
    """Positions in the cell box: shifted, clipped into it, inactive grains parked."""
    p = pos - jnp.asarray(layout.lo, pos.dtype)
    box = jnp.asarray(layout.box, pos.dtype)
    p = jnp.clip(p, 0.0, box * (1.0 - 1e-7))
    return jnp.where(active[:, None], p, jnp.asarray(layout.park, pos.dtype))


_CELL_FNS = {}


def allocate(layout: Layout, pos, active, extra_capacity=0):
    """Allocate a neighbour list on the host (not jittable: it sizes the buffers).

    jax-md makes a new cell-list closure at every allocation; the closure is a static
    field of the list, so a fresh one would recompile every jitted chunk.  It depends
    only on the (static) box, cell size and multiplier, so we keep the first one."""
    fns = _fns(layout.key)
    nbrs = fns.allocate(box_positions(layout, pos, active), extra_capacity=extra_capacity)
    if nbrs.cell_list_fn is not None:
        key = (layout.key, nbrs.cell_size)
        nbrs = dataclasses.replace(nbrs, cell_list_fn=_CELL_FNS.setdefault(key, nbrs.cell_list_fn))
    return nbrs


def rebuild(layout: Layout, pos, active, nbrs):
    """Rebuild the list at the current positions (jittable, fixed capacity)."""
    fns = _fns(layout.key)
    return fns.update(box_positions(layout, pos, active), nbrs)


def needs_rebuild(layout: Layout, pos, active, nbrs):
    """True if some active grain moved more than skin/2 since the last build."""
    p = box_positions(layout, pos, active)
    d2 = jnp.sum((p - nbrs.reference_position) ** 2, axis=-1)
    return jnp.any(d2 > (0.5 * layout.skin) ** 2)


def overflowed(nbrs) -> bool:
    """Host-side check of jax-md's sticky overflow bits (a uint8 mask: test != 0)."""
    return bool(np.asarray(nbrs.did_buffer_overflow) != 0)


@functools.lru_cache(maxsize=64)
def _all_pairs_np(n):
    """All j != i, as a Dense (N, N-1) index array."""
    i = np.arange(n)[:, None]
    k = np.arange(n - 1)[None, :]
    return (k + (k >= i)).astype(np.int32)


def all_pairs_idx(n):
    return jnp.asarray(_all_pairs_np(n))


def remap_history(old_idx, new_idx, hist):
    """Carry each contact's history from the old list's slots to the new list's.

    hist: (N, M_old, 3) aligned with old_idx (N, M_old); returns (N, M_new, 3).  A pair
    absent from the old list starts from zero.  O(N M^2), paid only on a rebuild.
    """
    n = old_idx.shape[0]
    valid_new = new_idx < n
    match = (new_idx[:, :, None] == old_idx[:, None, :]) & valid_new[:, :, None]
    return jnp.einsum("nab,nbk->nak", match.astype(hist.dtype), hist)
