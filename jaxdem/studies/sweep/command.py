"""``jaxdem sweep FILE``: run a sweep file's grid group by group (:func:`run_sweep`).

Points are grouped by their static scene spec; each group runs as one vmapped batch
(:mod:`jaxdem.studies.sweep.batch`).  The batch's state and records are checkpointed after
every chunk (:mod:`jaxdem.output.checkpoint`, ``DIR/checkpoint.npz``, with a readable copy of
its metadata in ``DIR/checkpoint.json``); ``--resume`` carries on from there and gives
the same numbers as a run that was never stopped.  Only process 0 writes files.

Over several processes or hosts (``JAXDEM_DISTRIBUTED=1``, :mod:`jaxdem.studies.sweep.distributed`)
every process runs the same command; each group's batch is sharded over the devices of
all of them, and process 0 writes the outputs and checkpoints.  ``--resume`` then needs
the output directory on a file system that every process reads.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from jaxdem.scene.build import mixture
from jaxdem.studies.sorter import known_slack, remember_slack
from jaxdem.studies.sweep.batch import multi_process, prepare_batch, run_batch, shard, stack_trees
from jaxdem.studies.sweep.distributed import initialize as _init_distributed
from jaxdem.studies.sweep.outputs import point_result, rows_of, write_outputs, write_rows
from jaxdem.studies.sweep.points import SweepError, checked_points


def _selected(cfg, points_subset):
    """(base, axes, indices, points, configs) of the grid points to run."""
    base, axes, all_points, all_cfgs = checked_points(cfg)
    if points_subset is None:
        sel = list(range(len(all_points)))
    else:
        sel = [int(i) for i in points_subset]
        if not sel or min(sel) < 0 or max(sel) >= len(all_points) or len(set(sel)) != len(sel):
            raise SweepError(f"points_subset must be distinct grid indices in 0..{len(all_points) - 1}, got {sel}")
    return base, axes, sel, [all_points[i] for i in sel], [all_cfgs[i] for i in sel]


def _steps(cfg):
    """(record interval, total steps, chunk length) in steps, shared by every point."""
    sc, ru = cfg["scene"], cfg["run"]
    dt = sc["dt"]
    every = max(1, int(round(ru["record_interval"] / dt)))
    n_steps = int(round(sc["duration"] / dt)) // every * every
    chunk = max(every, int(round(ru["chunk_time"] / dt)) // every * every)
    return every, n_steps, chunk


def _group_batch(spec, idxs, cfgs, built, ndev):
    """The group's points poured and stacked into one batch, padded to a multiple of the
    device count by repeating the last point: (params_b, st_b, padded batch size)."""
    from jaxdem.scene.build import channel_state
    from jaxdem.scene.pour import start

    states, plist = [], []
    for i in idxs:
        c = cfgs[i]
        _, p, ch, N, _ = built[i]
        states.append(channel_state(c, spec, **start(c, spec, p, ch, N, log=lambda *a: None), seed=int(c["scene"]["seed"])))
        plist.append(p)
    pad = -(-len(idxs) // ndev) * ndev - len(idxs)
    states += [states[-1]] * pad
    plist += [plist[-1]] * pad
    if multi_process():  # prepared on the whole batch here; run_batch shards it over all processes
        return stack_trees(plist), stack_trees(states), len(plist)
    return shard(stack_trees(plist), len(plist)), stack_trees(states), len(plist)


def run_sweep(cfg: dict, out_dir, resume=False, progress=True, log=print, points_subset=None, one_by_one=False,
              write=True):
    """Run a sweep file; writes sweep.csv, sweep.json, figures; returns the rows.

    ``points_subset``: run only these grid points (indices into :func:`grid`), as one
    worker of :func:`run_workers` does.  ``one_by_one``: every point runs alone (a batch
    of one) instead of vmapped with the others of its group; a point's numbers then do
    not depend on which other points run.  ``write=False``: write only ``rows.json``
    (the rows, their grid indices and the group records), not the tables and figures.
    One by one, each point starts with the list slack (:func:`jaxdem.engine.run.grow_extra`)
    that earlier points of this process grew to, or that the last run of this sweep ended
    with (:func:`jaxdem.studies.sorter.known_slack`), so that they share one compiled chunk;
    slack adds only padding slots, so it changes shapes, not numbers (tested).
    ``progress``: one bar on stderr over the steps of all groups (quiet off a terminal)."""
    import jax

    from jaxdem.output import checkpoint
    from jaxdem.output.progress import Progress
    from jaxdem.scene.build import build

    _init_distributed()  # JAXDEM_DISTRIBUTED=1: jax.distributed from the environment (jaxdem.studies.sweep.distributed)
    base, axes, sel, points, cfgs = _selected(cfg, points_subset)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    ckpt_path = out / "checkpoint.npz"
    writer = jax.process_index() == 0
    progress = progress and writer
    built = [build(c) for c in cfgs]
    groups = {}
    for i, b in enumerate(built):
        groups.setdefault((b[0], i) if one_by_one else b[0], []).append(i)
    ru = cfgs[0]["run"]
    every, n_steps, chunk = _steps(cfgs[0])
    ndev = len(jax.devices())
    fp = {"points": points, "base": base, "ndev_independent": True}
    if points_subset is not None or one_by_one:
        fp.update(subset=sel, one_by_one=bool(one_by_one))
    fingerprint = json.dumps(fp, sort_keys=True, default=str)
    done_groups, saved, steps_done = {}, None, 0
    if resume and not ckpt_path.exists() and points_subset is None:  # (a worker that had not started has none)
        raise SweepError(f"--resume: no checkpoint in {out}/ (checkpoint.npz; a sweep writes it after every chunk and "
                         "removes it when it completes); drop --resume to start afresh")
    if resume and ckpt_path.exists():
        try:
            saved = checkpoint.read_meta(ckpt_path)
        except checkpoint.CheckpointError as err:
            raise SweepError(f"--resume: {err}") from None
        if saved.get("fingerprint") != fingerprint:
            raise SweepError(f"--resume: {out} holds a checkpoint of a different sweep; use another --out or drop --resume")
        done_groups = {int(k): v for k, v in saved["done_groups"].items()}
        steps_done = saved["group"] * n_steps + min(n_steps, saved["chunk"] * chunk)
        log(f"resume: {len(done_groups)} group(s) done, group {saved['group']} at chunk {saved['chunk']}")
    if multi_process():  # every process must carry on from the same place (a collective)
        from jax.experimental import multihost_utils

        where = np.array([-1, -1] if saved is None else [saved["group"], saved["chunk"]])
        try:
            multihost_utils.assert_equal(where, "resume point")
        except AssertionError:
            raise SweepError(f"--resume: the processes found different checkpoints in {out}; give every process "
                             "the same --out, on a file system they all read") from None
    # one by one, the points start with the slack an earlier run of this sweep ended with
    # (JAXDEM_CACHE_DIR), so that they share one shape from the first point on
    slack = max([known_slack(cfg) if one_by_one else 0] + [int(g["info"].get("extra_capacity", 0))
                                                           for g in done_groups.values()])
    t0 = time.time()
    results = [None] * len(points)
    group_info = []
    with Progress(n_steps * len(groups), unit="steps", desc="sweep", enabled=progress, initial=steps_done) as bar:
        for gi, (key, idxs) in enumerate(groups.items()):
            spec = key[0] if one_by_one else key
            if gi in done_groups:
                for i, r in zip(idxs, done_groups[gi]["results"]):
                    results[i] = r
                group_info.append(done_groups[gi]["info"])
                continue
            params_b, st_b, Bp = _group_batch(spec, idxs, cfgs, built, ndev)
            # one by one, a point starts with the list slack an earlier point of this process
            # grew to: the points then share one set of shapes, one compiled chunk
            start_chunk, recs, extra = 0, [], (slack if one_by_one else 0)
            if saved is not None and saved["group"] == gi:
                extra = int(saved["extra_capacity"])
                template = prepare_batch(spec, params_b, st_b, extra)
                st_b, recs, _ = checkpoint.load(ckpt_path, template, fingerprint=fingerprint)
                start_chunk = int(saved["chunk"])
            else:
                st_b = prepare_batch(spec, params_b, st_b, extra)
            if not multi_process():  # (over several processes run_batch shards both)
                st_b = shard(st_b, Bp)

            def ckpt(state, rec_list, chunk_i, extra_capacity, gi=gi):
                if writer:  # state, records and progress replaced together, atomically
                    checkpoint.save(ckpt_path, state, rec_list, {
                        "fingerprint": fingerprint, "group": gi, "chunk": chunk_i, "n_chunks_rec": len(rec_list),
                        "extra_capacity": extra_capacity, "done_groups": done_groups})

            tg = time.time()
            st_b, recs, info = run_batch(spec, params_b, st_b, n_steps, every, chunk, start_chunk=start_chunk,
                                         callback=lambda d, base=gi * n_steps: bar.update(base + d),
                                         records=recs, extra_capacity=extra, prepared=True, on_checkpoint=ckpt)
            wall = time.time() - tg
            t = np.concatenate([r["t"] for r in recs])  # (T, Bp)
            f = np.concatenate([r["flow"] for r in recs])  # (T, Bp, 3)
            fs = np.concatenate([r["flow_species"] for r in recs]) if "flow_species" in recs[0] else None  # (T, Bp, S, 3)
            res_g = [point_result(spec, t[:, j], f[:, j], ru, nu=built[i][4],
                                  flow_species=None if fs is None else fs[:, j], species=mixture(cfgs[i]),
                                  counts=cfgs[i]["channel"].get("N_species")) for j, i in enumerate(idxs)]
            for i, r in zip(idxs, res_g):
                results[i] = r
            ran = n_steps - min(n_steps, start_chunk * chunk)  # a resumed group ran only the rest here
            ginfo = {"n": spec.n, "points": len(idxs), "batch": Bp, "wall_time_s": wall, "steps": n_steps,
                     "particle_steps_per_s": spec.n * len(idxs) * ran / wall if wall > 0 and ran > 0 else None,
                     **({"resumed_at_step": n_steps - ran} if ran < n_steps else {}), **info}
            group_info.append(ginfo)
            slack = max(slack, int(info["extra_capacity"]))
            done_groups[gi] = {"results": res_g, "info": ginfo}
            saved = None
    rows = rows_of(points, results)
    if one_by_one and points_subset is None:  # (run_workers keeps its workers' slack)
        remember_slack(cfg, slack)
    if writer and not write:
        write_rows(out, {"fingerprint": fingerprint, "indices": sel, "rows": rows, "groups": group_info,
                         "wall_time_s": time.time() - t0})
    elif writer:
        write_outputs(out, rows, axes, base, group_info, time.time() - t0)
    if writer:
        checkpoint.remove(ckpt_path)
    return rows
