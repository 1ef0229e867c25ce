"""Sampling: a walker's scene, its moves and its samples (used by :mod:`.walkers` and by
the worker processes of :mod:`.worker`).

A walker is one micro-sorter scene that keeps running: each iteration of a search gives
it a parameter point (a frequency), it re-equilibrates for ``warm`` time units, then
measures R̂ (:mod:`jaxdem.studies.critical.objective`) and the counted R_net over a window of
whole drive periods.  A walker that moves by a fraction of a hertz starts near the new
steady state, so ``critical.warm`` (20 time units by default) replaces the ~100 a fresh
pour needs.  When the frequency changes, the drive's phase is shifted so that the wall
displacement stays continuous.
"""

from __future__ import annotations

import math

import numpy as np

from jaxdem.studies.critical.objective import drive_of, with_values

OBSERVABLES = ("t", "flow", "n_active", "mean_vx")
#: what a mixture's walkers record besides
SPECIES_OBSERVABLES = ("flow_species", "species_vx", "n_active_species")
#: what a snapshot of a walker holds (enough to carry on after a kill)
SNAPSHOT = ("pos", "vel", "omega", "active", "key", "t", "flow", "nu", "phase")


def target(sample, c):
    """The sample as the search sees it: with ``critical.species`` set, that species'
    R̂, counts and R_net in place of the totals."""
    sp = c.get("species")
    return {**sample, **sample["species"][sp]} if sp else sample


def values_y(samples, c, observable=None):
    key = "rhat" if (observable or c["observable"]) == "rhat" else "R_net"
    return np.array([target(s, c)[key] for s in samples])


class WalkerScene:
    """A resolved channel config, built: spec, params, geometry and the step schedule."""

    def __init__(self, rcfg, record_interval=0.05):
        from jaxdem.scene.build import build

        self.rcfg = rcfg
        self.spec, self.params, self.channel, self.N, self.nu = build(rcfg)
        self.H = float(self.channel.H)
        self.time_unit_s = float(rcfg["scene"]["time_unit_s"])
        self.dt = float(self.params.dt)
        self.every = max(1, int(round(record_interval / self.dt)))
        self.chunk = max(self.every, int(round(rcfg["run"]["chunk_time"] / self.dt)) // self.every * self.every)
        from jaxdem.scene.build import mixture

        self.species = mixture(rcfg) or []
        self.counts = rcfg["channel"].get("N_species") or []
        self.observables = OBSERVABLES + (SPECIES_OBSERVABLES if self.species else ())

    def chunks(self, tau):
        """Whole chunks covering tau time units (at least one)."""
        return max(1, int(math.ceil(tau / (self.chunk * self.dt) - 1e-9)))

    def start_states(self, ids, log=print):
        """States from the (cached) pour, walker w with its own insertion stream."""
        from jaxdem.scene.build import channel_state
        from jaxdem.scene.pour import start

        g = start(self.rcfg, self.spec, self.params, self.channel, self.N, log=log)
        seed = int(self.rcfg["scene"]["seed"])
        return [channel_state(self.rcfg, self.spec, **g, seed=seed + 1000 * int(w)) for w in ids]

    def initial(self, ids, restore=None, log=print):
        """(states, params) of walkers ``ids``: from the pour, or from their snapshots."""
        if restore is None:
            return self.start_states(ids, log=log), [self.params] * len(ids)
        return [self.restore_state(s) for s in restore], [self.restore_params(s) for s in restore]

    def restore_state(self, snap):
        """A state from a :func:`snapshot` (springs start afresh)."""
        import jax.numpy as jnp

        from jaxdem.engine.state import new_flow, replace
        from jaxdem.scene.build import channel_state

        st = channel_state(self.rcfg, self.spec, snap["pos"], vel=snap["vel"], omega=snap["omega"],
                           active=np.asarray(snap["active"]).astype(bool), q=snap.get("q"))
        return replace(st, key=jnp.asarray(snap["key"], st.key.dtype), t=jnp.asarray(snap["t"], st.t.dtype),
                       flow=new_flow(self.spec, snap["flow"], snap.get("flow_species")))

    def restore_params(self, snap):
        d = drive_of(self.spec, self.params)
        from jaxdem.studies.critical.objective import set_motion

        return set_motion(self.spec, self.params, nu=np.asarray(snap["nu"], np.asarray(d.nu).dtype),
                           phase=np.asarray(snap["phase"], np.asarray(d.phase).dtype))


def snapshot(spec, params, st):
    """A walker's state and drive as numpy arrays (:data:`SNAPSHOT`)."""
    d = drive_of(spec, params)
    f = st.flow
    from jaxdem.scene.build import grain_arrays

    return {**grain_arrays(st), "key": np.asarray(st.key), "t": np.asarray(st.t),
            "flow": np.array([int(f.up), int(f.down), int(f.inserted)]), "nu": np.asarray(d.nu),
            "phase": np.asarray(d.phase), **({"flow_species": np.asarray(f.species)} if f.species is not None else {})}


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
    out = {"walker": int(walker), **{k: float(v) for k, v in values.items()}, "t0": float(t[-1 - n_rec]),
           "T": float(T), "warm": float(warm), "rhat": float(2.0 * vx[-n_rec:].mean() / scene.H),
           "up": up, "down": down, "R_net": (up - down) / (scene.N * T)}
    if scene.species:  # per species s: R̂_s = 2 sum_{active, s} v_x / (N_s H), its counts and R_net
        fs, svx = np.asarray(rec["flow_species"]), np.asarray(rec["species_vx"])
        out["species"] = {}
        for s, (sp, Ns) in enumerate(zip(scene.species, scene.counts)):
            u, d = int(fs[-1, s, 0] - fs[-1 - n_rec, s, 0]), int(fs[-1, s, 1] - fs[-1 - n_rec, s, 1])
            out["species"][sp["name"]] = {"rhat": float(2.0 * svx[-n_rec:, s].mean() / (Ns * scene.H)),
                                          "up": u, "down": d, "R_net": (u - d) / (Ns * T)}
    return out


def run_one(scene, st, params, extra, values, warm, window, walker):
    """Move one walker to ``values`` and measure: returns (state, params, extra, sample)."""
    from jaxdem.engine import run as rn

    params = with_values(scene.spec, params, values, scene.time_unit_s, t=float(st.t))
    n = (scene.chunks(warm + window)) * scene.chunk
    info = {}
    st, rec = rn.simulate(scene.spec, params, st, n, record_every=scene.every, observables=scene.observables,
                          chunk_steps=scene.chunk, check_dt_first=False, prepared=True, extra_capacity=extra,
                          info=info)
    return st, params, info["extra_capacity"], window_sample(scene, rec, values, window, walker, warm)


class Serial:
    """n walkers run one by one in this process (``mode = "serial"``; also what each
    worker process holds)."""

    def __init__(self, rcfg, n, restore=None, log=print, ids=None):
        from jaxdem.engine import step as stp

        self.n = int(n)
        ids = list(range(self.n)) if ids is None else list(ids)
        sc = self.scene = WalkerScene(rcfg)
        states, self.params = sc.initial(ids, restore, log)
        self.states = [stp.prepare(sc.spec, p, s) for p, s in zip(self.params, states)]
        self.extra = [0] * self.n

    def run(self, points, warm, window):
        out = []
        for w, p in enumerate(points):
            self.states[w], self.params[w], self.extra[w], s = run_one(
                self.scene, self.states[w], self.params[w], self.extra[w], p, warm, window, w)
            out.append(s)
        return out

    def snapshots(self):
        return [snapshot(self.scene.spec, p, s) for p, s in zip(self.params, self.states)]
