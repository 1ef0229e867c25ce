"""Walkers: persistent simulations that a search moves from frequency to frequency.

A walker is one micro-sorter scene that keeps running: each iteration of a search gives
it a parameter point (a frequency), it re-equilibrates for ``warm`` time units, then
measures R̂ (:mod:`jaxdem.critical.objective`) and the counted R_net over a window of
whole drive periods.  Starting each sample from a steady state at a nearby frequency
costs a short re-equilibration instead of the ~100 time units a fresh pour needs
(measured: experiments/critical_estimators.py).  When the frequency changes, the drive's
phase is shifted so that the wall displacement stays continuous.

Three ways to run a stencil (one point per walker), one interface (:class:`Walkers`):

* ``mode="batch"``: every walker a copy of one vmapped batch (:mod:`jaxdem.sweep.batch`:
  one neighbour decision and one insertion decision for the batch; sharded over all
  devices).  The choice on a GPU.
* ``mode="serial"``: the walkers one by one in this process.
* ``mode="workers"``: K processes, each pinned to its own CPU core, holding walkers
  w = k, k + K, ... (:mod:`jaxdem.critical.worker`).  The choice on a CPU: a vmapped batch
  costs no less per copy there than one scene does.
"""

from __future__ import annotations

import math

import numpy as np

from .objective import drive_of, with_values

OBSERVABLES = ("t", "flow", "n_active", "mean_vx")
#: what a snapshot of a walker holds (enough to carry on after a kill)
SNAPSHOT = ("pos", "vel", "omega", "active", "key", "t", "flow", "nu", "phase")


class Scene:
    """A resolved channel config, built: spec, params, geometry and the step schedule."""

    def __init__(self, rcfg, record_interval=0.05):
        from ..sorter.build import build

        self.rcfg = rcfg
        self.spec, self.params, self.channel, self.N, self.nu = build(rcfg)
        self.H = float(self.channel.H)
        self.time_unit_s = float(rcfg["scene"]["time_unit_s"])
        self.dt = float(self.params.dt)
        self.every = max(1, int(round(record_interval / self.dt)))
        self.chunk = max(self.every, int(round(rcfg["run"]["chunk_time"] / self.dt)) // self.every * self.every)

    def chunks(self, tau):
        """Whole chunks covering tau time units (at least one)."""
        return max(1, int(math.ceil(tau / (self.chunk * self.dt) - 1e-9)))

    def start_states(self, ids, log=print):
        """States from the (cached) pour, walker w with its own insertion stream."""
        import jaxdem as jd
        from ..sorter.pour import pour

        pos, vel, om = pour(self.rcfg, self.spec, self.params, self.channel, self.N, log=log)
        seed = int(self.rcfg["scene"]["seed"])
        return [jd.make_state(self.spec, pos=pos, vel=vel, omega=om, seed=seed + 1000 * int(w)) for w in ids]

    def restore_state(self, snap):
        """A state from a :func:`snapshot` (springs start afresh)."""
        import jax.numpy as jnp

        import jaxdem as jd
        from ..state import Flow, replace

        st = jd.make_state(self.spec, pos=snap["pos"], vel=snap["vel"], omega=snap["omega"],
                           active=np.asarray(snap["active"]).astype(bool))
        f = np.asarray(snap["flow"])
        return replace(st, key=jnp.asarray(snap["key"], st.key.dtype), t=jnp.asarray(snap["t"], st.t.dtype),
                       flow=Flow(up=jnp.int32(f[0]), down=jnp.int32(f[1]), inserted=jnp.int32(f[2])))

    def restore_params(self, snap):
        d = drive_of(self.spec, self.params)
        from .objective import _set_motion

        return _set_motion(self.spec, self.params, nu=np.asarray(snap["nu"], np.asarray(d.nu).dtype),
                           phase=np.asarray(snap["phase"], np.asarray(d.phase).dtype))


def snapshot(spec, params, st):
    """A walker's state and drive as numpy arrays (:data:`SNAPSHOT`)."""
    d = drive_of(spec, params)
    f = st.flow
    return {"pos": np.asarray(st.pos), "vel": np.asarray(st.vel), "omega": np.asarray(st.omega),
            "active": np.asarray(st.active), "key": np.asarray(st.key), "t": np.asarray(st.t),
            "flow": np.array([int(f.up), int(f.down), int(f.inserted)]), "nu": np.asarray(d.nu),
            "phase": np.asarray(d.phase)}


def window_sample(scene, rec, values, n_window_time, walker, warm):
    """A sample from one walker's records: R̂ and the counted flow over the last whole
    drive periods of the run (at least ``n_window_time`` long when the run allows)."""
    t = np.asarray(rec["t"])
    f = np.asarray(rec["flow"])
    vx = np.asarray(rec["mean_vx"]) * np.asarray(rec["n_active"]) / scene.N
    rec_dt = scene.every * scene.dt
    period = 1.0 / (values["frequency_hz"] * scene.time_unit_s) if values["frequency_hz"] > 0 else None
    n_rec = int(round(n_window_time / rec_dt))
    if period is not None and period <= n_window_time:  # whole periods, to within one record
        n_rec = int(round(math.floor(n_window_time / period + 1e-9) * period / rec_dt))
    n_rec = max(1, min(n_rec, len(t) - 1))
    T = n_rec * rec_dt
    up = int(f[-1, 0] - f[-1 - n_rec, 0])
    down = int(f[-1, 1] - f[-1 - n_rec, 1])
    return {"walker": int(walker), **{k: float(v) for k, v in values.items()}, "t0": float(t[-1 - n_rec]),
            "T": float(T), "warm": float(warm), "rhat": float(2.0 * vx[-n_rec:].mean() / scene.H),
            "up": up, "down": down, "R_net": (up - down) / (scene.N * T)}


def run_one(scene, st, params, extra, values, warm, window, walker):
    """Move one walker to ``values`` and measure: returns (state, params, extra, sample)."""
    from .. import run as rn

    params = with_values(scene.spec, params, values, scene.time_unit_s, t=float(st.t))
    n = (scene.chunks(warm + window)) * scene.chunk
    info = {}
    st, rec = rn.simulate(scene.spec, params, st, n, record_every=scene.every, observables=OBSERVABLES,
                          chunk_steps=scene.chunk, check_dt_first=False, prepared=True, extra_capacity=extra,
                          info=info)
    return st, params, info["extra_capacity"], window_sample(scene, rec, values, window, walker, warm)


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
            from .worker import Pool

            self.pool = Pool(rcfg, self.n, int(workers), restore)
            self.scene = Scene(rcfg)
            return
        from .. import step as stp

        sc = self.scene = Scene(rcfg)
        if restore is None:
            states = sc.start_states(ids, log=log)
            self.params = [sc.params] * self.n
        else:
            states = [sc.restore_state(s) for s in restore]
            self.params = [sc.restore_params(s) for s in restore]
        if mode == "serial":
            self.states = [stp.prepare(sc.spec, p, s) for p, s in zip(self.params, states)]
            self.extra = [0] * self.n
        else:
            from ..sweep.batch import _stack, prepare_batch, shard

            self.st_b = shard(prepare_batch(sc.spec, _stack(self.params), _stack(states)), self.n)
            self.extra = 0

    def run(self, points, warm, window):
        """One sample per walker: walker w at ``points[w]`` (a dict of parameter values)."""
        if len(points) != self.n:
            raise ValueError(f"{len(points)} points for {self.n} walkers")
        if self.mode == "workers":
            return self.pool.run(points, warm, window)
        sc = self.scene
        if self.mode == "serial":
            out = []
            for w, p in enumerate(points):
                self.states[w], self.params[w], self.extra[w], s = run_one(
                    sc, self.states[w], self.params[w], self.extra[w], p, warm, window, w)
                out.append(s)
            return out
        return self._run_batch(points, warm, window)

    def _run_batch(self, points, warm, window):
        from ..sweep.batch import _stack, run_batch, shard

        sc = self.scene
        t = np.asarray(self.st_b.t)
        self.params = [with_values(sc.spec, p, v, sc.time_unit_s, t=float(t[w]))
                       for w, (p, v) in enumerate(zip(self.params, points))]
        params_b = shard(_stack(self.params), self.n)
        n = sc.chunks(warm + window) * sc.chunk
        self.st_b, recs, info = run_batch(sc.spec, params_b, self.st_b, n, sc.every, sc.chunk, prepared=True,
                                          extra_capacity=self.extra)
        self.extra = info["extra_capacity"]
        rec = {k: np.concatenate([r[k] for r in recs]) for k in OBSERVABLES}
        return [window_sample(sc, {k: v[:, w] for k, v in rec.items()}, p, window, w, warm)
                for w, p in enumerate(points)]

    def snapshots(self):
        """One :func:`snapshot` per walker."""
        import jax

        sc = self.scene
        if self.mode == "workers":
            return self.pool.snapshots()
        if self.mode == "serial":
            return [snapshot(sc.spec, p, s) for p, s in zip(self.params, self.states)]
        one = lambda b: jax.tree_util.tree_map(lambda x: x[b], self.st_b)  # noqa: E731
        return [snapshot(sc.spec, p, one(b)) for b, p in enumerate(self.params)]

    def close(self):
        if self.mode == "workers":
            self.pool.close()
