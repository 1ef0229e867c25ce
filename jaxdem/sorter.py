"""The vibrated micro-sorter job: build the scene, pour, run with exits, measure flows.

``run_sorter(config_dict, out_dir)`` is what ``jaxdem run`` does with a scene file that
has a ``[channel]`` section (keys documented in configs/README.md).  It writes
``summary.json``, ``flow.csv`` and ``flow.png``; ``flow.csv`` is flushed after every chunk
and ``summary.json`` is written on Ctrl-C or a crash too, so nothing computed is lost.

Contact defaults, for soft, rubber-like 3.2 mm grains (units of d, m, g):
Hertz F_n = k xi^{3/2} with k = 1e5 for a grain pair (a grain-wall contact, R_eff = R,
has k sqrt(2)); linear dashpot gamma_n = 15 (eq. 3.11); viscous Coulomb friction
gamma_t = 7.5, mu = 0.5 (eq. 3.17); dt = 5e-4.  A head-on grain pair at v = 2.3 (the
wall speed A omega at 10 Hz, A = 2) has a Hertz contact time of 0.020, so dt resolves it
with 40 steps; at 1 d/time unit the restitution is ~0.6.
"""

from __future__ import annotations

import csv
import hashlib
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

CHANNEL_KEYS = {
    "kind": "micro_sorter", "U": 30.0, "L": 8.0, "phi_deg": 30.0, "theta_deg": 1.0, "H": None,
    "N": None, "eta": None, "A": 2.0, "frequency_hz": None, "nu": None, "wall_height": 6.0, "lid": True,
    "insert_lo": None, "insert_hi": None, "n_candidates": 16, "max_insert": 4,
}
SCENE_KEYS = {"name": "micro_sorter", "dt": 5e-4, "duration": 300.0, "time_unit_s": 0.018, "seed": 0,
              "neighbor": "auto", "dtype": "float64", "skin": 0.3, "frame": "drive", "max_overlap": 0.05}
CONTACT_KEYS = {"normal": "hertz", "damping": "dashpot", "tangential": "viscous", "clamp_normal": True,
                "hertz_k": 1e5, "poisson": 0.3, "k_n": 1e5, "gamma_n": 15.0, "e": 0.7, "A_visc": 0.0,
                "epsilon": 1.0, "gamma_t": 7.5, "mu": 0.5, "k_t": 2e4}
RUN_KEYS = {"warmup": 100.0, "record_interval": 0.5, "n_blocks": 10, "chunk_time": 10.0,
            "pour_ke": 1e-4, "pour_max_time": 40.0, "check_dt": True, "progress": True}
SECTIONS = {"channel": CHANNEL_KEYS, "scene": SCENE_KEYS, "contact": CONTACT_KEYS, "run": RUN_KEYS}


class ConfigError(ValueError):
    pass


def resolve(cfg: dict) -> dict:
    """Fill defaults and validate a micro-sorter config (unknown keys are errors)."""
    import difflib

    out = {}
    for sec in cfg:
        if sec not in SECTIONS:
            close = difflib.get_close_matches(sec, SECTIONS, n=1)
            hint = f"; did you mean [{close[0]}]?" if close else ""
            raise ConfigError(f"unknown section [{sec}] in a channel scene file{hint} (sections: {sorted(SECTIONS)})")
    for sec, defaults in SECTIONS.items():
        given = dict(cfg.get(sec, {}))
        for k in given:
            if k not in defaults:
                close = difflib.get_close_matches(k, defaults, n=1)
                hint = f"; did you mean {sec}.{close[0]}?" if close else ""
                raise ConfigError(f"unknown key {sec}.{k}{hint}")
        merged = dict(defaults)
        merged.update(given)
        out[sec] = merged
    ch, sc, ru = out["channel"], out["scene"], out["run"]
    if ch["kind"] not in ("micro_sorter", "parallel", "inclined"):
        raise ConfigError(f"channel.kind={ch['kind']!r} must be 'micro_sorter', 'parallel' or 'inclined'")
    for k in ("U", "L", "A", "wall_height"):
        if not isinstance(ch[k], (int, float)) or ch[k] < 0:
            raise ConfigError(f"channel.{k} must be a number >= 0, got {ch[k]!r}")
    if not sc["dt"] > 0:
        raise ConfigError(f"scene.dt must be > 0, got {sc['dt']}")
    if not sc["duration"] > 0:
        raise ConfigError(f"scene.duration must be > 0, got {sc['duration']}")
    mo = sc["max_overlap"]
    if mo is False:
        sc["max_overlap"] = None
    elif isinstance(mo, bool) or not isinstance(mo, (int, float)) or not mo > 0:
        raise ConfigError(f"scene.max_overlap must be a fraction of the diameter > 0 (e.g. 0.05) or false (no check), got {mo!r}")
    if ch["frequency_hz"] is not None and ch["nu"] is not None:
        raise ConfigError("give channel.frequency_hz or channel.nu, not both")
    if ch["frequency_hz"] is None and ch["nu"] is None:
        raise ConfigError("channel.frequency_hz (or channel.nu, cycles per time unit) is required")
    if ch["N"] is not None and ch["eta"] is not None:
        raise ConfigError("give channel.N or channel.eta (area fraction, eq. 5.4), not both")
    if ch["N"] is None and ch["eta"] is None:
        raise ConfigError("channel.N (number of grains) or channel.eta (area fraction) is required")
    if ru["warmup"] >= sc["duration"]:
        raise ConfigError(
            f"run.warmup ({ru['warmup']}) must be shorter than scene.duration ({sc['duration']}): "
            "no data would be left to measure the flow"
        )
    return out


def build(cfg: dict):
    """(spec, params, channel, N, nu) from a resolved config."""
    import jaxdem as jd
    from . import geometry as geo

    ch, sc, co = cfg["channel"], cfg["scene"], cfg["contact"]
    kw = dict(wall_height=ch["wall_height"], lid=ch["lid"], insert_lo=ch["insert_lo"], insert_hi=ch["insert_hi"],
              n_candidates=ch["n_candidates"], max_insert=ch["max_insert"], A=ch["A"])
    try:
        channel = _channel(geo, ch, kw)
    except ValueError as err:
        raise ConfigError(str(err)) from None
    if ch["N"] is not None:
        N = int(ch["N"])
    else:
        N = geo.n_for_area_fraction(ch["eta"], channel.U, channel.L, channel.phi, H=channel.H)
    if N < 1:
        raise ConfigError(f"channel.N must be >= 1, got {N}")
    nu = ch["nu"] if ch["nu"] is not None else ch["frequency_hz"] * sc["time_unit_s"]
    spec = jd.SceneSpec(
        n=N, normal=co["normal"], damping=co["damping"], tangential=co["tangential"], clamp_normal=co["clamp_normal"],
        walls=tuple(w[0] for w in channel.walls), frame=sc["frame"], neighbor=sc["neighbor"],
        domain_lo=channel.domain_lo, domain_hi=channel.domain_hi, skin=sc["skin"], dtype=sc["dtype"],
        exits=channel.exits, max_overlap=sc["max_overlap"],
    )
    drive = jd.Motion(A=ch["A"], nu=nu, phase=0.0, direction=channel.vib_direction)
    wparams = [w[1] for w in channel.walls]
    if sc["frame"] == "lab":  # the walls move instead of the frame
        from . import walls as wl

        import dataclasses

        spec = spec.replace(walls=tuple(dataclasses.replace(s, moving=True) for s in spec.walls))
        wparams = [p.replace(motion=wl.motion(ch["A"], nu, channel.vib_direction)) for p in wparams]
    params = jd.make_params(
        spec, dt=sc["dt"], gravity=channel.gravity, hertz_k=co["hertz_k"], poisson=co["poisson"], k_n=co["k_n"],
        gamma_n=co["gamma_n"], e=co["e"], A_visc=co["A_visc"], epsilon=co["epsilon"], gamma_t=co["gamma_t"],
        mu=co["mu"], k_t=co["k_t"], walls=tuple(wparams), drive=drive, seed=sc["seed"],
    )
    return spec, params, channel, N, nu


def _channel(geo, ch, kw):
    if ch["kind"] == "micro_sorter":
        return geo.micro_sorter(U=ch["U"], L=ch["L"], phi_deg=ch["phi_deg"], theta_deg=ch["theta_deg"], H=ch["H"], **kw)
    if ch["kind"] == "parallel":
        return geo.parallel_channel(L=ch["L"], H=ch["H"] or 19.05, theta_deg=ch["theta_deg"], **kw)
    # vibrated along the incline: the block need not clear the side walls by A
    return geo.inclined_channel(L=ch["L"], H=ch["H"] or 19.05, theta_deg=ch["theta_deg"], **{**kw, "A": 0.0})


# ----------------------------------------------------------------------------------
# pouring (Sec. 3.6), cached on disk
# ----------------------------------------------------------------------------------


def cache_dir() -> Path:
    return Path(os.environ.get("JAXDEM_CACHE_DIR", Path.home() / ".cache" / "jaxdem"))


def _pour_key(cfg, N):
    from . import __version__

    c = {k: cfg["channel"][k] for k in ("kind", "U", "L", "phi_deg", "theta_deg", "H", "wall_height", "lid")}
    body = {"channel": c, "N": N, "contact": cfg["contact"], "dt": cfg["scene"]["dt"], "seed": cfg["scene"]["seed"],
            "dtype": cfg["scene"]["dtype"], "pour_ke": cfg["run"]["pour_ke"],
            "pour_max_time": cfg["run"]["pour_max_time"], "version": __version__}
    return hashlib.sha256(json.dumps(body, sort_keys=True, default=str).encode()).hexdigest()[:20]


def pour(cfg, spec, params, channel, N, log=print):
    """Initial configuration by pouring (Figs. 3.11-3.12): grains on a lattice above
    the base fall in under gravity, vibration off and ends closed, until the kinetic
    energy per grain is below ``run.pour_ke``.  Cached by the scene's content."""
    import jax.numpy as jnp

    import jaxdem as jd
    from . import geometry as geo
    from . import run as rn
    from . import walls as wl

    key = _pour_key(cfg, N)
    path = cache_dir() / f"pour_{key}.npz"
    if path.exists():
        d = np.load(path)
        log(f"pour: reusing cached configuration {path}")
        return d["pos"], d["vel"], d["omega"]
    import dataclasses

    from .spec import _cast_tree

    ends = [wl.plane((0.0, 0.0, 0.0), (1.0, 0.0, 0.0), name="end-"), wl.plane((channel.H, 0.0, 0.0), (-1.0, 0.0, 0.0), name="end+")]
    still_specs = tuple(dataclasses.replace(s, moving=False) for s in spec.walls)
    pspec = spec.replace(exits=None, frame="lab", walls=still_specs + tuple(e[0] for e in ends))
    walls = tuple(params.walls) + tuple(_cast_tree(e[1], spec.float_dtype) for e in ends)
    pparams = dataclasses.replace(params, walls=walls)
    pos0 = geo.pour_lattice(channel, N, z0=1.0, seed=int(cfg["scene"]["seed"]))
    st = jd.make_state(pspec, pos=pos0)
    dt = float(params.dt)
    chunk = max(1, int(round(2.0 / dt)))
    from . import step as stp

    st = stp.prepare(pspec, pparams, st)
    t = 0.0
    ke = np.inf
    while t < cfg["run"]["pour_max_time"]:
        st, _ = rn.simulate(pspec, pparams, st, chunk, chunk_steps=chunk, check_dt_first=False, prepared=True)
        t += chunk * dt
        ke = float(0.5 * jnp.sum(st.mass[:, None] * st.vel**2)) / N
        if ke < cfg["run"]["pour_ke"] and t >= 4.0:
            break
    log(f"pour: settled after t = {t:.1f} (kinetic energy per grain {ke:.2e})")
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp.npz")
    np.savez(tmp, pos=np.asarray(st.pos), vel=np.asarray(st.vel), omega=np.asarray(st.omega))
    os.replace(tmp, path)
    return np.asarray(st.pos), np.asarray(st.vel), np.asarray(st.omega)


# ----------------------------------------------------------------------------------
# the job
# ----------------------------------------------------------------------------------


def _versions():
    import jax

    from . import __version__

    v = {"jaxdem": __version__, "jax": jax.__version__, "numpy": np.__version__}
    try:
        from importlib.metadata import version

        v["jax-md"] = version("jax-md")
    except Exception:  # pragma: no cover
        pass
    v["device"] = str(jax.devices()[0])
    return v


def _progress(done, total, t0, stream=sys.stderr):
    frac = done / total
    el = time.time() - t0
    eta = el / frac * (1 - frac) if frac > 0 else float("nan")
    bar = "#" * int(30 * frac) + "-" * (30 - int(30 * frac))
    stream.write(f"\r[{bar}] {100 * frac:5.1f}%  elapsed {el:6.0f}s  ETA {eta:6.0f}s")
    stream.flush()
    if done >= total:
        stream.write("\n")


def run_sorter(cfg: dict, out_dir=None, log=print):
    """Run a micro-sorter scene file and write its outputs; returns the summary dict."""

    import jaxdem as jd
    from . import run as rn

    cfg = resolve(cfg)
    spec, params, channel, N, nu = build(cfg)
    sc, ru = cfg["scene"], cfg["run"]
    out = Path(out_dir or "out")
    out.mkdir(parents=True, exist_ok=True)
    dt = float(params.dt)
    n_steps = int(round(sc["duration"] / dt))
    every = max(1, int(round(ru["record_interval"] / dt)))
    n_steps = (n_steps // every) * every
    chunk = max(every, int(round(ru["chunk_time"] / dt)) // every * every)
    pos, vel, om = pour(cfg, spec, params, channel, N, log=log)
    st = jd.make_state(spec, pos=pos, vel=vel, omega=om, seed=int(sc["seed"]))
    if ru["check_dt"]:
        tc, steps = rn.check_dt(spec, params, st)
        log(f"dt check: t_c = {tc:.4g} at the fastest expected impact, {steps:.0f} steps per contact")
    summary = {"config": cfg, "N": N, "nu": nu, "H": channel.H, "U": channel.U, "L": channel.L,
               "eta": _eta(channel, N), "versions": _versions(), "status": "running"}
    rows = []
    flow_csv = out / "flow.csv"
    with open(flow_csv, "w", newline="") as fh:
        csv.writer(fh).writerow(["t", "up", "down", "inserted", "n_active", "mean_vx"])
    t0 = time.time()
    t_sim = {"done": 0}

    def cb(state, rec, done):
        with open(flow_csv, "a", newline="") as fh:
            w = csv.writer(fh)
            for k in range(len(rec["t"])):
                f = rec["flow"][k]
                w.writerow([f"{rec['t'][k]:.6g}", int(f[0]), int(f[1]), int(f[2]), int(rec["n_active"][k]),
                            f"{rec['mean_vx'][k]:.6g}"])
        rows.append(rec)
        t_sim["done"] = done
        if ru["progress"]:
            _progress(done, n_steps, t0)

    status = "completed"
    err = None
    lists = {}
    try:
        st, _ = rn.simulate(spec, params, st, n_steps, record_every=every, chunk_steps=chunk,
                            observables=("t", "flow", "n_active", "mean_vx", "pos", "active"),
                            callback=cb, check_dt_first=False, info=lists)
    except KeyboardInterrupt:
        status = "interrupted"
    except rn.SimulationError as e:
        status, err = "failed", str(e)
    wall = time.time() - t0
    summary.update(_summarise(rows, N, ru, channel))
    steps_done = t_sim["done"]
    summary.update(status=status, error=err, simulated_time=steps_done * dt, steps=steps_done, wall_time_s=wall,
                   particle_steps_per_s=N * steps_done / wall if wall > 0 else None,
                   neighbor_lists=lists or None)
    with open(out / "summary.json", "w") as fh:
        json.dump(summary, fh, indent=2, default=_jsonable)
    _plot(rows, out / "flow.png", summary)
    if status == "interrupted":
        raise KeyboardInterrupt
    if status == "failed":
        raise rn.SimulationError(err)
    return summary


def _eta(channel, N):
    from . import geometry as geo

    return geo.area_fraction(N, channel.U, channel.L, channel.phi, H=channel.H)


def _summarise(rows, N, ru, channel):
    from . import observe

    if not rows:
        return {}
    t = np.concatenate([r["t"] for r in rows])
    f = np.concatenate([r["flow"] for r in rows])
    res = {"counts": {"up": int(f[-1, 0]), "down": int(f[-1, 1]), "inserted": int(f[-1, 2])}}
    try:
        res["flow"] = observe.flow_rates(t, f[:, 0], f[:, 1], N, warmup=ru["warmup"], n_blocks=ru["n_blocks"])
    except ValueError as e:
        res["flow"] = {"error": str(e)}
    vx = np.concatenate([r["mean_vx"] for r in rows])
    sel = t >= ru["warmup"]
    res["mean_vx"] = float(vx[sel].mean()) if sel.any() else None
    pos = np.concatenate([r["pos"] for r in rows])[sel]
    act = np.concatenate([r["active"] for r in rows])[sel]
    if len(pos):
        xc, px = observe.density_profile(pos, act, 0, 20, (0.0, channel.H))
        yc, py = observe.density_profile(pos, act, 1, 20, (-channel.U / 2, channel.U / 2))
        res["profiles"] = {"x": xc.tolist(), "density_x": px.tolist(), "y": yc.tolist(), "density_y": py.tolist()}
    return res


def _jsonable(o):
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    return str(o)


def _plot(rows, path, summary):
    if not rows:
        return
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = np.concatenate([r["t"] for r in rows])
    f = np.concatenate([r["flow"] for r in rows])
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.plot(t, f[:, 0], label="up (x > H)")
    ax.plot(t, f[:, 1], label="down (x < 0)")
    ax.axvline(summary["config"]["run"]["warmup"], color="0.6", ls="--", lw=1, label="warm-up")
    fl = summary.get("flow", {})
    if "R_net" in fl:
        ax.set_title(f"R_up={fl['R_up']:.4f}±{fl['R_up_err']:.4f}  R_down={fl['R_down']:.4f}±{fl['R_down_err']:.4f}", fontsize=9)
    ax.set_xlabel("t (time units)")
    ax.set_ylabel("cumulative exits")
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
