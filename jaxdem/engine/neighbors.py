"""Neighbour search: jax-md's cell-list ``partition.neighbor_list`` or all pairs.

The contact pass runs over a *half list* (:class:`Pairs`): each pair i < j once, padded
with N to a fixed capacity C, so every contact is evaluated once and its force is added
to i and subtracted from j (Newton's third law, as LAMMPS's ``newton on``).

* The cell-list path asks jax-md for a Dense ``(N, M)`` list (padding N), which jax-md
  prunes to the cutoff; at each rebuild we compact its i < j entries into the half list.
  jax-md's own ``OrderedSparse`` format is not used because with a cell list it keeps
  every candidate of the 27 neighbouring cells, unpruned - several times more pairs.
  In the micro-sorter (N = 250) the Dense list had 4500 slots for 577 pairs, and the
  half list (C = 1.5 x 577) made the pair pass 3.2x faster (experiments/bench/README.md).
* All-pairs mode uses the static list of all N(N-1)/2 pairs.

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
* jax-md is imported lazily, only for the cell path, and only its ``partition`` and
  ``space`` modules (``jaxdem/engine/jaxmd_light.py``: ``import jax_md`` costs seconds).
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxdem.engine.contact.table import NORMAL
from jaxdem.engine.pytree import put


def uses_cell_list(spec) -> bool:
    """Whether the scene keeps a cell-list neighbour list (and so near-wall lists)."""
    return spec.has_pairs and spec.resolved_neighbor == "cell"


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


@functools.lru_cache(maxsize=128)
def layout(spec) -> Layout:
    """The spec's :class:`Layout` (one per spec, cached)."""
    return Layout(spec, spec.max_radius)


@functools.lru_cache(maxsize=64)
def _fns(key):
    from jaxdem.engine.jaxmd_light import modules

    partition, space = modules()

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
    """Positions in the cell box: shifted, clipped into it, inactive grains parked
    (jitted, so a host-side allocation does not compile each operation on its own)."""
    pos = jnp.asarray(pos)
    return _place(pos, active, *(jnp.asarray(a, pos.dtype) for a in (layout.lo, layout.box, layout.park)))


@jax.jit
def _place(pos, active, lo, box, park):
    p = jnp.clip(pos - lo, 0.0, box * (1.0 - 1e-7))
    return jnp.where(active[:, None], p, park)


@functools.lru_cache(maxsize=64)
def _alloc_fns(key):
    """Jitted pieces of an allocation: the largest cell filling and the fill of a list of
    given capacities (one compile each, not jax-md's ~100 eager op compiles)."""
    from jaxdem.engine.jaxmd_light import modules

    partition = modules()[0]
    box, rc, skin, mult, n = key
    box = np.asarray(box)
    cell = rc + skin
    fns = _fns(key)
    if not np.all(cell < box / 3.0):  # as jax-md: too few cells, every pair a candidate
        return None, None, jax.jit(fns.update)
    cl_fn = partition.cell_list(box, cell, mult)
    # jax-md sizes cells from the cell size it adjusted to fill the box exactly
    box2 = box.reshape(1, -1)
    _, cell_size, _, _ = partition._cell_dimensions(3, box2, cell)
    fill = jax.jit(lambda p: jnp.max(partition.count_cell_filling(p, box2, cell_size)))
    return cl_fn, fill, jax.jit(fns.update)


@jax.jit
def _occupancy(idx):
    """The largest neighbour count of a full-width Dense list from jax-md's ``update``.

    Its last column is left out: jax-md's pruning parks every rejected candidate there
    (a scatter with duplicate indices), so it may hold any of them; the valid entries,
    packed first, never reach it (a grain is not its own candidate)."""
    return jnp.max(jnp.sum(idx[:, :-1] < idx.shape[0], axis=1))


def allocate(layout: Layout, pos, active, extra_capacity=0):
    """Allocate a neighbour list on the host (it sizes the buffers): the same list as
    jax-md's ``allocate``, built by its jittable ``update`` into buffers sized here.

    jax-md's own ``allocate`` runs eagerly, op by op: ~4 s of small compiles at each new
    shape.  Here the cell capacity is jax-md's estimate (largest filling x multiplier +
    extra), the list is filled at full candidate width by one jitted ``update``, and cut
    to the largest neighbour count x multiplier + extra, as jax-md's allocate does.  The
    cell-list closure is a static field of the list, so it is made once per layout (a
    fresh one would recompile every jitted chunk)."""
    from jaxdem.engine.jaxmd_light import modules

    partition = modules()[0]
    cl_fn, fill, build = _alloc_fns(layout.key)
    p = box_positions(layout, pos, active)
    N = p.shape[0]
    mult = float(layout.key[3])
    cap = None if cl_fn is None else int(int(fill(p)) * mult) + extra_capacity  # pyright: ignore[reportOptionalCall]  # fill exists with cl_fn
    err = partition.PartitionError(put(np.zeros((), np.uint8)))  # (transfers, not XLA programs)
    template = partition.NeighborList(put(np.zeros((N, 1), np.int32)), p, err, cap, N, partition.NeighborListFormat.Dense,
                                      layout.rc + layout.skin, cl_fn, _fns(layout.key).update)
    full = build(p, template)
    width = full.idx.shape[1]
    m = min(int(int(_occupancy(full.idx)) * mult + extra_capacity), width, N - 1)
    return dataclasses.replace(full, idx=full.idx[:, :m], max_occupancy=m)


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
    """Host-side check of jax-md's sticky overflow bits: its ``did_buffer_overflow``
    (the neighbour- and cell-list overflow bits of the error code), tested in numpy."""
    from jaxdem.engine.jaxmd_light import modules

    pec = modules()[0].PartitionErrorCode
    return bool(np.any(np.asarray(nbrs.error.code) & int(pec.NEIGHBOR_LIST_OVERFLOW | pec.CELL_LIST_OVERFLOW)))


class Pairs(NamedTuple):
    """A half neighbour list: pairs (i[c], j[c]) with i < j, padded with i = j = N.

    overflow: sticky flag, set when a rebuild found more pairs than the capacity.
    static: what the pair pass reads of each slot that changes only with the list
    (:class:`jaxdem.engine.pairs.PairStatic`), or None (then computed each step)."""

    i: Any
    j: Any
    overflow: Any
    static: Any = None


def _half(idx, body):
    """The Dense list's i < j entries; with ``body`` (N,) (each sphere's clump), not
    those of two spheres of one clump (they never touch: no slot of the pair pass)."""
    n = idx.shape[0]
    sel = (idx < n) & (jnp.arange(n)[:, None] < idx)
    if body is not None:
        sel = sel & (body[:, None] != body[jnp.minimum(idx, n - 1)])
    return sel


def count_pairs(idx, body=None):
    """Number of i < j pairs in a Dense (N, M) list (jittable); ``body``: as
    :func:`pairs_from_dense`."""
    return jnp.sum(_half(idx, body), dtype=jnp.int32)


def pairs_from_dense(idx, capacity, overflow=False, body=None):
    """Compact the i < j entries of a Dense (N, M) list into a half list of ``capacity``
    slots, sorted by (i, j).  Jittable; sets ``overflow`` if they do not fit.  With
    ``body`` (N,), each sphere's clump, pairs inside one clump are left out: a rod of
    three spheres has one such pair per sphere, a third of its slots.

    jax-md's cell list orders a row's neighbours by where they sit in the cell buffers,
    which depends on the cell capacity; sorting the rows makes the half list, and with it
    the order in which forces are summed, independent of every list capacity.  A run
    that reallocated (or started with more slack) then gives the same numbers bit for
    bit, not numbers that drift apart by round-off grown chaotic."""
    n, m = idx.shape
    idx = jnp.sort(idx, axis=1)  # padding (n) last
    if m == 0:  # nobody has a neighbour yet
        pad = jnp.full((capacity,), n, jnp.int32)
        return Pairs(pad, pad, jnp.asarray(overflow))
    sel = _half(idx, body)
    flat = jnp.nonzero(sel.ravel(), size=capacity, fill_value=n * m)[0]
    ok = flat < n * m
    f = jnp.where(ok, flat, 0)
    pi = jnp.where(ok, f // m, n).astype(jnp.int32)
    pj = jnp.where(ok, idx.ravel()[f], n).astype(jnp.int32)
    return Pairs(pi, pj, jnp.asarray(overflow) | (jnp.sum(sel) > capacity))


def pair_capacity(n_pairs: int, multiplier: float, extra_capacity: int, n: int) -> int:
    """Half-list capacity: the pair count times the multiplier, plus N/8 slots per unit
    of ``extra_capacity``, at most N(N-1)/2.  The pair count is a bulk quantity (it moves
    by a few per cent as a bed rearranges), so the multiplier covers it; what overflows
    as a bed compacts is the Dense width or a cell.  Every slot costs the pair pass each
    step: with N/2 slots per unit, the 4 units of a first reallocation made the
    micro-sorter step 1.41x slower (89 against 63 us), with N/8 1.14x (71 against 62)."""
    c = int(n_pairs * multiplier) + (extra_capacity * n) // 8
    return max(1, min(c, n * (n - 1) // 2))


def allocate_pairs(idx, multiplier: float, extra_capacity: int = 0, body=None) -> Pairs:
    """Host side: a half list sized from the Dense list ``idx`` (``body``: as
    :func:`pairs_from_dense`)."""
    n = idx.shape[0]
    cap = pair_capacity(int(_count_pairs(idx, body)), multiplier, extra_capacity, n)
    return _pairs_from_dense(idx, cap, False, body)


_count_pairs = jax.jit(count_pairs)
_pairs_from_dense = jax.jit(pairs_from_dense, static_argnums=1)


def overflowed_pairs(pairs) -> bool:
    """Host-side check of the half list's sticky overflow flag (any copy of a batch)."""
    return pairs is not None and bool(np.any(np.asarray(pairs.overflow)))


@functools.lru_cache(maxsize=64)
def _all_pairs_np(n):
    i, j = np.triu_indices(n, k=1)
    return i.astype(np.int32), j.astype(np.int32)


def all_pairs(n) -> Pairs:
    """The static half list of all N(N-1)/2 pairs (all-pairs mode)."""
    i, j = _all_pairs_np(n)
    return Pairs(jnp.asarray(i), jnp.asarray(j), jnp.asarray(False))


def remap_history(old, new, hist, n):
    """Carry each contact's history from the old half list's slots to the new one's.

    hist: (C_old, 3) aligned with ``old``; returns (C_new, 3).  A pair absent from the
    old list starts from zero.  Sort and binary search, O(C log C), paid only on a
    rebuild."""
    wide = jnp.int64 if (n + 1) ** 2 >= 2**31 else jnp.int32
    key = lambda p: p.i.astype(wide) * (n + 1) + p.j.astype(wide)
    k_old, k_new = key(old), key(new)
    order = jnp.argsort(k_old)
    srt = k_old[order]
    at = jnp.clip(jnp.searchsorted(srt, k_new), 0, srt.shape[0] - 1)
    hit = (srt[at] == k_new) & (new.i < n)
    return jnp.where(hit[:, None], hist[order[at]], 0.0)
