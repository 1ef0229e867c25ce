"""The initial configuration of a channel scene by pouring (Sec. 3.6), cached on disk."""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os

import numpy as np

from jaxdem.engine.cache import cache_dir
from jaxdem.scene.build import bound_radius, channel_state, grain_arrays, pour_seed
from jaxdem.scene.defaults import silent


def pour_key(cfg, N):
    """The cache key of a pour: the geometry, N, the contact constants, dt, seed, dtype and
    the pour settings (not the drive: one pour serves every frequency)."""
    from jaxdem.version import __version__

    c = {k: cfg["channel"][k] for k in ("kind", "U", "L", "phi_deg", "theta_deg", "H", "wall_height", "lid")}
    if cfg["channel"]["kind"] == "zigzag":
        c.update(k=cfg["channel"]["k"], variant=cfg["channel"]["variant"])
    for key in ("side_walls", "shoulders"):  # keys added after pours were cached: kept out at their defaults
        if key in cfg["channel"] and not silent("channel", key, cfg["channel"][key]):
            c[key] = cfg["channel"][key]
    contact = {k: v for k, v in cfg["contact"].items() if not silent("contact", k, v)}
    body = {"channel": c, "N": N, "contact": contact, "dt": cfg["scene"]["dt"], "seed": pour_seed(cfg),
            "dtype": cfg["scene"]["dtype"], "pour_ke": cfg["run"]["pour_ke"],
            "pour_max_time": cfg["run"]["pour_max_time"], "version": __version__}
    if cfg.get("species"):
        body["species"] = cfg["species"]
    return hashlib.sha256(json.dumps(body, sort_keys=True, default=str).encode()).hexdigest()[:20]


def pour(cfg, spec, params, channel, N, log=print):
    """Initial configuration by pouring (Figs. 3.11-3.12): grains on a lattice above
    the base fall in under gravity, vibration off and ends closed, until the kinetic
    energy per grain is below ``run.pour_ke``.  Cached by the scene's content.
    Returns the grains as numpy arrays (:func:`jaxdem.scene.build.grain_arrays`: pos, vel,
    omega and, for clumps, the orientations q; the clumps start on the lattice in random
    orientations)."""
    import jax.numpy as jnp

    from jaxdem.engine import clump_step
    from jaxdem.engine import run as rn
    from jaxdem.engine import step as stp
    from jaxdem.engine import walls as wl
    from jaxdem.engine.spec import cast_tree
    from jaxdem.scene import geometry as geo

    key = pour_key(cfg, N)
    path = cache_dir() / f"pour_{key}.npz"
    if path.exists():
        with np.load(path) as d:
            out = {k: d[k] for k in d.files}
        log(f"pour: reusing cached configuration {path}")
        return out
    wm = spec.walls[0].material if spec.walls else 0  # the walls' material
    ends = [wl.plane((0.0, 0.0, 0.0), (1.0, 0.0, 0.0), material=wm, name="end-"),
            wl.plane((channel.H, 0.0, 0.0), (-1.0, 0.0, 0.0), material=wm, name="end+")]
    still_specs = tuple(dataclasses.replace(s, moving=False) for s in spec.walls)
    pspec = spec.replace(exits=None, frame="lab", walls=still_specs + tuple(e[0] for e in ends))
    walls = tuple(params.walls) + tuple(cast_tree(e[1], spec.float_dtype) for e in ends)
    pparams = dataclasses.replace(params, walls=walls)

    R = bound_radius(cfg)
    pos0 = geo.pour_lattice(channel, N, spacing=2.2 * R, z0=max(1.0, R + 0.5), seed=pour_seed(cfg), R=R)
    st = channel_state(cfg, pspec, pos0)
    dt = float(params.dt)
    chunk = max(1, int(round(2.0 / dt)))
    st = stp.prepare(pspec, pparams, st)
    t = 0.0
    ke = np.inf
    extra = 0
    while t < cfg["run"]["pour_max_time"]:
        # the list slack carried from chunk to chunk: each call would else start again from
        # none and reallocate (and recompile) in every chunk as the bed settles
        info = {}
        st, _ = rn.simulate(pspec, pparams, st, chunk, chunk_steps=chunk, check_dt_first=False, prepared=True,
                            extra_capacity=extra, info=info)
        extra = info["extra_capacity"]
        t += chunk * dt
        vel, _, _, mass = clump_step.grain_view(st)
        ke = float(0.5 * jnp.sum(mass[:, None] * vel**2)) / N  # per grain, in m (d/time)^2
        if ke < cfg["run"]["pour_ke"] and t >= 4.0:
            break
    if ke < cfg["run"]["pour_ke"]:
        log(f"pour: settled after t = {t:.1f} (kinetic energy per grain {ke:.2e})")
    else:  # stopped by the time cap, not settled: say so (the run starts from it all the same)
        log(f"pour: stopped at run.pour_max_time = {t:.1f} with kinetic energy per grain {ke:.2e} > run.pour_ke = "
            f"{cfg['run']['pour_ke']:.2g} (not fully settled; raise run.pour_max_time to pour longer)")
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(f".{os.getpid()}.tmp.npz")  # one per process: the processes of a distributed sweep pour alike
    out = grain_arrays(st)
    out.pop("active")
    np.savez(tmp, **out)
    os.replace(tmp, path)
    return out


def start(cfg, spec, params, channel, N, log=print):
    """The start of a channel run: the grains' arrays (pos, vel, omega, active, and q for
    clumps), what :func:`jaxdem.scene.build.channel_state` takes.  ``channel.start =
    "poured"``: the cached pour, every grain active; ``"empty"``: every grain waiting
    (masked out) for the feed, which inserts them into the insertion block."""
    if cfg["channel"].get("start", "poured") == "empty":
        ex = channel.exits
        c = 0.5 * (np.asarray(ex.insert_lo) + np.asarray(ex.insert_hi))
        z = np.zeros((N, 3))
        return {"pos": np.tile(c, (N, 1)), "vel": z, "omega": z, "active": np.zeros(N, bool)}
    return {**pour(cfg, spec, params, channel, N, log=log), "active": np.ones(N, bool)}
