"""The scenes every benchmark in experiments/bench/ runs.

* ``sorter(N)``: the micro-sorter channel (jaxdem.scene: 5 Hz, A = 2, exits and
  re-insertion), poured once and cached (JAXDEM_CACHE_DIR).
* ``chamber(N)``: the same chamber closed by end walls at x = 0 and x = H, no exits, at
  rest, with flat walls: the scene LAMMPS runs in lammps_compare.py and side_by_side.py.
* ``bed(N)``: a granular bed in a box of six planes, random velocities; the box grows
  with N (about 3 layers deep), so N = 20 000 has a 82 x 82 footprint.

Every function returns a prepared state (forces filled) and calls ``harness.setup()``.
"""

from __future__ import annotations

import dataclasses

import harness
import numpy as np

# Slack given to the neighbour lists of the unchecked benchmark runs (run.advance does not
# reallocate): 2 Dense columns, and N pair slots in the half list.  Each benchmark records
# whether a list overflowed anyway.
EXTRA = 2
DT = 5e-4


def sorter_cfg(N=250, frequency_hz=5.0, dt=DT, dtype="float64", neighbor="auto", onset=None, tangential=None, **scene):
    sc = {"dt": dt, "dtype": dtype, "neighbor": neighbor}
    sc.update(scene)
    cfg = {"channel": {"N": N, "frequency_hz": frequency_hz}, "scene": sc, "run": {"progress": False}}
    contact = {k: v for k, v in (("onset", onset), ("tangential", tangential)) if v is not None}
    if contact:
        cfg["contact"] = contact
    return cfg


def poured(N=250, frequency_hz=5.0, log=print):
    """(pos, vel, omega) of the sorter's pour at the default dt and dtype (cached on disk)."""
    harness.setup()
    from jaxdem.scene.build import build
    from jaxdem.scene.channel import resolve
    from jaxdem.scene.pour import pour

    c0 = resolve(sorter_cfg(N, frequency_hz))
    s0, p0, ch0, n0, _ = build(c0)
    g = pour(c0, s0, p0, ch0, n0, log=log)
    return g["pos"], g["vel"], g["omega"]


def sorter(N=250, frequency_hz=5.0, dt=DT, dtype="float64", neighbor="auto", poured_state=None, log=print,
           onset=None, extra=EXTRA, tangential=None, **scene):
    """(spec, params, state) of the micro-sorter, prepared; ``onset``, ``tangential``: the
    ``[contact]`` laws if not the channel's defaults."""
    harness.setup()
    import jaxdem as jd
    from jaxdem.engine import step as stp
    from jaxdem.scene.build import build
    from jaxdem.scene.channel import resolve

    cfg = resolve(sorter_cfg(N, frequency_hz, dt, dtype, neighbor, onset=onset, tangential=tangential, **scene))
    spec, params, _, N, _ = build(cfg)
    pos, vel, om = poured(N, frequency_hz, log) if poured_state is None else poured_state
    st = jd.make_state(spec, pos=pos, vel=vel, omega=om, seed=0)
    return spec, params, stp.prepare(spec, params, st, extra_capacity=extra)


def squeezed(cfg, seed=0, squeeze=0.8, speed=1.0, extra=2):
    """(spec, params, state prepared with list slack ``extra``) of a scene file's scene,
    its grains on the pour lattice squeezed toward their centre by ``squeeze`` (contacts
    from the first step) and moving at random (``speed``): a start without a pour."""
    harness.setup()
    from jaxdem.engine import step as stp
    from jaxdem.scene import geometry as geo
    from jaxdem.scene.build import build, channel_state
    from jaxdem.scene.channel import resolve

    rcfg = resolve(cfg)
    spec, params, ch, N, _ = build(rcfg)
    rng = np.random.default_rng(seed)
    pos = geo.pour_lattice(ch, N, z0=1.0, seed=seed)
    pos = pos.mean(0) + squeeze * (pos - pos.mean(0))
    st = channel_state(rcfg, spec, pos, vel=rng.normal(0, speed, (N, 3)), omega=rng.normal(0, speed, (N, 3)), seed=seed)
    return spec, params, stp.prepare(spec, params, st, extra_capacity=extra)


def chamber(N=250, extra=0, log=lambda *a: None):
    """(spec, params, state, pos, geo) of the closed chamber (cell list, dt 5e-4, 5 Hz, at
    rest); the lists get ``extra`` capacity (0: run.simulate's default).  ``geo`` holds the
    numbers lammps.closed_deck needs."""
    harness.setup()
    import jaxdem as jd
    from jaxdem.engine import step as stp
    from jaxdem.engine import walls as wl
    from jaxdem.engine.spec import cast_tree
    from jaxdem.scene.build import build
    from jaxdem.scene.channel import resolve
    from jaxdem.scene.pour import pour

    raw = sorter_cfg(N, 5.0, DT, "float64", "cell")
    raw["contact"] = {"wall_model": "flat"}  # LAMMPS's wall/gran (a channel scene's default is the virtual grain)
    cfg = resolve(raw)
    spec, params, ch, N, nu = build(cfg)
    pos = pour(cfg, spec, params, ch, N, log=log)["pos"]
    ends = [wl.plane((0.0, 0.0, 0.0), (1.0, 0.0, 0.0), name="end-"),
            wl.plane((ch.H, 0.0, 0.0), (-1.0, 0.0, 0.0), name="end+")]
    cspec = spec.replace(exits=None, walls=tuple(spec.walls) + tuple(e[0] for e in ends))
    cparams = dataclasses.replace(params, walls=tuple(params.walls) + tuple(cast_tree(e[1], spec.float_dtype)
                                                                            for e in ends))
    st = jd.make_state(cspec, pos=pos, vel=np.zeros_like(pos), omega=np.zeros_like(pos))
    st = stp.prepare(cspec, cparams, st, extra_capacity=extra)
    geo = dict(U=ch.U, L=ch.L, H=ch.H, phi=ch.phi, theta=ch.theta, h=cfg["channel"]["wall_height"], A=cfg["channel"]["A"],
               nu=nu, N=N)
    return cspec, cparams, st, np.asarray(pos), geo


def bed(N=250, tangential="viscous", dtype="float64", neighbor="cell", dt=DT, seed=0, layers=3,
        capacity_multiplier=1.5, skin=0.3, extra=EXTRA, kernel="auto"):
    """A granular bed of N grains in a closed box of six planes (prepared); ``kernel`` as
    ``[contact] kernel`` (kernels.build.resolve: "auto" takes the fused pair kernel where
    it runs, as a scene file does)."""
    harness.setup()
    import jaxdem as jd
    from jaxdem.engine import step as stp
    from jaxdem.engine import walls as wl

    side = int(np.ceil(np.sqrt(N / layers)))
    g = np.stack(np.meshgrid(np.arange(side), np.arange(side), np.arange(layers + 1), indexing="ij"), -1).reshape(-1, 3)[:N]
    rng = np.random.default_rng(seed)
    # lattice spacing 1.1: with 0.02 noise per coordinate a spacing of 1.0 starts pairs
    # at up to ~10 % overlap, past spec.max_overlap
    a = 1.1
    pos = g * a + 0.7 + rng.normal(0, 0.02, g.shape)
    hi = (a * side + 1.5, a * side + 1.5, a * layers + 4.0)
    walls = wl.box_walls((0, 0, 0), hi)
    spec = jd.SceneSpec(n=N, normal="hertz", damping="dashpot", tangential=tangential, neighbor=neighbor,
                        domain_lo=(0, 0, 0), domain_hi=hi, walls=tuple(w[0] for w in walls), dtype=dtype,
                        capacity_multiplier=capacity_multiplier, skin=skin)
    from jaxdem.engine.kernels.build import resolve

    spec = spec.replace(kernel=resolve(kernel, spec))
    p = jd.make_params(spec, dt=dt, hertz_k=1e5, gamma_n=15.0, gamma_t=7.5, mu=0.5, k_t=2e4,
                       walls=tuple(w[1] for w in walls))
    st = jd.make_state(spec, pos=pos, vel=rng.normal(0, 0.3, pos.shape))
    return spec, p, stp.prepare(spec, p, st, extra_capacity=extra)


def stacked(tree, B):
    """``B`` copies of a params or state pytree along a new leading axis."""
    import jax
    import jax.numpy as jnp

    return jax.tree_util.tree_map(lambda x: jnp.stack([x] * B), tree)
