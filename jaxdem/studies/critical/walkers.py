"""Walkers: persistent simulations that a search moves from frequency to frequency.

Each iteration of a search gives every walker one point of a stencil; the walker
re-equilibrates for ``warm`` time units, then measures R̂ and the counted R_net over a
window of whole drive periods (:mod:`.sampling`).  Three ways to run a stencil, one
interface (:class:`Walkers`):

* ``mode="batch"``: every walker a copy of one vmapped batch (:mod:`jaxdem.studies.sweep.batch`:
  one neighbour decision and one insertion decision for the batch; sharded over all
  devices).  The choice on a GPU.
* ``mode="serial"``: the walkers one by one in this process.
* ``mode="workers"``: K processes, each pinned to its own CPU core, holding walkers
  w = k, k + K, ... (:mod:`jaxdem.studies.critical.worker`).  The choice on a CPU: a vmapped batch
  costs no less per copy there than one scene does.
"""

from __future__ import annotations

import numpy as np

from jaxdem.studies.critical.objective import with_values
from jaxdem.studies.critical.sampling import OBSERVABLES, Serial, WalkerScene, snapshot, window_sample

__all__ = ["OBSERVABLES", "WalkerScene", "Walkers", "snapshot", "window_sample"]


class Walkers:
    """n walkers of one scene, run ``mode`` = "serial", "batch" or "workers" (module doc).

    ``restore``: snapshots (one per walker) to carry on from, instead of the pour.
    ``ids``: the walkers' global numbers (their insertion streams), default 0..n-1."""

    def __init__(self, rcfg, n, mode="serial", workers=2, restore=None, log=print, ids=None):
        self.n, self.mode, self.log = int(n), mode, log
        ids = list(range(self.n)) if ids is None else list(ids)
        if mode not in ("serial", "batch", "workers"):
            raise ValueError(f"critical.mode must be 'serial', 'batch' or 'workers', got {mode!r}")
        if mode == "workers":
            from jaxdem.studies.critical.worker import Pool

            self.pool = Pool(rcfg, self.n, int(workers), restore)
            self.scene = WalkerScene(rcfg)
            return
        if mode == "serial":
            self.serial = Serial(rcfg, self.n, restore=restore, log=log, ids=ids)
            self.scene = self.serial.scene
            return
        from jaxdem.studies.sweep.batch import prepare_batch, shard, stack_trees

        sc = self.scene = WalkerScene(rcfg)
        states, self.params = sc.initial(ids, restore, log)
        self.st_b = shard(prepare_batch(sc.spec, stack_trees(self.params), stack_trees(states)), self.n)
        self.extra = 0

    def run(self, points, warm, window):
        """One sample per walker: walker w at ``points[w]`` (a dict of parameter values)."""
        if len(points) != self.n:
            raise ValueError(f"{len(points)} points for {self.n} walkers")
        if self.mode == "workers":
            return self.pool.run(points, warm, window)
        if self.mode == "serial":
            return self.serial.run(points, warm, window)
        return self._run_batch(points, warm, window)

    def _run_batch(self, points, warm, window):
        from jaxdem.studies.sweep.batch import run_batch, shard, stack_trees

        sc = self.scene
        t = np.asarray(self.st_b.t)
        self.params = [with_values(sc.spec, p, v, sc.time_unit_s, t=float(t[w]))
                       for w, (p, v) in enumerate(zip(self.params, points))]
        params_b = shard(stack_trees(self.params), self.n)
        n = sc.chunks(warm + window) * sc.chunk
        self.st_b, recs, info = run_batch(sc.spec, params_b, self.st_b, n, sc.every, sc.chunk, prepared=True,
                                          extra_capacity=self.extra)
        self.extra = info["extra_capacity"]
        rec = {k: np.concatenate([r[k] for r in recs]) for k in sc.observables}
        return [window_sample(sc, {k: v[:, w] for k, v in rec.items()}, p, window, w, warm)
                for w, p in enumerate(points)]

    def snapshots(self):
        """One :func:`snapshot` per walker."""
        import jax

        sc = self.scene
        if self.mode == "workers":
            return self.pool.snapshots()
        if self.mode == "serial":
            return self.serial.snapshots()
        one = lambda b: jax.tree_util.tree_map(lambda x: x[b], self.st_b)  # noqa: E731
        return [snapshot(sc.spec, p, one(b)) for b, p in enumerate(self.params)]

    def close(self):
        if self.mode == "workers":
            self.pool.close()
