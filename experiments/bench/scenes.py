"""Scenes shared by the benchmarks in experiments/bench/.

* ``sorter(N)``: the micro-sorter channel of jaxdem.studies.sorter (5 Hz, A = 2, exits and
  re-insertion), poured once and cached (JAXDEM_CACHE_DIR).
* ``bed(N)``: a granular bed in a box of six planes, random velocities; the box grows
  with N (about 3 layers deep), so N = 20 000 has a 82 x 82 footprint.

``pkg`` lets a benchmark build the same scene with another copy of the package (the
frozen baseline used for interleaved A/B timings).
"""

from __future__ import annotations

import os
import time

import numpy as np


# Slack given to the neighbour lists of the unchecked benchmark runs (run.advance does not
# reallocate): 2 Dense columns, and N pair slots in the half list.  Each benchmark records
# whether a list overflowed anyway.
EXTRA = 2


def enable_x64():
    import jax

    jax.config.update("jax_enable_x64", True)


def sorter_cfg(N=250, frequency_hz=5.0, dt=5e-4, dtype="float64", neighbor="auto", onset=None, **scene):
    sc = {"dt": dt, "dtype": dtype, "neighbor": neighbor}
    sc.update(scene)
    cfg = {"channel": {"N": N, "frequency_hz": frequency_hz}, "scene": sc, "run": {"progress": False}}
    if onset is not None:
        cfg["contact"] = {"onset": onset}
    return cfg


def sorter(N=250, frequency_hz=5.0, dt=5e-4, dtype="float64", neighbor="auto", pkg=None, poured=None, log=print,
           onset=None, **scene):
    """(spec, params, state) of the micro-sorter, prepared (forces filled)."""
    import jaxdem as jdm

    pkg = pkg or jdm
    from importlib import import_module

    so = import_module(pkg.__name__ + ".sorter")
    stp = import_module(pkg.__name__ + ".step")
    cfg = so.resolve(sorter_cfg(N, frequency_hz, dt, dtype, neighbor, onset=onset, **scene))
    spec, params, channel, N, nu = so.build(cfg)
    if poured is None:
        # pour with the main package at the default dt / dtype (cached on disk)
        from jaxdem.scene.build import build
        from jaxdem.scene.pour import pour
        from jaxdem.scene.channel import resolve

        c0 = resolve(sorter_cfg(N, frequency_hz))
        s0, p0, ch0, _, _ = build(c0)
        poured = pour(c0, s0, p0, ch0, N, log=log)
    pos, vel, om = poured
    st = pkg.make_state(spec, pos=pos, vel=vel, omega=om, seed=0)
    st = stp.prepare(spec, params, st, extra_capacity=EXTRA)
    return spec, params, st


def bed(N=250, tangential="viscous", dtype="float64", neighbor="cell", pkg=None, dt=5e-4, seed=0, layers=3,
        capacity_multiplier=1.5, skin=0.3):
    """A granular bed of N grains in a closed box of six planes (prepared)."""
    import jaxdem as jdm

    pkg = pkg or jdm
    from importlib import import_module

    stp = import_module(pkg.__name__ + ".step")
    wl = import_module(pkg.__name__ + ".walls")
    side = int(np.ceil(np.sqrt(N / layers)))
    g = np.stack(np.meshgrid(np.arange(side), np.arange(side), np.arange(layers + 1), indexing="ij"), -1).reshape(-1, 3)[:N]
    rng = np.random.default_rng(seed)
    # lattice spacing 1.1: with 0.02 noise per coordinate a spacing of 1.0 started pairs
    # at up to ~10 % overlap, past spec.max_overlap (the guard tripped at step 1)
    a = 1.1
    pos = g * a + 0.7 + rng.normal(0, 0.02, g.shape)
    hi = (a * side + 1.5, a * side + 1.5, a * layers + 4.0)
    walls = wl.box_walls((0, 0, 0), hi)
    spec = pkg.SceneSpec(n=N, normal="hertz", damping="dashpot", tangential=tangential, neighbor=neighbor,
                         domain_lo=(0, 0, 0), domain_hi=hi, walls=tuple(w[0] for w in walls), dtype=dtype,
                         capacity_multiplier=capacity_multiplier, skin=skin)
    p = pkg.make_params(spec, dt=dt, hertz_k=1e5, gamma_n=15.0, gamma_t=7.5, mu=0.5, k_t=2e4,
                        walls=tuple(w[1] for w in walls))
    st = pkg.make_state(spec, pos=pos, vel=rng.normal(0, 0.3, pos.shape))
    st = stp.prepare(spec, p, st, extra_capacity=EXTRA)
    return spec, p, st


def device_info():
    import jax

    d = jax.devices()[0]
    return {"device": str(d), "platform": d.platform, "device_kind": getattr(d, "device_kind", ""),
            "jax": jax.__version__, "cpu_count": os.cpu_count(),
            "xla_flags": os.environ.get("XLA_FLAGS", "")}


def timeit(fn, repeats=3):
    """Best-of wall time of fn() (fn must block)."""
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return min(ts), ts
