"""The full zigzag channel: its cost against k, and whether a frequency between
the two species' critical frequencies separates a mixture.

* ``--cost``: the tree channel of configs/zigzag/tree_k10.toml with k = 1, 2, 4, 10
  chambers and 250 grains per chamber (the 50/50 wheat/chaff mixture): wall time per
  step and particle-steps per second of the driven step (:func:`cost`) against k.
  Writes results/zigzag/cost.json and cost.png.
* ``--separate NU ...``: the k = ``--k`` tree channel (250 grains per chamber, poured
  over the whole channel, exits fed back at the centre), run for ``--time`` time units at
  each frequency NU (Hz).  Per run: summary.json, segregation.json/png, and frames
  (run.trajectory = "xyz"); then separation.json and separation.png (outlet purities and
  the segregation index against time, for every NU) and frame_<NU>.png (the last frame,
  coloured by species).

    python experiments/zigzag_study.py --cost
    python experiments/zigzag_study.py --separate 7.0 9.5 --k 4 --time 300
"""

from __future__ import annotations

import argparse
import copy
import json
import sys
import time
import tomllib
from pathlib import Path

HERE = Path(__file__).resolve().parent
OUT = HERE / "results" / "zigzag"
BASE = HERE.parent / "configs" / "zigzag" / "tree_k10.toml"


def config(k, nu=None, duration=None, warmup=None, **run):
    cfg = tomllib.loads(BASE.read_text())
    cfg = copy.deepcopy(cfg)
    cfg["channel"].update(k=k, N=250 * k)
    if nu is not None:
        cfg["channel"]["frequency_hz"] = float(nu)
    if duration is not None:
        cfg["scene"]["duration"] = float(duration)
    if warmup is not None:
        cfg["run"]["warmup"] = float(warmup)
    cfg["run"].update(progress=False, **run)
    cfg["scene"]["name"] = f"zigzag_k{k}" + (f"_{nu:g}hz" if nu is not None else "")
    return cfg


def cost(ks, n_steps):
    """Wall time per step of the driven channel (exits and the feed on) against k: grains on
    the pour's lattice, lists sized with a slack of 32, 2 n_steps steps to compile and let
    the bed fall in, then n_steps timed (rn.advance: the step alone, no host checks)."""
    import jax

    from jaxdem.engine import run as rn
    from jaxdem.engine import step as stp
    from jaxdem.scene import geometry as geo
    from jaxdem.scene.build import build, channel_state, max_radius
    from jaxdem.scene.channel import resolve

    rows = []
    for k in ks:
        r = resolve(config(k))
        spec, p, ch, N, _ = build(r)
        R = max_radius(r)
        st = channel_state(r, spec, geo.pour_lattice(ch, N, spacing=2.2 * R, z0=1.0, R=R))
        st = stp.prepare(spec, p, st, extra_capacity=32)
        st = rn.advance(spec, p, st, n_steps)
        st = rn.advance(spec, p, st, n_steps)
        jax.block_until_ready(st.pos)
        t0 = time.time()
        st = rn.advance(spec, p, st, n_steps)
        jax.block_until_ready(st.pos)
        wall = time.time() - t0
        rows.append({"k": k, "N": N, "walls": len(spec.walls), "steps": n_steps, "wall_s": wall,
                     "us_per_step": 1e6 * wall / n_steps, "particle_steps_per_s": N * n_steps / wall,
                     "n_active": int(st.active.sum())})
        print(json.dumps(rows[-1]), flush=True)
    res = {"rows": rows, "config": str(BASE.relative_to(HERE.parent)), "dt": float(p.dt), "note":
           "one process on this 2-core CPU, float64; the step alone (rn.advance), lists with a slack of 32"}
    (OUT / "cost.json").write_text(json.dumps(res, indent=1))
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 2, figsize=(9, 3.6))
    ks_ = [r["k"] for r in rows]
    ax[0].plot(ks_, [r["us_per_step"] for r in rows], "o-")
    ax[0].plot(ks_, [rows[0]["us_per_step"] * k / rows[0]["k"] for k in ks_], ":", color="0.5", label="linear in k")
    ax[0].set_xlabel("chambers k (250 grains each)")
    ax[0].set_ylabel("wall time per step (us)")
    ax[0].legend(fontsize=8)
    ax[1].plot(ks_, [r["particle_steps_per_s"] for r in rows], "o-")
    ax[1].set_xlabel("chambers k")
    ax[1].set_ylabel("particle-steps / s (one process)")
    fig.tight_layout()
    fig.savefig(OUT / "cost.png", dpi=120)


def separate(nus, k, tau, window):
    from jaxdem.output.animate import render_frames
    from jaxdem.studies.sorter import run_sorter

    runs = {}
    for nu in nus:
        d = OUT / f"separate_k{k}_{nu:g}hz"
        if not (d / "segregation.json").exists():
            cfg = config(k, nu=nu, duration=tau, warmup=min(50.0, tau / 4), trajectory="xyz", pour_max_time=20.0,
                         trajectory_interval=tau / 10, segregation_window=window)
            run_sorter(cfg, d, log=lambda m: print(f"[{nu:g} Hz] {m}", flush=True))
        seg = json.loads((d / "segregation.json").read_text())
        summ = json.loads((d / "summary.json").read_text())
        runs[f"{nu:g}"] = {"segregation": seg, "species": {n: {"counts": v["counts"], "flow": {
            q: v["flow"].get(q) for q in ("R_up", "R_up_err", "R_down", "R_down_err", "R_net", "R_net_err")}}
            for n, v in summ["species"].items()}, "particle_steps_per_s": summ.get("wall_particle_steps_per_s",
                                                                                  summ.get("particle_steps_per_s")),
            "wall_time_s": summ["wall_time_s"]}
        import imageio.v3 as iio

        img = next(render_frames(d, color="species", pick=[-1], dpi=110))
        iio.imwrite(OUT / f"frame_k{k}_{nu:g}hz.png", img)
    res = {"k": k, "time": tau, "window": window, "runs": {
        nu: {"purity_down_total": r["segregation"].get("purity_down_total"),
             "purity_up_total": r["segregation"].get("purity_up_total"),
             "recovery_down": r["segregation"].get("recovery_down"), "recovery_up": r["segregation"].get("recovery_up"),
             "index_final": (r["segregation"].get("index") or [None])[-1],
             "exits_down": sum(r["segregation"].get("exits_down", [])), "species": r["species"],
             "particle_steps_per_s": r["particle_steps_per_s"], "wall_time_s": r["wall_time_s"]}
        for nu, r in runs.items()}}
    (OUT / f"separation_k{k}.json").write_text(json.dumps(res, indent=1))
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(14, 3.8))
    for j, (nu, r) in enumerate(runs.items()):
        seg = r["segregation"]
        tw = seg.get("t_window", [])
        for o, ax in (("down", axes[0]), ("up", axes[1])):
            y = [float("nan") if v is None else v for v in seg.get(f"purity_{o}", {}).get("wheat", [])]
            ax.plot(tw, y, color=f"C{j}", label=f"{nu} Hz")
        axes[2].plot(seg["t"], [float("nan") if v is None else v for v in seg["index"]], color=f"C{j}", label=f"{nu} Hz")
    axes[0].set_title("outlet A (low end, x < 0)", fontsize=9)
    axes[1].set_title("outlet B (high end, x > k H)", fontsize=9)
    for ax in axes[:2]:
        ax.set_ylim(-0.02, 1.02)
        ax.axhline(0.5, color="0.7", lw=0.8)
        ax.set_xlabel("t (time units)")
        ax.set_ylabel(f"wheat fraction of the exits (windows of {window:g})")
        ax.legend(fontsize=8)
    axes[2].axhline(0, color="0.7", lw=0.8)
    axes[2].set_xlabel("t (time units)")
    axes[2].set_ylabel("(<x>_chaff - <x>_wheat) / (kH/2)")
    axes[2].legend(fontsize=8)
    fig.suptitle(f"zigzag tree, k = {k}, 50/50 wheat (d 1, rho 1) / chaff (d 0.8, rho 0.5)", fontsize=9)
    fig.tight_layout()
    fig.savefig(OUT / f"separation_k{k}.png", dpi=120)
    print(json.dumps(res, indent=1, default=str))


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--cost", action="store_true")
    ap.add_argument("--ks", type=int, nargs="*", default=[1, 2, 4, 10])
    ap.add_argument("--cost-steps", type=int, default=1000)
    ap.add_argument("--separate", type=float, nargs="*", default=None)
    ap.add_argument("--k", type=int, default=4)
    ap.add_argument("--time", type=float, default=300.0)
    ap.add_argument("--window", type=float, default=50.0)
    a = ap.parse_args(argv)
    OUT.mkdir(parents=True, exist_ok=True)
    if a.cost:
        cost(a.ks, a.cost_steps)
    if a.separate:
        separate(a.separate, a.k, a.time, a.window)
    return 0


if __name__ == "__main__":
    __import__("jaxdem").setup_jax()  # float64 and jaxdem's XLA:CPU flag, before the first jax computation
    sys.exit(main())
