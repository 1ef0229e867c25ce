"""Whole parameter studies as one vectorised computation: ``jaxdem sweep``.

A sweep file is a channel scene file (see :mod:`jaxdem.sorter`) plus a ``[sweep]``
section naming axes and their values, e.g.::

    [sweep]
    frequency_hz = [1, 2, 3, 4, 5, 6, 7, 8, 9, 10]
    A = [1.0, 2.0]
    seed = [0, 1]

The grid is the Cartesian product.  Points are grouped by their static scene spec:
axes that only change parameter values (frequency, amplitude, incline, mu, seed, ...)
share one group and run as ONE jitted, vmapped computation along a leading batch axis;
axes that change static shapes (N changes the capacity, the taper phi changes the exit
plane, the domain and the insertion block) make separate groups, one compilation each.
We chose grouping over padding: a padded slot would look like a waiting grain to the
exits, and N and phi sweeps are short lists, so a handful of compilations is cheaper
than the padded work.

Within a group:

* one neighbour-rebuild decision and one insertion decision for the whole batch (under
  vmap a per-copy ``lax.cond`` is a select that does the work for every copy every step);
* all copies share one neighbour capacity; an overflow in any copy reallocates all and
  reruns the chunk from its saved start;
* the batch axis is sharded over all visible devices with ``jax.sharding`` (padded to a
  multiple of the device count by repeating the last point; results do not depend on the
  device count);
* the state and the records are checkpointed after every chunk; ``--resume`` carries on
  and gives the same numbers as a run that was never stopped.

On a CPU, ``--workers K`` (:func:`run_workers`) runs the grid as K processes on this
host, one core each, every point alone: below a few thousand grains that beats the
vmapped batch (2.9x for an 8-point N = 250 sweep on 2 cores), and a point's numbers do
not depend on K.

Across hosts: start the same command on every host after ``jax.distributed.initialize()``
(set ``JAXDEM_DISTRIBUTED=1``; coordinator address, process count and id come from the
usual ``JAX_COORDINATOR_ADDRESS`` / cluster environment); ``jax.devices()`` then lists
every host's devices and the batch is sharded across all of them.  Only process 0
writes outputs.
"""

from __future__ import annotations

import copy
import csv
import dataclasses
import functools
import itertools
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

AXES = {
    "frequency_hz": "channel", "nu": "channel", "A": "channel", "theta_deg": "channel", "phi_deg": "channel",
    "N": "channel", "eta": "channel", "U": "channel", "L": "channel", "H": "channel",
    "mu": "contact", "gamma_n": "contact", "gamma_t": "contact", "hertz_k": "contact", "k_t": "contact",
    "seed": "scene",
}
ALTERNATIVES = {"frequency_hz": "nu", "nu": "frequency_hz", "N": "eta", "eta": "N"}


class SweepError(ValueError):
    pass


# ----------------------------------------------------------------------------------
# the grid
# ----------------------------------------------------------------------------------


def split_config(cfg: dict):
    """(base channel config, axes dict) from a parsed sweep file."""
    import difflib

    if "sweep" not in cfg:
        raise SweepError("a sweep file needs a [sweep] section naming axes, e.g. frequency_hz = [1, 2, 5]")
    axes = dict(cfg["sweep"])
    for k, v in axes.items():
        if k not in AXES:
            close = difflib.get_close_matches(k, AXES, n=1)
            hint = f"; did you mean sweep.{close[0]}?" if close else ""
            raise SweepError(f"unknown sweep axis sweep.{k}{hint} (axes: {sorted(AXES)})")
        if not isinstance(v, list) or not v:
            raise SweepError(f"sweep.{k} must be a non-empty list of values, got {v!r}")
    for a, b in ALTERNATIVES.items():
        if a in axes and b in axes:
            raise SweepError(f"sweep.{a} and sweep.{b} are alternatives; sweep one of them")
    base = {k: v for k, v in cfg.items() if k != "sweep"}
    return base, axes


def grid(axes: dict):
    """The Cartesian product of the axes, as a list of {axis: value} (first axis slowest)."""
    names = list(axes)
    return [dict(zip(names, vals)) for vals in itertools.product(*(axes[n] for n in names))]


def point_config(base: dict, point: dict) -> dict:
    """The channel scene config of one grid point (unresolved)."""
    cfg = copy.deepcopy(base)
    for k, v in point.items():
        sec = cfg.setdefault(AXES[k], {})
        sec[k] = v
        alt = ALTERNATIVES.get(k)
        if alt:
            sec.pop(alt, None)
    return cfg


# ----------------------------------------------------------------------------------
# batched execution
# ----------------------------------------------------------------------------------


def _stack(trees):
    import jax
    import jax.numpy as jnp

    return jax.tree_util.tree_map(lambda *x: jnp.stack(x), *trees)


def batch_overflowed(st_b) -> bool:
    """Host side: did any copy overflow its neighbour list, half list or wall lists?"""
    from . import neighbors as nb
    from . import step as stp

    if st_b.nbrs is None:
        return False
    return (bool(np.any(np.asarray(st_b.nbrs.did_buffer_overflow) != 0)) or nb.overflowed_pairs(st_b.pairs)
            or stp.overflowed_walls(st_b.wall_lists))


def allocate_batch(spec, st_b, extra_capacity=0, params_b=None):
    """One neighbour list, half list and (with ``params_b``) set of wall lists per copy,
    all with shared capacities (host side).

    Allocates each copy, takes the largest neighbour, cell, pair and wall capacities, and
    rebuilds every copy with them (so the static fields agree and the lists stack).
    Returns (nbrs_b, pairs_b, wall_lists_b)."""
    import jax

    from . import neighbors as nb
    from . import step as stp
    from .run import grow_extra

    lay = stp.layout(spec)
    pos = np.asarray(st_b.pos)
    act = np.asarray(st_b.active)
    while True:
        lists = [nb.allocate(lay, pos[b], act[b], extra_capacity) for b in range(pos.shape[0])]
        k = int(np.argmax([l.max_occupancy for l in lists]))
        cap = max(l.cell_list_capacity or 0 for l in lists)
        tmpl = lists[k]
        if tmpl.cell_list_capacity is not None:
            tmpl = dataclasses.replace(tmpl, cell_list_capacity=cap)
        # jitted (one compile each, not one per op)
        nbrs_b = jax.jit(jax.vmap(lambda p, a, t: nb.rebuild(lay, p, a, t), in_axes=(0, 0, None)))(
            st_b.pos, st_b.active, tmpl)
        n_pairs = int(np.max(np.asarray(jax.jit(jax.vmap(nb.count_pairs))(nbrs_b.idx))))
        C = nb.pair_capacity(n_pairs, spec.capacity_multiplier, extra_capacity, spec.n)
        pairs_b = jax.jit(jax.vmap(lambda idx, r, m: stp.with_static(nb.pairs_from_dense(idx, C), r, m)))(
            nbrs_b.idx, st_b.radius, st_b.mass)
        if not bool(np.any(np.asarray(nbrs_b.did_buffer_overflow) != 0)):
            return nbrs_b, pairs_b, _wall_lists_batch(spec, st_b, extra_capacity, params_b)
        extra_capacity = grow_extra(extra_capacity)


def _wall_lists_batch(spec, st_b, extra_capacity, params_b):
    import jax

    from . import step as stp

    if params_b is None or not spec.walls or not stp.uses_cell_list(spec):
        return None
    B = st_b.pos.shape[0]
    one = lambda tree, b: jax.tree_util.tree_map(lambda x: x[b], tree)  # noqa: E731
    counts = [stp.wall_counts(spec, one(params_b, b), st_b.pos[b], st_b.radius[b], st_b.active[b]) for b in range(B)]
    most = [None if counts[0][k] is None else max(c[k] for c in counts) for k in range(len(spec.walls))]
    tmpl = stp.allocate_wall_lists(spec, one(params_b, 0), st_b.pos[0], st_b.radius[0], st_b.active[0],
                                   extra_capacity, counts=most)
    return jax.vmap(lambda p, x, r, a: stp._build_wall_lists(spec, p, x, r, a, tmpl))(
        params_b, st_b.pos, st_b.radius, st_b.active)


def _with_lists(spec, st_b, extra_capacity, params_b=None):
    """st_b with new shared lists; the springs follow their pairs to the new slots."""
    import jax

    from . import neighbors as nb
    from .state import replace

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

    from . import step as stp
    from .state import replace

    if stp.uses_cell_list(spec):
        st_b = _with_lists(spec, st_b, extra_capacity, params_b)
    if spec.history and spec.has_pairs:
        C = stp.pair_list(spec, jax.tree_util.tree_map(lambda x: x[0], st_b)).i.shape[0]
        B = st_b.pos.shape[0]
        if st_b.history is None or st_b.history.shape != (B, C, 3):
            st_b = replace(st_b, history=jnp.zeros((B, C, 3), st_b.pos.dtype))
    return jax.vmap(lambda p, s: stp._init_forces(spec, p, s))(params_b, st_b)


def _observe_b(st_b):
    import jax.numpy as jnp

    f = st_b.flow
    na = jnp.sum(st_b.active, axis=1, dtype=jnp.int32)
    vx = jnp.sum(jnp.where(st_b.active, st_b.vel[..., 0], 0.0), axis=1) / jnp.maximum(na, 1)
    return {"t": st_b.t, "flow": jnp.stack([f.up, f.down, f.inserted], axis=1), "n_active": na, "mean_vx": vx}


TRACE_COUNT = {"batch_chunk": 0}


@functools.lru_cache(maxsize=None)
def _batch_chunk_fn():
    import jax
    from jax import lax

    from . import step as stp

    @functools.partial(jax.jit, static_argnums=(0, 3, 4))
    def run_batch_chunk(spec, params_b, st_b, n_rec, every):
        TRACE_COUNT["batch_chunk"] += 1
        body = jax.checkpoint(lambda s, _: (stp.batched_step(spec, params_b, s), None))

        def outer(s, _):
            s = lax.scan(body, s, None, length=every)[0]
            return s, _observe_b(s)

        return lax.scan(outer, st_b, None, length=n_rec)

    return run_batch_chunk


def shard(tree, n_batch):
    """Spread the leading batch axis over all devices (a no-op on one device)."""
    import jax
    from jax.sharding import Mesh, NamedSharding, PartitionSpec as P

    devs = jax.devices()
    if len(devs) == 1:
        return tree
    mesh = Mesh(np.array(devs), ("batch",))
    sh = NamedSharding(mesh, P("batch"))
    return jax.device_put(tree, sh)


def run_batch(spec, params_b, st_b, n_steps, every, chunk_steps, callback=None, start_chunk=0, records=None,
              extra_capacity=0, prepared=False, on_checkpoint=None):
    """Run a batch of copies in checked chunks; returns (state, records, info).

    ``callback(done_steps)`` after each chunk; ``on_checkpoint(state, records, chunk,
    extra_capacity)`` after each chunk too (to save a checkpoint)."""
    from . import run as rn
    from .state import ERR_NONE

    fn = _batch_chunk_fn()
    B = st_b.pos.shape[0]
    if not prepared:
        st_b = prepare_batch(spec, params_b, st_b, extra_capacity)
    per = max(1, chunk_steps // every)
    n_rec_total = n_steps // every
    done = start_chunk * per
    recs = list(records or [])
    n_realloc = 0
    while done < n_rec_total:
        n_rec = min(per, n_rec_total - done)
        start = st_b
        while True:
            new, out = fn(spec, params_b, start, n_rec, every)
            if batch_overflowed(new):
                extra_capacity = rn.grow_extra(extra_capacity)
                start = shard(reallocate_batch(spec, start, extra_capacity, params_b), B)
                n_realloc += 1
                continue
            break
        codes = np.asarray(new.guard.code)
        if np.any(codes != ERR_NONE):
            b = int(np.argmax(codes != ERR_NONE))
            one = __import__("jax").tree_util.tree_map(lambda x: x[b], new)
            msg, *_ = rn._guard_error(spec, one, float(np.asarray(params_b.dt)[b]))
            raise rn.SimulationError(f"batch copy {b}: {msg}", state=start, records=recs)
        st_b = new
        recs.append({k: np.asarray(v) for k, v in out.items()})
        done += n_rec
        if on_checkpoint is not None:
            on_checkpoint(st_b, recs, done // per if done < n_rec_total else -(-done // per), extra_capacity)
        if callback is not None:
            callback(done * every)
    return st_b, recs, {"reallocations": n_realloc, "extra_capacity": extra_capacity}


# ----------------------------------------------------------------------------------
# checkpoints
# ----------------------------------------------------------------------------------


def _state_arrays(st_b):
    """Every array of a batched State, the neighbour list's included, by name."""
    import jax

    out = {}
    nbrs = st_b.nbrs
    flat, _ = jax.tree_util.tree_flatten_with_path(dataclasses.replace(st_b, nbrs=None))
    for path, leaf in flat:
        out["s" + jax.tree_util.keystr(path)] = np.asarray(leaf)
    if nbrs is not None:
        out["nbrs.idx"] = np.asarray(nbrs.idx)
        out["nbrs.reference_position"] = np.asarray(nbrs.reference_position)
        out["nbrs.error"] = np.asarray(nbrs.error.code)
        out["nbrs.cell_list_capacity"] = np.asarray(-1 if nbrs.cell_list_capacity is None else nbrs.cell_list_capacity)
    return out


def _restore_state(template_b, arrays):
    """Put checkpointed arrays back into a batched State built like the original."""
    import jax
    import jax.numpy as jnp

    nbrs = template_b.nbrs
    base = dataclasses.replace(template_b, nbrs=None)
    flat, treedef = jax.tree_util.tree_flatten_with_path(base)
    leaves = [jnp.asarray(arrays["s" + jax.tree_util.keystr(p)]) for p, _ in flat]
    st = jax.tree_util.tree_unflatten(treedef, leaves)
    if nbrs is not None:
        idx = jnp.asarray(arrays["nbrs.idx"])
        cap = int(arrays["nbrs.cell_list_capacity"])
        nbrs = dataclasses.replace(
            nbrs, idx=idx, reference_position=jnp.asarray(arrays["nbrs.reference_position"]),
            error=dataclasses.replace(nbrs.error, code=jnp.asarray(arrays["nbrs.error"])),
            max_occupancy=int(idx.shape[-1]), cell_list_capacity=None if cap < 0 else cap,
        )
    return dataclasses.replace(st, nbrs=nbrs)


def _save_npz(path, **arrays):
    tmp = Path(str(path) + ".tmp.npz")
    np.savez(tmp, **arrays)
    os.replace(tmp, path)


# ----------------------------------------------------------------------------------
# the command
# ----------------------------------------------------------------------------------


def _checked_points(cfg):
    """(base, axes, grid points, their resolved configs) of a sweep file, checked."""
    from . import sorter

    base, axes = split_config(cfg)
    if "dt" in axes:
        raise SweepError("sweep.dt is not supported (it changes the step count); run one sweep per dt")
    points = grid(axes)
    cfgs = [sorter.resolve(point_config(base, p)) for p in points]
    sc, ru = cfgs[0]["scene"], cfgs[0]["run"]
    for c in cfgs:
        if c["scene"]["dt"] != sc["dt"] or c["scene"]["duration"] != sc["duration"] or c["run"] != ru:
            raise SweepError("every grid point must share scene.dt, scene.duration and [run]")
    return base, axes, points, cfgs


def run_sweep(cfg: dict, out_dir, resume=False, progress=True, log=print, points_subset=None, one_by_one=False,
              write=True):
    """Run a sweep file; writes sweep.csv, sweep.json, figures; returns the rows.

    ``points_subset``: run only these grid points (indices into :func:`grid`), as one
    worker of :func:`run_workers` does.  ``one_by_one``: every point runs alone (a batch
    of one) instead of vmapped with the others of its group; a point's numbers then do
    not depend on which other points run.  ``write=False``: write only ``rows.json``
    (the rows, their grid indices and the group records), not the tables and figures.
    One by one, each point starts with the list slack (:func:`jaxdem.run.grow_extra`)
    that earlier points of this process grew to, so that they share one compiled chunk;
    slack adds only padding slots, so it changes shapes, not numbers (tested)."""
    import jax

    import jaxdem as jd
    from . import observe
    from . import sorter
    from .sorter import _jsonable

    if os.environ.get("JAXDEM_DISTRIBUTED") == "1":  # pragma: no cover - needs a cluster
        jax.distributed.initialize()
    base, axes, all_points, all_cfgs = _checked_points(cfg)
    if points_subset is None:
        sel = list(range(len(all_points)))
    else:
        sel = [int(i) for i in points_subset]
        if not sel or min(sel) < 0 or max(sel) >= len(all_points) or len(set(sel)) != len(sel):
            raise SweepError(f"points_subset must be distinct grid indices in 0..{len(all_points) - 1}, got {sel}")
    points = [all_points[i] for i in sel]
    cfgs = [all_cfgs[i] for i in sel]
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    ckpt_path = out / "checkpoint.npz"
    meta_path = out / "checkpoint.json"
    built = [sorter.build(c) for c in cfgs]
    groups = {}
    for i, b in enumerate(built):
        groups.setdefault((b[0], i) if one_by_one else b[0], []).append(i)
    sc, ru = cfgs[0]["scene"], cfgs[0]["run"]
    dt = sc["dt"]
    every = max(1, int(round(ru["record_interval"] / dt)))
    n_steps = int(round(sc["duration"] / dt)) // every * every
    chunk = max(every, int(round(ru["chunk_time"] / dt)) // every * every)
    ndev = len(jax.devices())
    fp = {"points": points, "base": base, "ndev_independent": True}
    if points_subset is not None or one_by_one:
        fp.update(subset=sel, one_by_one=bool(one_by_one))
    fingerprint = json.dumps(fp, sort_keys=True, default=str)
    done_groups, saved = {}, None
    if resume and ckpt_path.exists():
        meta = json.loads(str(np.load(ckpt_path)["meta"]))
        if meta["fingerprint"] != fingerprint:
            raise SweepError(f"--resume: {out} holds a checkpoint of a different sweep; use another --out or drop --resume")
        done_groups = {int(k): v for k, v in meta["done_groups"].items()}
        saved = meta
        log(f"resume: {len(done_groups)} group(s) done, group {meta['group']} at chunk {meta['chunk']}")
    total_steps = n_steps * len(groups)
    slack = max([0] + [int(g["info"].get("extra_capacity", 0)) for g in done_groups.values()])
    t0 = time.time()
    results = [None] * len(points)
    group_info = []
    for gi, (key, idxs) in enumerate(groups.items()):
        spec = key[0] if one_by_one else key
        if gi in done_groups:
            for i, r in zip(idxs, done_groups[gi]["results"]):
                results[i] = r
            group_info.append(done_groups[gi]["info"])
            continue
        states, plist = [], []
        for i in idxs:
            c = cfgs[i]
            _, p, ch, N, nu = built[i]
            pos, vel, om = sorter.pour(c, spec, p, ch, N, log=lambda *a: None)
            states.append(jd.make_state(spec, pos=pos, vel=vel, omega=om, seed=int(c["scene"]["seed"])))
            plist.append(p)
        B = len(idxs)
        Bp = -(-B // ndev) * ndev
        states += [states[-1]] * (Bp - B)
        plist += [plist[-1]] * (Bp - B)
        params_b = shard(_stack(plist), Bp)
        st_b = _stack(states)
        # one by one, a point starts with the list slack an earlier point of this process
        # grew to: the points then share one set of shapes, one compiled chunk
        start_chunk, recs, extra = 0, [], (slack if one_by_one else 0)
        if saved is not None and saved["group"] == gi:
            arrays = dict(np.load(ckpt_path))
            extra = int(saved["extra_capacity"])
            st_b = prepare_batch(spec, params_b, st_b, extra)
            st_b = _restore_state(st_b, arrays)
            start_chunk = int(saved["chunk"])
            lens = arrays["rec_len"]
            recs = [{k[4:]: arrays[k][j][: lens[j]] for k in arrays if k.startswith("rec.")} for j in range(len(lens))]
            arrays.pop("meta", None)
        else:
            st_b = prepare_batch(spec, params_b, st_b, extra)
        st_b = shard(st_b, Bp)
        tg = time.time()
        base_done = gi * n_steps

        def cb(done_steps, base_done=base_done):
            if progress:
                from .sorter import _progress

                _progress(base_done + done_steps, total_steps, t0)

        def ckpt(state, rec_list, chunk_i, extra_capacity, gi=gi):
            if jax.process_index() != 0:
                return
            arrays = _state_arrays(state)
            # records: pad chunks to the same length so they stack
            L = max(len(r["t"]) for r in rec_list)
            for k in rec_list[0]:
                arrays["rec." + k] = np.stack([np.concatenate([r[k], np.repeat(r[k][-1:], L - len(r[k]), 0)]) for r in rec_list])
            arrays["rec_len"] = np.array([len(r["t"]) for r in rec_list])
            meta = json.dumps({"fingerprint": fingerprint, "group": gi, "chunk": chunk_i, "n_chunks_rec": len(rec_list),
                               "extra_capacity": extra_capacity, "done_groups": done_groups}, default=_jsonable)
            arrays["meta"] = np.array(meta)  # state, records and progress replaced together, atomically
            _save_npz(ckpt_path, **arrays)
            tmp = meta_path.with_suffix(".tmp")
            tmp.write_text(meta)  # a copy for people to read
            os.replace(tmp, meta_path)

        st_b, recs, info = run_batch(spec, params_b, st_b, n_steps, every, chunk, callback=cb, start_chunk=start_chunk,
                                     records=recs, extra_capacity=extra, prepared=True, on_checkpoint=ckpt)
        wall = time.time() - tg
        t = np.concatenate([r["t"] for r in recs])  # (T, Bp)
        f = np.concatenate([r["flow"] for r in recs])  # (T, Bp, 3)
        res_g = []
        for j, i in enumerate(idxs):
            fr = observe.flow_rates(t[:, j], f[:, j, 0], f[:, j, 1], spec.n, warmup=ru["warmup"], n_blocks=ru["n_blocks"])
            fr = {k: (float(v) if isinstance(v, (np.floating, float)) else v) for k, v in fr.items()}
            fr.update(counts_up=int(f[-1, j, 0]), counts_down=int(f[-1, j, 1]), simulated_time=float(t[-1, j]))
            results[i] = fr
            res_g.append(fr)
        ginfo = {"n": spec.n, "points": len(idxs), "batch": Bp, "wall_time_s": wall, "steps": n_steps,
                 "particle_steps_per_s": spec.n * len(idxs) * n_steps / wall if wall > 0 else None, **info}
        group_info.append(ginfo)
        slack = max(slack, int(info["extra_capacity"]))
        done_groups[gi] = {"results": res_g, "info": ginfo}
        saved = None
    if progress:
        sys.stderr.write("\n")
    rows = []
    for p, r in zip(points, results):
        rows.append({**p, **{k: r[k] for k in ("R_up", "R_up_err", "R_down", "R_down_err", "R_net", "R_net_err",
                                              "n_up", "n_down", "counts_up", "counts_down", "simulated_time")}})
    if jax.process_index() == 0 and not write:
        done = {"fingerprint": fingerprint, "indices": sel, "rows": rows, "groups": group_info,
                "wall_time_s": time.time() - t0}
        tmp = out / "rows.json.tmp"
        tmp.write_text(json.dumps(done, default=_jsonable))
        os.replace(tmp, out / "rows.json")
    elif jax.process_index() == 0:
        _write_outputs(out, rows, axes, base, group_info, time.time() - t0)
    if jax.process_index() == 0:
        for pth in (ckpt_path, meta_path):
            if pth.exists():
                pth.unlink()
    return rows


#: How run_workers starts a worker (the job file's path is appended).
WORKER_CMD = (sys.executable, "-m", "jaxdem._sweep_worker")


class WorkerError(RuntimeError):
    """A worker of :func:`run_workers` failed; ``returncode`` is the command's exit code
    (2 invalid input, 1 a simulation stopped, 130 interrupted)."""

    def __init__(self, msg, returncode=1):
        super().__init__(msg)
        self.returncode = returncode


def _worker_progress(wdir, split, n_points, t0):
    done = 0
    for k, idx in enumerate(split):
        d = wdir / f"w{k}"
        if (d / "rows.json").exists():
            done += len(idx)
            continue
        try:
            done += len(json.loads((d / "checkpoint.json").read_text())["done_groups"])
        except (OSError, ValueError, KeyError):
            pass
    sys.stderr.write(f"\rsweep: {done}/{n_points} points done on {len(split)} workers, {time.time() - t0:5.0f} s ")
    sys.stderr.flush()


def run_workers(cfg: dict, out_dir, workers: int, resume=False, progress=True, log=print):
    """The grid split over ``workers`` processes on this host, each pinned to one CPU core
    (``jaxdem sweep --workers K``); writes the same sweep.csv, sweep.json and figures as
    :func:`run_sweep` and returns the rows.

    Every point runs alone (``one_by_one``), so its numbers do not depend on ``workers``
    (they are bit for bit those of ``--workers 1``).  They differ from a vmapped run's by
    round-off grown chaotic: a vmapped batch shares its neighbour-rebuild steps.  On a
    CPU below a few thousand grains this is the fast way to use several cores: one scene
    runs faster on one core than on two, and a vmapped batch is no cheaper per copy than
    one scene (experiments/bench/README.md).  Point k goes to worker k mod K.  Each worker
    keeps its own checkpoint in DIR/workers/w<k>/ (its log is log.txt there); a failed or
    killed worker leaves the others' results, and ``resume`` carries on from them."""
    import shutil
    import signal
    import subprocess

    from .sorter import _jsonable

    if not isinstance(workers, int) or isinstance(workers, bool) or workers < 1:
        raise SweepError(f"--workers must be a whole number >= 1, got {workers!r}")
    if os.environ.get("JAXDEM_DISTRIBUTED") == "1":
        raise SweepError("--workers starts processes on this host and does not combine with JAXDEM_DISTRIBUTED=1; "
                         "drop one of them")
    base, axes, points, _ = _checked_points(cfg)
    K = min(workers, len(points))
    out = Path(out_dir)
    wdir = out / "workers"
    fingerprint = json.dumps({"points": points, "base": base}, sort_keys=True, default=str)
    plan_path = wdir / "plan.json"
    if resume and plan_path.exists():
        plan = json.loads(plan_path.read_text())
        if plan["fingerprint"] != fingerprint:
            raise SweepError(f"--resume: {out} holds a checkpoint of a different sweep; use another --out or drop --resume")
        if plan["workers"] != K:
            raise SweepError(f"--resume: {out} was started with --workers {plan['workers']}; resume with "
                             f"--workers {plan['workers']} (or drop --resume to start again)")
    elif wdir.exists():
        shutil.rmtree(wdir)
    wdir.mkdir(parents=True, exist_ok=True)
    plan_path.write_text(json.dumps({"fingerprint": fingerprint, "workers": K}))
    cores = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None
    core_of = [None if cores is None else cores[k % len(cores)] for k in range(K)]
    split = [list(range(k, len(points), K)) for k in range(K)]
    procs = []
    t0 = time.time()
    for k, idx in enumerate(split):
        d = wdir / f"w{k}"
        d.mkdir(exist_ok=True)
        if resume and (d / "rows.json").exists():
            log(f"resume: worker {k} had finished its {len(idx)} point(s)")
            procs.append(None)
            continue
        job = {"cfg": cfg, "points": idx, "out": str(d), "resume": bool(resume), "core": core_of[k]}
        (d / "job.json").write_text(json.dumps(job, default=_jsonable))
        with open(d / "log.txt", "a") as fh:
            procs.append(subprocess.Popen([*WORKER_CMD, str(d / "job.json")],
                                          stdout=fh, stderr=subprocess.STDOUT))
    try:
        while any(p is not None and p.poll() is None for p in procs):
            if progress:
                _worker_progress(wdir, split, len(points), t0)
            time.sleep(0.5)
    except KeyboardInterrupt:
        for p in procs:
            if p is not None and p.poll() is None:
                p.send_signal(signal.SIGINT)
        for p in procs:
            if p is not None:
                try:
                    p.wait(timeout=60)
                except subprocess.TimeoutExpired:
                    p.kill()
        raise
    if progress:
        _worker_progress(wdir, split, len(points), t0)
        sys.stderr.write("\n")
    failed = [(k, p.returncode) for k, p in enumerate(procs) if p is not None and p.returncode != 0]
    if failed:
        parts = []
        for k, rc in failed:
            tail = (wdir / f"w{k}" / "log.txt").read_text().strip().splitlines()[-12:]
            parts.append(f"worker {k} (points {split[k]}) exited with code {rc}:\n    " + "\n    ".join(tail))
        ok = K - len(failed)
        rcs = {rc for _, rc in failed}
        raise WorkerError("\n".join(parts) + f"\n{ok} of {K} workers finished; their results are kept in {wdir}/ "
                          "(rerun with --resume to carry on)", 2 if rcs == {2} else 130 if rcs == {130} else 1)
    rows = [None] * len(points)
    group_info = []
    for k in range(K):
        done = json.loads((wdir / f"w{k}" / "rows.json").read_text())
        for i, r in zip(done["indices"], done["rows"]):
            rows[i] = r
        group_info += [dict(g, worker=k) for g in done["groups"]]
    wall = time.time() - t0
    p_steps = sum(g["n"] * g["points"] * g["steps"] for g in group_info)
    # the whole command's rate; a resumed run did part of the work before, so it has none
    rate = p_steps / wall if wall > 0 and not resume else None
    _write_outputs(out, rows, axes, base, group_info, wall,
                   extra={"workers": K, "worker_cores": core_of, "one_by_one": True, "particle_steps_per_s": rate})
    return rows


def combined_over_seeds(rows, axes):
    """Rows averaged over the seed axis, with the standard error across seeds."""
    from . import observe

    if "seed" not in axes or len(axes["seed"]) < 2:
        return rows
    keys = [a for a in axes if a != "seed"]
    groups = {}
    for r in rows:
        groups.setdefault(tuple(r[k] for k in keys), []).append(r)
    out = []
    for kv, rs in groups.items():
        c = observe.combine_seeds([dict(r, window=r["simulated_time"]) for r in rs])
        out.append({**dict(zip(keys, kv)), **{k: c[k] for k in ("R_up", "R_up_err", "R_down", "R_down_err", "R_net", "R_net_err")},
                    "n_seeds": c["n_seeds"], "n_up": c["n_up"], "n_down": c["n_down"]})
    return out


def _write_outputs(out, rows, axes, base, group_info, wall, extra=None):
    from .sorter import _jsonable, _versions

    with open(out / "sweep.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    comb = combined_over_seeds(rows, axes)
    if comb is not rows:
        with open(out / "sweep_seeds_combined.csv", "w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=list(comb[0]))
            w.writeheader()
            w.writerows(comb)
    import jax

    meta = {"axes": axes, "base_config": base, "n_points": len(rows), "groups": group_info, "wall_time_s": wall,
            "devices": [str(d) for d in jax.devices()], "versions": _versions(), **(extra or {})}
    (out / "sweep.json").write_text(json.dumps(meta, indent=2, default=_jsonable))
    plot_sweep(comb, axes, out)


def plot_sweep(rows, axes, out, x="frequency_hz"):
    """R_down, R_up and R_net against frequency, one curve per value of the other axes."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if x not in axes:
        x = "nu" if "nu" in axes else next(iter(axes))
    others = [a for a in axes if a not in (x, "seed")]
    curves = {}
    for r in rows:
        curves.setdefault(tuple((k, r[k]) for k in others), []).append(r)
    for q, label in (("R_down", "R_down"), ("R_up", "R_up"), ("R_net", "R_net")):
        fig, ax = plt.subplots(figsize=(5.5, 4))
        for key, rs in curves.items():
            rs = sorted(rs, key=lambda r: r[x])
            ax.errorbar([r[x] for r in rs], [r[q] for r in rs], yerr=[r[q + "_err"] for r in rs], marker="o", ms=3,
                        capsize=2, label=", ".join(f"{k}={v}" for k, v in key) or None)
        if q == "R_net":
            ax.axhline(0, color="0.6", lw=0.8)
        ax.set_xlabel(x.replace("_hz", " (Hz)"))
        ax.set_ylabel(label + " (fraction of N per time unit)")
        if others:
            ax.legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(Path(out) / f"{q}.png", dpi=110)
        plt.close(fig)
