"""Batched execution: a group of grid points as one jitted, vmapped computation.

The copies of a group share one static scene spec and run along a leading batch axis:

* one neighbour-rebuild decision and one insertion decision for the whole batch (under
  vmap a per-copy ``lax.cond`` is a select that does the work for every copy every step);
* all copies share one neighbour capacity; an overflow in any copy reallocates all and
  reruns the chunk from its saved start;
* the batch axis is sharded over all visible devices with ``jax.sharding`` (:func:`shard`;
  the caller pads the batch to a multiple of the device count; results do not depend on
  the device count);
* over several processes (``jax.distributed``, :mod:`jaxdem.studies.sweep.distributed`) the
  devices are those of all processes; the host-side checks, reallocations, records and
  checkpoints then work on the whole batch gathered to every host (:func:`to_host`).
"""

from __future__ import annotations

import dataclasses
import functools
from typing import cast

import numpy as np

from jaxdem.engine.cadence import uses_cadence, with_cadence
from jaxdem.engine.neighbors import layout, uses_cell_list
from jaxdem.engine.pairs import pair_list, with_static
from jaxdem.engine.wall_lists import allocate_wall_lists, build_wall_lists, overflowed_walls, wall_counts


def stack_trees(trees):
    """Stack equal pytrees (States, Params) along a new leading batch axis, as one jitted
    program (per tree structure and count), not one eager op per leaf."""
    return _stacker()(list(trees))


@functools.cache
def _stacker():
    import jax
    import jax.numpy as jnp

    return jax.jit(lambda trees: jax.tree_util.tree_map(lambda *x: jnp.stack(x), *trees))


def batch_overflowed(st_b) -> bool:
    """Host side: did any copy overflow its neighbour list, half list or wall lists?"""
    from jaxdem.engine import neighbors as nb

    if st_b.nbrs is None:
        return False
    return (nb.overflowed(st_b.nbrs) or nb.overflowed_pairs(st_b.pairs)
            or overflowed_walls(st_b.wall_lists))


def allocate_batch(spec, st_b, extra_capacity=0, params_b=None):
    """One neighbour list, half list and (with ``params_b``) set of wall lists per copy,
    all with shared capacities (host side).

    Allocates each copy, takes the largest neighbour, cell, pair and wall capacities, and
    rebuilds every copy with them (so the static fields agree and the lists stack).
    Returns (nbrs_b, pairs_b, wall_lists_b)."""

    from jaxdem.engine import neighbors as nb
    from jaxdem.engine.run import grow_extra

    lay = layout(spec)
    pos = np.asarray(st_b.pos)
    act = np.asarray(st_b.active)
    while True:
        lists = [nb.allocate(lay, pos[b], act[b], extra_capacity) for b in range(pos.shape[0])]
        k = int(np.argmax([l.max_occupancy for l in lists]))
        cap = max(l.cell_list_capacity or 0 for l in lists)
        tmpl = lists[k]
        if tmpl.cell_list_capacity is not None:
            tmpl = dataclasses.replace(tmpl, cell_list_capacity=cap)
        # jitted once per layout and capacity (_jitted): a sweep run point by point
        # allocates every point, and a fresh jax.jit traces and lowers again each time
        nbrs_b = _jitted("rebuild", lay)(st_b.pos, st_b.active, tmpl)
        body = None if st_b.bodies is None else st_b.bodies.of  # spheres of one clump: no slot
        n_pairs = int(np.max(np.asarray(_jitted("count")(nbrs_b.idx, body))))
        C = nb.pair_capacity(n_pairs, spec.capacity_multiplier, extra_capacity, spec.n)
        pairs_b = _jitted("pairs", C)(nbrs_b.idx, st_b.radius, st_b.mass, body)
        if not nb.overflowed(nbrs_b):
            return nbrs_b, pairs_b, _wall_lists_batch(spec, st_b, extra_capacity, params_b)
        extra_capacity = grow_extra(extra_capacity)


def _wall_lists_batch(spec, st_b, extra_capacity, params_b):
    import jax


    if params_b is None or not spec.walls or not uses_cell_list(spec):
        return None
    B = st_b.pos.shape[0]
    one = lambda tree, b: jax.tree_util.tree_map(lambda x: x[b], tree)  # noqa: E731
    counts = [wall_counts(spec, one(params_b, b), st_b.pos[b], st_b.radius[b], st_b.active[b]) for b in range(B)]
    # which walls have a list (count not None) is decided by the spec, so the same in every copy
    most = [None if counts[0][k] is None else max(cast(int, c[k]) for c in counts) for k in range(len(spec.walls))]
    tmpl = allocate_wall_lists(spec, one(params_b, 0), st_b.pos[0], st_b.radius[0], st_b.active[0],
                                   extra_capacity, counts=most)
    return _jitted("wall_lists", spec)(params_b, st_b.pos, st_b.radius, st_b.active, tmpl)


def _with_lists(spec, st_b, extra_capacity, params_b=None):
    """st_b with new shared lists; the springs follow their pairs to the new slots."""
    import jax

    from jaxdem.engine import neighbors as nb
    from jaxdem.engine.state import replace

    nbrs_b, pairs_b, wl_b = allocate_batch(spec, st_b, extra_capacity, params_b)
    hist = st_b.history
    if spec.history and hist is not None and st_b.pairs is not None:
        hist = jax.vmap(lambda o, p, h: nb.remap_history(o, p, h, spec.n))(st_b.pairs, pairs_b, hist)
    return replace(st_b, nbrs=nbrs_b, pairs=pairs_b, history=hist, wall_lists=wl_b)


def reallocate_batch(spec, st_b, extra_capacity, params_b=None):
    """Larger shared lists at st_b's positions; the history follows its slots.  Forces
    are left as they are, so a rerun chunk starts exactly where the first try did."""
    return _with_lists(spec, st_b, extra_capacity, params_b)


def prepare_batch(spec, params_b, st_b, extra_capacity=0):
    """Allocate the shared neighbour lists and the history, and fill the forces."""
    import jax
    import jax.numpy as jnp

    from jaxdem.engine.state import replace

    if uses_cell_list(spec):
        st_b = _with_lists(spec, st_b, extra_capacity, params_b)
    st_b = with_cadence(spec, st_b)
    if spec.history and spec.has_pairs:
        C = pair_list(spec, jax.tree_util.tree_map(lambda x: x[0], st_b)).i.shape[0]
        B = st_b.pos.shape[0]
        if st_b.history is None or st_b.history.shape != (B, C, 3):
            st_b = replace(st_b, history=jnp.zeros((B, C, 3), st_b.pos.dtype))
    return _jitted("init_forces", spec)(params_b, st_b)


@functools.lru_cache(maxsize=64)
def _jitted(kind, *static):
    """The host-side set-up's batched functions, jitted once per static argument (a
    layout, a capacity, a spec): ``rebuild``, ``count``, ``pairs``, ``wall_lists`` and
    ``init_forces`` over the batch axis."""
    import jax

    from jaxdem.engine import neighbors as nb
    from jaxdem.engine import step as stp

    if kind == "rebuild":
        (lay,) = static
        return jax.jit(jax.vmap(lambda p, a, t: nb.rebuild(lay, p, a, t), in_axes=(0, 0, None)))
    if kind == "count":
        return jax.jit(jax.vmap(nb.count_pairs))
    if kind == "pairs":
        (C,) = static
        return jax.jit(jax.vmap(lambda idx, r, m, o: with_static(nb.pairs_from_dense(idx, C, False, o), r, m)))
    (spec,) = static
    if kind == "wall_lists":
        return jax.jit(jax.vmap(lambda p, x, r, a, t: build_wall_lists(spec, p, x, r, a, t), in_axes=(0, 0, 0, 0, None)))
    return jax.jit(jax.vmap(lambda p, s: stp.init_forces(spec, p, s)))


def _observe_b(st_b):
    import jax.numpy as jnp

    f = st_b.flow
    na = jnp.sum(st_b.active, axis=1, dtype=jnp.int32)
    vx = jnp.sum(jnp.where(st_b.active, st_b.vel[..., 0], 0.0), axis=1) / jnp.maximum(na, 1)
    out = {"t": st_b.t, "flow": jnp.stack([f.up, f.down, f.inserted], axis=1), "n_active": na, "mean_vx": vx}
    if f.species is not None:  # per species (a grain's species is its material index)
        one = st_b.material[..., None] == jnp.arange(f.species.shape[1])  # (B, N, S)
        act = one & st_b.active[..., None]
        out["flow_species"] = f.species
        out["species_vx"] = jnp.sum(jnp.where(act, st_b.vel[..., :1], 0.0), axis=1)
        out["n_active_species"] = jnp.sum(act, axis=1, dtype=jnp.int32)
    return out


TRACE_COUNT = {"batch_chunk": 0}


@functools.cache
def _batch_chunk_fn():
    import jax
    from jax import lax

    from jaxdem.engine import step as stp

    @functools.partial(jax.jit, static_argnums=(0, 3, 4))
    def run_batch_chunk(spec, params_b, st_b, n_rec, every):
        TRACE_COUNT["batch_chunk"] += 1
        body = lambda s, _: (stp.batched_step(spec, params_b, s), None)  # forward only: no remat

        def outer(s, _):
            if uses_cadence(spec):
                s = stp.cadence_rollout(spec, params_b, s, every, batched=True)
            else:
                s = lax.scan(body, s, None, length=every)[0]
            return s, _observe_b(s)

        return lax.scan(outer, st_b, None, length=n_rec)

    return run_batch_chunk


@functools.cache
def _single_chunk_fn():
    """:func:`_batch_chunk_fn`'s chunk for a batch of one copy, run as one scene (the
    unbatched step, :func:`jaxdem.engine.run.rollout`): the same records, the same state
    layout.  On the CPU the micro-sorter's unbatched step is 5-10 % faster than the
    step vmapped over one copy, and it traces in a third of the time, so the points of
    ``jaxdem sweep --workers`` (one by one) run this way."""
    import jax
    from jax import lax

    from jaxdem.engine.run import rollout

    @functools.partial(jax.jit, static_argnums=(0, 3, 4))
    def run_single_chunk(spec, params_b, st_b, n_rec, every):
        TRACE_COUNT["batch_chunk"] += 1
        first = lambda tree: jax.tree_util.tree_map(lambda x: x[0], tree)  # noqa: E731
        as_batch = lambda tree: jax.tree_util.tree_map(lambda x: x[None], tree)  # noqa: E731
        params = first(params_b)

        def outer(s, _):
            s = rollout(spec, params, s, every, blocks=True)
            return s, _observe_b(as_batch(s))

        st, recs = lax.scan(outer, first(st_b), None, length=n_rec)
        return as_batch(st), recs

    return run_single_chunk


def multi_process() -> bool:
    """Is this one of several processes (``jax.distributed``)?"""
    import jax

    return jax.process_count() > 1


def to_host(tree):
    """numpy copies of a pytree's arrays; an array sharded across processes is gathered
    first (a collective: every process must call this, in the same order)."""
    import jax
    from jax.experimental import multihost_utils

    def one(x):
        if isinstance(x, jax.Array) and not x.is_fully_addressable:
            return np.asarray(multihost_utils.process_allgather(x, tiled=True))
        return np.asarray(x)

    return jax.tree_util.tree_map(one, tree)


def local(tree):
    """A pytree on this process's default device (gathered across processes if need be)."""
    import jax
    import jax.numpy as jnp

    return jax.tree_util.tree_map(jnp.asarray, to_host(tree))


def shard(tree, n_batch):
    """Spread the leading batch axis over all devices (a no-op on one device).

    Over several processes the devices are those of all of them: every process passes
    the whole batch (the same values) and keeps the shards of its own devices."""
    import jax
    from jax.sharding import Mesh, NamedSharding
    from jax.sharding import PartitionSpec as P

    devs = jax.devices()
    if len(devs) == 1:
        return tree
    mesh = Mesh(np.array(devs), ("batch",))
    sh = NamedSharding(mesh, P("batch"))
    if multi_process():
        return jax.tree_util.tree_map(lambda x: jax.make_array_from_callback(x.shape, sh, lambda i, x=x: x[i]),
                                      to_host(tree))
    return jax.device_put(tree, sh)


def run_batch(spec, params_b, st_b, n_steps, every, chunk_steps, callback=None, start_chunk=0, records=None,
              extra_capacity=0, prepared=False, on_checkpoint=None):
    """Run a batch of copies in checked chunks; returns (state, records, info).

    ``callback(done_steps)`` after each chunk; ``on_checkpoint(state, records, chunk,
    extra_capacity)`` after each chunk too (to save a checkpoint)."""
    import jax

    from jaxdem.engine import reorder as ro
    from jaxdem.engine import run as rn
    from jaxdem.engine.state import ERR_NONE, replace

    B = st_b.pos.shape[0]
    multi = multi_process()
    fn = _single_chunk_fn() if B == 1 and not multi else _batch_chunk_fn()
    if spec.check_every == "auto":  # one k for the batch: the fastest copy's
        ph, sh = to_host(params_b), to_host(st_b)
        one = lambda tree, b: jax.tree_util.tree_map(lambda x: x[b], tree)  # noqa: E731
        spec = spec.replace(check_every=min(rn.resolve_check_every(spec, one(ph, b), one(sh, b), every)
                                            for b in range(B)))
    if not prepared:  # over several processes: prepared here, on the whole batch, then sharded
        st_b = prepare_batch(spec, local(params_b) if multi else params_b, local(st_b) if multi else st_b,
                             extra_capacity)
    elif st_b.cadence is None:  # prepared for a spec that checked every step
        st_b = with_cadence(spec, st_b)
    if multi:  # host-side work (checks, reallocation, records, checkpoints) sees the whole batch
        params_host, start_host = local(params_b), local(st_b)
        params_b, st_b = shard(params_host, B), shard(start_host, B)
    per = max(1, chunk_steps // every)
    n_rec_total = n_steps // every
    done = start_chunk * per
    recs = list(records or [])
    n_realloc = n_reruns = 0
    reorder = ro.uses_reorder(spec)
    while done < n_rec_total:
        n_rec = min(per, n_rec_total - done)
        # in cell order through the chunk (jaxdem.engine.reorder), one order per copy
        start, perm = ro.to_cell_order(spec, params_b, st_b, batched=True) if reorder else (st_b, None)
        chunk_spec = spec
        while True:
            new, out = fn(chunk_spec, params_b, start, n_rec, every)
            seen = local(new) if multi else new  # the whole batch, on this host
            if chunk_spec is spec and rn.cadence_broken(spec, seen):
                chunk_spec = spec.replace(check_every=1)  # as in run.simulate: this chunk again, checking every step
                n_reruns += 1
                continue
            if batch_overflowed(seen):
                extra_capacity = rn.grow_extra(extra_capacity)
                if multi:
                    start_host = reallocate_batch(spec, start_host, extra_capacity, params_host)
                    start = shard(start_host, B)
                    if reorder:  # the host copy is in the grains' own order
                        start = ro.to_cell_order(spec, params_b, start, batched=True)[0]
                else:
                    start = shard(reallocate_batch(spec, start, extra_capacity, params_b), B)
                n_realloc += 1
                continue
            break
        codes = np.asarray(seen.guard.code)
        if np.any(codes != ERR_NONE):
            b = int(np.argmax(codes != ERR_NONE))
            one = jax.tree_util.tree_map(lambda x: x[b], seen)
            if reorder:  # name the grain as the caller knows it
                one = replace(one, guard=ro.guard_back(one.guard, np.asarray(perm)[b]))
            msg, code, step, p, val = rn.guard_error(spec, one, float(np.asarray((params_host if multi else params_b).dt)[b]))
            raise rn.SimulationError(f"batch copy {b}: {msg}", state=start_host if multi else (st_b if reorder else start),
                                     records=recs, code=code, step=step, particle=p, value=val)
        st_b = ro.back(spec, params_b, new, perm, batched=True) if reorder else new
        if reorder:
            seen = local(st_b) if multi else st_b
        if multi:
            start_host = seen
        recs.append(to_host(out) if multi else {k: np.asarray(v) for k, v in out.items()})
        done += n_rec
        if on_checkpoint is not None:
            on_checkpoint(seen, recs, done // per if done < n_rec_total else -(-done // per), extra_capacity)
        if callback is not None:
            callback(done * every)
    return st_b, recs, {"reallocations": n_realloc, "extra_capacity": extra_capacity, "cadence_reruns": n_reruns,
                        "check_every": spec.check_every}
